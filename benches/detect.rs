//! Detection time per frame (registration, patch comparison, grouping), with a reference frame
//! and in single-frame mode, on the 10×10 and 35×35 chips, at 640×480 and 1024×768 (the same
//! array corners scaled with the frame).

use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::chip::Coord;
use dmfb::profile::Profile;
use dmfb::vision::camera_or_default;
use dmfb::vision::detect::Detector;
use dmfb::vision::register::Registration;
use dmfb::vision::synth::{Conditions, DropletLook, render};
use std::hint::black_box;

fn detect(c: &mut Criterion) {
    for (w, h) in [(640u32, 480u32), (1024, 768)] {
        let mut group = c.benchmark_group(format!("detect_{w}x{h}"));
        for size in [10usize, 35] {
            let profile = Profile::minimal(size, size);
            let cam = camera_or_default(&profile);
            let scale = f64::from(w) / f64::from(cam.resolution[0]);
            let corners = cam.corners.map(|[x, y]| [x * scale, y * scale]);
            let reg = Registration::from_corners(corners, size, size).expect("registration");
            let cond = Conditions {
                noise: 4.0,
                gradient: (0.1, -0.1),
                ..Conditions::default()
            };
            let droplets = [
                (Coord::new(1, 1), DropletLook::Dyed),
                (Coord::new(4, 6), DropletLook::Clear),
            ];
            let frame = render(&reg, [w, h], &droplets, &cond);
            // The empty chip's frame has its own sensor noise, as a reference taken earlier does.
            let empty = render(
                &reg,
                [w, h],
                &[],
                &Conditions {
                    seed: cond.seed + 1,
                    ..cond
                },
            );
            let with_ref = Detector::with_reference(reg, &empty);
            let single = Detector::single_frame(reg);
            group.bench_function(format!("{size}x{size}/reference"), |b| {
                b.iter(|| black_box(with_ref.detect(&frame)))
            });
            group.bench_function(format!("{size}x{size}/single-frame"), |b| {
                b.iter(|| black_box(single.detect(&frame)))
            });
        }
        group.finish();
    }
}

criterion_group!(benches, detect);
criterion_main!(benches);
