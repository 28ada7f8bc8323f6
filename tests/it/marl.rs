//! Multi-agent routing (`dmfb train --agents`, the `marl` router): a team trains by imitating
//! the space-time planner and then PPO, exports one ONNX file per agent with its manifest, and
//! routes games through tract with the same logits as burn and no broken rule; bad team flags
//! and files are refused with exit 2, naming what is wrong.

use burn::prelude::*;
use dmfb::experiment::{RunSpec, run_games};
use dmfb::profile::Profile;
use dmfb::rl::config::{PpoConfig, TrainSpec};
use dmfb::rl::encode::{TEAM_CHANNELS, TeamInput, encode_team};
use dmfb::rl::team::env::TeamTeacher;
use dmfb::rl::team::manifest::TeamManifest;
use dmfb::rl::team::run::{TeamRun, train_team};
use dmfb::rl::team::train::Scheme;
use dmfb::route::RouterKind;
use dmfb::route::marl::{PlannerTeacher, Team};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-marl-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn spec(size: usize, steps: u64, imitate: u64) -> TrainSpec {
    TrainSpec {
        size,
        channels: TEAM_CHANNELS,
        wear: dmfb::rl::env::WearMode::Healthy,
        steps,
        seed: 3,
        eval_every: steps,
        imitate_steps: imitate,
        min_chip: size,
        modules: true,
        hidden: 0,
    }
}

/// Trains a 6×6 team of two for one imitation and one PPO iteration into `dir`.
fn tiny_team(dir: &Path, scheme: Scheme) -> PathBuf {
    let out = dir.join("marl-6x6-2.json");
    let make = || -> Box<dyn TeamTeacher> { Box::new(PlannerTeacher::new(36)) };
    let run = TeamRun {
        agents: 2,
        scheme,
        out: &out,
        warm_start: None,
        resume: false,
        command: "test",
        kind: "marl",
        teacher: Some(&make),
    };
    train_team(spec(6, 2048, 1024), PpoConfig::default(), &run).expect("train");
    out
}

