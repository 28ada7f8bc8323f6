//! The shipped models keep the promises of their sidecars: the input shape and channels match,
//! and the greedy score on the same 200 held-out tasks, re-measured through tract, matches the
//! score the trainer measured through burn; the shipped `rl` router routes healthy 10×10 tasks
//! (≥ 99% completed, ≤ 1.05× the shortest paths of `static`).

use dmfb::profile::Profile;
use dmfb::rl::env::{RoutingEnv, WearMode};
use dmfb::rl::export::Sidecar;
use dmfb::route::rl::Policy;
use dmfb::sim::stream_seed;
use std::path::Path;

fn seed_of(command: &str) -> u64 {
    let words: Vec<&str> = command.split_whitespace().collect();
    words
        .iter()
        .position(|w| *w == "--seed")
        .and_then(|i| words.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

#[test]
fn every_shipped_model_matches_its_sidecar() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let Ok(entries) = std::fs::read_dir(&dir) else { return };
    let mut checked = 0;
    for model in entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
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
        let size = sidecar.board_size;
        let mut env = RoutingEnv::new(
            &Profile::minimal(size, size),
            size,
            WearMode::Healthy,
            s.channels,
            stream_seed(seed_of(&sidecar.command), 99),
        );
        let mut ok = 0;
        for _ in 0..200 {
            env.reset();
            loop {
                let l = policy.logits(env.observation()).expect("run");
                let a = (0..4).max_by(|x, y| l[*x].total_cmp(&l[*y])).unwrap_or(0);
                let step = env.step(a);
                if step.done {
                    ok += usize::from(step.arrived);
                    break;
                }
            }
        }
        let success = ok as f64 / 200.0;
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
    use dmfb::cmd::sim::{RunConfig, run_routing};
    use dmfb::route::RouterKind;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    if !dir.join("rl-10x10.onnx").exists() {
        return;
    }
    let profile = Profile::default_embedded();
    let mut cfg = RunConfig::for_profile(&profile, 300, 3);
    cfg.degrade_frac = Some(0.0);
    cfg.models.model = Some(dir.join("rl-10x10.onnx"));
    let shortest = run_routing(&profile, RouterKind::Static, &cfg).expect("static");
    let rl = run_routing(&profile, RouterKind::Rl, &cfg).expect("rl");
    assert!(rl.completed >= 297, "rl completed {}/300", rl.completed);
    assert!(
        rl.mean_cycles <= 1.05 * shortest.mean_cycles,
        "rl {} cycles/task vs static {}",
        rl.mean_cycles,
        shortest.mean_cycles
    );
}
