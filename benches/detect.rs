//! Detection time per 640×480 frame (registration, patch comparison, grouping), with a
//! reference frame and in single-frame mode, on the 10×10 and 35×35 chips.

use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::chip::Coord;
use dmfb::profile::Profile;
use dmfb::vision::camera_or_default;
use dmfb::vision::detect::Detector;
use dmfb::vision::register::Registration;
use dmfb::vision::synth::{Conditions, DropletLook, render};
use std::hint::black_box;

fn detect(c: &mut Criterion) {
    let mut group = c.benchmark_group("detect_640x480");
    for size in [10usize, 35] {
        let profile = Profile::minimal(size, size);
        let cam = camera_or_default(&profile);
        let reg = Registration::from_corners(cam.corners, size, size).expect("registration");
        let cond = Conditions {
            noise: 4.0,
            gradient: (0.1, -0.1),
            ..Conditions::default()
        };
        let droplets = [
            (Coord::new(1, 1), DropletLook::Dyed),
            (Coord::new(4, 6), DropletLook::Clear),
        ];
        let frame = render(&reg, cam.resolution, &droplets, &cond);
        let empty = render(&reg, cam.resolution, &[], &cond);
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

criterion_group!(benches, detect);
criterion_main!(benches);