#[test]
fn a_team_trains_exports_and_routes_games_through_tract_without_a_broken_rule() {
    let dir = scratch("routes");
    let manifest_path = tiny_team(&dir, Scheme::Concurrent);
    let m = TeamManifest::load(&manifest_path, "marl").expect("manifest");
    assert_eq!((m.agents, m.scheme, m.steps), (2, Scheme::Concurrent, 2048));
    assert_eq!(m.policies, vec!["marl-6x6-2.agent0.onnx", "marl-6x6-2.agent1.onnx"]);
    let curve = std::fs::read_to_string(dir.join("marl-6x6-2.curve.csv")).expect("curve");
    assert_eq!(curve.lines().count(), 2, "{curve}");
    let team = Team::load(&manifest_path, 6, 6).expect("team loads");
    assert_eq!(team.policies.len(), 2);

    // tract runs the exported file as burn runs the checkpoint.
    let grid = dmfb::chip::Grid::new(6, 6);
    let blocked = vec![false; 36];
    let droplets = [dmfb::chip::Coord::new(0, 0), dmfb::chip::Coord::new(4, 4)];
    let dests = [Some(dmfb::chip::Coord::new(5, 5)), Some(dmfb::chip::Coord::new(0, 5))];
    let shape = team.policies[1].shape;
    let mut obs = vec![0.0; shape.len()];
    let input = TeamInput {
        grid: &grid,
        blocked: &blocked,
        droplets: &droplets,
        dests: &dests,
        me: 1,
        health: None,
    };
    encode_team(&input, shape, &mut obs);
    let tract = team.policies[1].logits(&obs).expect("tract");
    let mut net = dmfb::rl::policy::PolicyNet::with_action_count(TEAM_CHANNELS, 6, 5, 0, &Device::flex());
    {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        let mut store = SafetensorsStore::from_file(dir.join("marl-6x6-2.agent1.ckpt.safetensors"));
        net.load_from(&mut store).expect("checkpoint");
    }
    let x = Tensor::<4>::from_data(
        burn::tensor::TensorData::new(obs.clone(), [1, TEAM_CHANNELS, 6, 6]),
        &Device::flex(),
    );
    let burn_logits: Vec<f32> = net.forward(x).0.into_data().try_into_vec().expect("logits");
    for (a, b) in tract.iter().zip(&burn_logits) {
        assert!((a - b).abs() < 1e-4, "tract {tract:?} burn {burn_logits:?}");
    }

    // Games on a wearing chip: every one ends, no frame breaks a rule.
    let profile = Profile::minimal(6, 6);
    let mut cfg = RunSpec::for_profile(&profile, 40, 5);
    cfg.degrade_frac = Some(0.1);
    cfg.models.marl = Some(manifest_path);
    let r = run_games(&profile, RouterKind::Marl, &cfg, 2).expect("games").totals;
    assert_eq!(r.per_task.len(), 40);
    assert_eq!(r.violations, 0);
    assert!(r.completed > 0, "{} of 40", r.completed);

    // A team's policy is not a single-droplet policy.
    let agent = dir.join("marl-6x6-2.agent0.onnx");
    let o = dmfb(&[
        "sim",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--router",
        "rl",
        "--tasks",
        "2",
        "--model",
        agent.to_str().unwrap_or_default(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("team policy"), "{err}");
}

#[test]
fn a_shared_team_has_one_policy_for_every_agent() {
    let dir = scratch("shared");
    let m = TeamManifest::load(&tiny_team(&dir, Scheme::Shared), "marl").expect("manifest");
    assert_eq!(m.policies, vec!["marl-6x6-2.shared.onnx"]);
}

fn dmfb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run dmfb")
}

/// Found training an untrained team as a user (`--steps 0 --out T.JSON`): the upper-case name
/// was refused as not a manifest, and with it accepted, a team that completed no game was told
/// "makespan xNaN of the lower bound".
#[test]
fn an_untrained_team_is_said_plainly_and_its_manifest_name_may_be_upper_case() {
    let dir = scratch("untrained");
    let out = dir.join("T.JSON");
    let out_s = out.to_str().expect("utf-8");
    let o = dmfb(&["train", "--size", "5", "--agents", "2", "--steps", "0", "--out", out_s]);
    let (said, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{err}");
    assert!(out.exists() && dir.join("T.agent1.onnx").exists(), "{said}");
    assert!(!said.contains("NaN"), "{said}");
    if said.contains("arrived in 0.0%") {
        assert!(said.contains("no makespan (no game completed)"), "{said}");
    }
}

#[test]
fn bad_team_flags_and_files_are_refused_naming_what_is_wrong() {
    let dir = scratch("bad");
    let d = dir.as_path();
    let out = d.join("t.json");
    let out_s = out.to_str().unwrap_or_default();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["train", "--size", "10", "--agents", "1", "--out", out_s],
            "--agents",
        ),
        (
            vec!["train", "--size", "10", "--agents", "2", "--out", "x.onnx"],
            "manifest",
        ),
        (
            vec![
                "train",
                "--size",
                "10",
                "--agents",
                "2",
                "--channels",
                "3",
                "--out",
                out_s,
            ],
            "5 or 6",
        ),
        (
            vec![
                "train",
                "--size",
                "10",
                "--agents",
                "2",
                "--warm-start",
                "no-such.ckpt",
                "--out",
                out_s,
            ],
            "no-such.ckpt: cannot load checkpoint: no such checkpoint file",
        ),
        // A team's manifest without --agents is a single policy's --out of the wrong kind.
        (
            vec!["train", "--size", "10", "--out", out_s],
            "a team's .json manifest needs --agents",
        ),
        // Found trying it as a user: this said "ONNX export failed" and exited 1.
        (
            vec!["train", "--size", "5", "--agents", "8", "--out", out_s],
            "no room for 8 droplets",
        ),
    ];
    let single_only = [
        ("--min-chip", "5"),
        ("--hidden", "64"),
        ("--teacher-ties", "first"),
        ("--imitate-hard-weight", "4"),
        ("--imitate-replay", "0.5"),
    ];
    let single_only: Vec<(Vec<&str>, String)> = single_only
        .iter()
        .map(|(flag, value)| {
            let args = vec![
                "train",
                "--size",
                "10",
                "--agents",
                "2",
                "--imitate-steps",
                "1024",
                flag,
                value,
                "--out",
                out_s,
            ];
            let needle = format!("{flag} '{value}': is for single-droplet policies, not teams (--agents)");
            (args, needle)
        })
        .collect();
    let cases = cases.into_iter().map(|(a, n)| (a, n.to_string())).chain(single_only);
    for (args, needle) in cases {
        let o = dmfb(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&needle), "{args:?}: {err}");
    }
    assert!(!out.exists());
    let missing = d.join("missing.json");
    let bad = d.join("bad.json");
    std::fs::write(&bad, r#"{"kind":"marl","agents":3,"scheme":"concurrent","board_size":10,"input_shape":[1,5,10,10],"channels":[],"outputs":"","policies":["a.onnx"],"steps":0,"success":0,"makespan_ratio":1,"command":""}"#).expect("write");
    let onnx = d.join("policy.onnx");
    std::fs::write(&onnx, [0x08u8, 0xff, 0xfe, 0x00]).expect("write");
    for (file, needle) in [
        (&missing, "missing.json"),
        (&bad, "1 policies listed"),
        (&onnx, "pass the team's .json manifest"),
    ] {
        let o = dmfb(&[
            "eval",
            "--agents",
            "2",
            "--routers",
            "marl",
            "--tasks",
            "2",
            "--team-model",
            file.to_str().unwrap_or_default(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(needle), "{err}");
    }
    let o = dmfb(&[
        "eval",
        "--routers",
        "static",
        "--tasks",
        "2",
        "--team-model",
        bad.to_str().unwrap_or_default(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--team-model"));
}
