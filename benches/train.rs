//! PPO training throughput at the paper's settings (8 environments × 128 steps, minibatch 256,
//! 4 epochs, the Table 1 network) at 10×10 and 30×30: env steps per second over whole
//! iterations, and the share spent in the rollout (batched inference and environment steps)
//! against the updates. `python3 scripts/sb3_reference.py --size N --steps S --eval-every 0`
//! times stable-baselines3 on the same problem; `scripts/train-vs-sb3.sh` runs both.
//! Then one minibatch's forward and backward, through burn's layers and generic gradients
//! (`forward`) and through the training blocks (`forward_train`: libtorch's own forward and
//! gradients under `--features train-tch`), alternated so both see the same machine.
//! A plain timing harness (not criterion): one 30×30 iteration takes tens of seconds.

use burn::prelude::*;
use burn::tensor::TensorData;
use dmfb::rl::config::{PpoConfig, TrainSpec};
use dmfb::rl::device::train_device;
use dmfb::rl::env::WearMode;
use dmfb::rl::policy::PolicyNet;
use dmfb::rl::ppo::Trainer;
use std::time::{Duration, Instant};

/// Seconds for a forward and backward pass of `batch` observations on a `size`×`size` input.
fn minibatch_seconds(net: &PolicyNet, size: usize, batch: usize, train: bool) -> f64 {
    let device = train_device();
    let n = batch * 3 * size * size;
    let x = Tensor::<4>::from_data(
        TensorData::new(
            (0..n).map(|i| (i % 7) as f32 / 7.0).collect::<Vec<f32>>(),
            [batch, 3, size, size],
        ),
        &device,
    );
    let start = Instant::now();
    let (logits, value) = if train { net.forward_train(x) } else { net.forward(x) };
    let grads = (logits.sum() + value.sum()).backward();
    drop(grads);
    start.elapsed().as_secs_f64()
}

/// The minibatch comparison at `size`: mean of `reps` alternated runs of each.
fn compare_gradients(size: usize, reps: usize) {
    let net = PolicyNet::new(3, size, 1, &train_device());
    minibatch_seconds(&net, size, 256, false);
    minibatch_seconds(&net, size, 256, true);
    let (mut generic, mut own) = (0.0, 0.0);
    for _ in 0..reps {
        generic += minibatch_seconds(&net, size, 256, false);
        own += minibatch_seconds(&net, size, 256, true);
    }
    let (generic, own) = (generic / reps as f64, own / reps as f64);
    println!(
        "minibatch/{size}x{size}: forward+backward of 256, burn's layers {:.1} ms, training blocks {:.1} ms ({:.2}x)",
        generic * 1e3,
        own * 1e3,
        generic / own
    );
}

fn main() {
    let filter: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    for (size, iterations) in [(10usize, 3u32), (30, 1)] {
        let name = format!("train/{size}x{size}");
        if !filter.is_empty() && !filter.iter().any(|f| name.contains(f.as_str())) {
            continue;
        }
        let spec = TrainSpec {
            size,
            channels: 3,
            wear: WearMode::Healthy,
            steps: u64::MAX,
            seed: 1,
            eval_every: u64::MAX,
            imitate_steps: 0,
            min_chip: size,
            modules: true,
            hidden: 0,
        };
        let mut trainer = Trainer::new(spec, PpoConfig::default());
        trainer.iterate(); // warm-up: first allocations and kernel selection
        let (mut rollout, mut update) = (Duration::ZERO, Duration::ZERO);
        let before = trainer.steps_done;
        for _ in 0..iterations {
            let t = trainer.iterate();
            rollout += t.rollout;
            update += t.update;
        }
        let steps = (trainer.steps_done - before) as f64;
        let total = (rollout + update).as_secs_f64();
        println!(
            "{name}: {:.0} env steps/s over {iterations} iteration(s) of {} steps; rollout {:.1} s ({:.0}%), updates {:.1} s",
            steps / total,
            steps as u64 / u64::from(iterations),
            rollout.as_secs_f64(),
            100.0 * rollout.as_secs_f64() / total,
            update.as_secs_f64()
        );
        compare_gradients(size, 5);
    }
}
