//! The shipped models keep the promises of their sidecars: the input shape and channels match,
//! and the greedy score on the same 200 held-out tasks, re-measured through tract, matches the
//! score the trainer measured through burn; the shipped `rl` router routes healthy 10×10 tasks
//! (≥ 99% completed, ≤ 1.05× the shortest paths of `static`). Every shipped team's greedy score on
//! its 100 held-out games, re-measured through tract, matches its manifest.

use dmfb::profile::Profile;
use dmfb::rl::env::WearMode;
use dmfb::rl::environment::Environment;
use dmfb::rl::export::{Sidecar, seed_in_command};
use dmfb::rl::team::env::TeamEnv;
use dmfb::rl::team::manifest::TeamManifest;
use dmfb::route::marl::Team;
use dmfb::route::rl::Policy;
use dmfb::route::score::{ScoreSpec, score_policy};
use dmfb::sim::stream_seed;
use std::path::Path;

/// The greedy share of the trainer's first `tasks` held-out healthy tasks (run `seed`) that
/// `policy` completes, through tract (`dmfb score`'s scoring): the bare network, no guard.
fn tract_success(policy: &Policy, seed: u64, tasks: usize) -> f64 {
    let spec = ScoreSpec {
        tasks,
        seed,
        modules: true,
        symmetric: false,
    };
    score_policy(policy, spec, || ()).expect("scores").success()
}

/// The greedy share of `games` held-out healthy games in which every droplet of `team` arrived,
/// through tract (the trainer's evaluation: the bare policies, the same seeded games).
fn team_success(team: &Team, size: usize, seed: u64, games: usize) -> f64 {
    let profile = Profile::minimal(size, size);
    let channels = team.policies[0].shape.channels;
    let mut env = TeamEnv::new(
        &profile,
        size,
        team.agents,
        WearMode::Healthy,
        channels,
        stream_seed(seed, 99),
    )
    .expect("room for the team");
    let mut obs = vec![0.0; env.shape().len()];
    let (mut out, mut ok) = (Vec::new(), 0);
    for _ in 0..games {
        env.reset();
        loop {
            let mut actions = vec![0; team.agents];
            for (a, act) in actions.iter_mut().enumerate().filter(|(a, _)| env.live(*a)) {
                env.observe(a, &mut obs);
                let policy = &team.policies[team.scheme.policy_of(a)];
                let l = policy.logits(&obs).expect("run");
                *act = (0..l.len()).max_by(|x, y| l[*x].total_cmp(&l[*y])).unwrap_or(0);
            }
            if env.step(&actions, &mut out) {
                ok += usize::from((0..team.agents).all(|a| !env.live(a)));
                break;
            }
        }
    }
    ok as f64 / games as f64
}

#[test]
fn every_shipped_team_matches_its_manifest() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let Ok(entries) = std::fs::read_dir(&dir) else { return };
    let manifests: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            name.starts_with("marl-") && name.ends_with(".json") && name.matches('.').count() == 1
        })
        .collect();
    for path in &manifests {
        let m = TeamManifest::load(path, "marl").expect("manifest");
        assert!(m.command.starts_with("dmfb train "), "{}", path.display());
        let team = Team::load(path, m.board_size, m.board_size).expect("team loads");
        assert_eq!(team.agents, m.agents);
        let got = team_success(&team, m.board_size, seed_in_command(&m.command), 100);
        assert!(
            (got - m.success).abs() <= 0.011,
            "{}: {got} through tract, {} in the manifest",
            path.display(),
            m.success
        );
    }
}

#[test]
fn every_shipped_model_matches_its_sidecar() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let Ok(entries) = std::fs::read_dir(&dir) else { return };
    let mut checked = 0;
    for model in entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .filter(|p| !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("marl-")))
    {
        let sidecar: Sidecar =
            serde_json::from_str(&std::fs::read_to_string(model.with_extension("json")).expect("sidecar"))
                .expect("sidecar JSON");
        let policy = Policy::load(&model).expect("model loads");
        let s = policy.shape;
        assert_eq!(
            [1, s.channels, s.height, s.width],
            sidecar.input_shape,
            "{}",
            model.display()
        );
        assert_eq!(sidecar.channels.len(), s.channels);
        assert!(
            sidecar.command.starts_with("dmfb train "),
            "{}: the command that trained it",
            model.display()
        );
        let success = tract_success(&policy, sidecar.seed(), 200);
        assert!(
            (success - sidecar.success).abs() <= 0.011,
            "{}: tract {success} vs sidecar {}",
            model.display(),
            sidecar.success
        );
        checked += 1;
    }
    eprintln!("{checked} shipped models checked");
}

#[test]
fn the_shipped_rl_router_routes_healthy_tasks_like_shortest_paths() {
    use dmfb::experiment::{RunSpec, run_routing};
    use dmfb::route::RouterKind;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    if !dir.join("rl-10x10.onnx").exists() {
        return;
    }
    let profile = Profile::default_embedded();
    let mut cfg = RunSpec::for_profile(&profile, 300, 3);
    cfg.degrade_frac = Some(0.0);
    cfg.models.rl = Some(dir.join("rl-10x10.onnx"));
    let shortest = run_routing(&profile, RouterKind::Static, &cfg).expect("static").totals;
    let rl = run_routing(&profile, RouterKind::Rl, &cfg).expect("rl").totals;
    assert!(rl.completed >= 297, "rl completed {}/300", rl.completed);
    assert!(
        rl.mean_cycles <= 1.05 * shortest.mean_cycles,
        "rl {} cycles/task vs static {}",
        rl.mean_cycles,
        shortest.mean_cycles
    );
}

#[test]
fn dmfb_score_reproduces_the_held_out_score_in_the_shipped_sidecar() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let model = dir.join("rl-10x10.onnx");
    if !model.exists() {
        return;
    }
    let sidecar: Sidecar =
        serde_json::from_str(&std::fs::read_to_string(model.with_extension("json")).expect("sidecar"))
            .expect("sidecar JSON");
    let held = sidecar.held_out.expect("a held-out score");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["score", "--model"])
        .arg(&model)
        .args(["--tasks", &held.tasks.to_string()])
        .output()
        .expect("run dmfb score");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let want = format!(
        "greedy success {:.1}% of {} held-out 10x10 tasks (seed 1; 95% interval",
        held.success * 100.0,
        held.tasks
    );
    assert!(stdout.contains(&want), "want '{want}' in:\n{stdout}");
    let failed = held.tasks - (held.success * held.tasks as f64).round() as usize;
    assert!(stdout.contains(&format!("\n{failed} failed: ")), "{stdout}");
}
