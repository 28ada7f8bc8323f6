//! `dmfb study droplet` on the simulator's continuous wear law with a known τ and c: the fitted
//! rate's 95 % interval holds the truth for (nearly) every seed, and bad requests are refused.

use std::path::Path;
use std::process::Command;

fn study(args: &[&str]) -> std::process::Output {
    let profile = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/study-6x6.toml");
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["study", "droplet", "--profile", profile.to_str().expect("utf-8")])
        .args(args)
        .output()
        .expect("run dmfb study")
}

#[test]
fn the_fitted_wear_rate_holds_the_truth_for_20_seeds() {
    // profiles/study-6x6.toml: tau = 0.6, c = 600 on every electrode.
    let truth = -2.0 * 0.6f64.ln() / 600.0;
    let mut covered = 0;
    let mut fitted = Vec::new();
    for seed in 1..=20 {
        let vpp = if seed % 2 == 0 { "200" } else { "170" };
        let s = seed.to_string();
        let out = study(&[
            "--electrode",
            "2,3",
            "--moves",
            "1500",
            "--c",
            "600",
            "--vpp",
            vpp,
            "--seed",
            &s,
            "--json",
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        let k = v["fit"]["k"].as_f64().expect("k");
        let lo = v["fit"]["k_ci"][0].as_f64().expect("low");
        let hi = v["fit"]["k_ci"][1].as_f64().expect("high");
        assert!(lo < k && k < hi, "{v}");
        covered += usize::from(lo <= truth && truth <= hi);
        fitted.push(k);
        let tau_lo = v["fit"]["tau_ci"][0].as_f64().expect("tau low");
        let tau_hi = v["fit"]["tau_ci"][1].as_f64().expect("tau high");
        assert_eq!((lo <= truth && truth <= hi), (tau_lo <= 0.6 && 0.6 <= tau_hi), "{v}");
    }
    let mean = fitted.iter().sum::<f64>() / fitted.len() as f64;
    assert!(
        covered >= 18,
        "the 95% interval held k = {truth} in {covered} of 20 seeds"
    );
    assert!((mean - truth).abs() < 0.03 * truth, "mean fit {mean} vs {truth}");
}

#[test]
fn a_study_writes_its_points_and_fitted_curve() {
    let dir = std::env::temp_dir().join(format!("dmfb-study-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = study(&[
        "--electrode",
        "0,0",
        "--moves",
        "300",
        "--out",
        dir.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let points = std::fs::read_to_string(dir.join("points.csv")).expect("points");
    assert_eq!(points.lines().next(), Some("count,moved"));
    assert_eq!(points.lines().count(), 301);
    let fit = std::fs::read_to_string(dir.join("fit.csv")).expect("fit");
    assert_eq!(fit.lines().next(), Some("count,fitted,low,high"));
    let row: Vec<f64> = fit
        .lines()
        .nth(2)
        .expect("a row")
        .split(',')
        .map(|x| x.parse().expect("number"))
        .collect();
    assert!(row[2] <= row[1] && row[1] <= row[3], "fitted inside its band: {row:?}");
}

#[test]
fn bad_study_requests_are_refused() {
    let cases: [(&[&str], &str); 4] = [
        (&["--electrode", "9,9"], "--electrode '(9,9)': must be a free electrode"),
        (
            &["--electrode", "2,2", "--partner", "4,4"],
            "must be a free electrode next to --electrode",
        ),
        (&["--electrode", "2,2", "--vpp", "900"], "--vpp"),
        (&["--electrode", "2,2", "--c", "-3"], "--c '-3'"),
    ];
    for (args, want) in cases {
        let out = study(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

/// Oscilloscope readings of a simulated chip: the capacitance each electrode of
/// profiles/study-6x6.toml would show at each count so that its force is the simulator's own
/// d(n) (through V = 1 − e^(−t/RC), 1 ms hold, 1 ms healthy RC), read as a charging time to
/// 1 − 1/e of Vpp with 1 % Gaussian noise.
fn simulated_readings(seed: u64, electrodes: &[usize]) -> String {
    use dmfb::sim::degradation::Wear;
    use rand::{Rng, SeedableRng};
    let profile = dmfb::profile::Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/study-6x6.toml"))
        .expect("profile");
    let mut wear = Wear::draw(36, &profile.simulator, seed);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut gauss = move || {
        let (u, v): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let (hold, rc0): (f64, f64) = (1e-3, 1e-3);
    let v0 = 1.0 - (-hold / rc0).exp();
    let mut csv = String::from("# simulated oscilloscope readings\nrow,col,count,charge_time_s\n");
    for &i in electrodes {
        for n in (0..=1000).step_by(100) {
            wear.set_count(i, n);
            let v = wear.d(i).sqrt() * v0;
            let rc = -hold / (1.0 - v).ln();
            let t = rc * (1.0 + 0.01 * gauss());
            csv += &format!("{},{},{n},{t:.9}\n", i / 6, i % 6);
        }
    }
    csv
}

fn measurements(file: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args([
            "study",
            "measurements",
            file.to_str().expect("utf-8"),
            "--hold",
            "0.001",
        ])
        .args(args)
        .output()
        .expect("run dmfb study measurements")
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn least_squares_on_simulated_readings_holds_the_truth_for_20_seeds() {
    let truth = -2.0 * 0.6f64.ln() / 600.0;
    let dir = temp_dir("measure-seeds");
    let mut covered = 0;
    for seed in 1..=20 {
        let file = dir.join(format!("s{seed}.csv"));
        std::fs::write(&file, simulated_readings(seed, &[7, 14, 21])).expect("write");
        let out = measurements(&file, &["--c", "600", "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        let [lo, hi] = [0, 1].map(|j| v["pooled"]["k_ci"][j].as_f64().expect("ci"));
        assert_eq!(v["electrodes"].as_array().map(Vec::len), Some(3), "{v}");
        assert!(
            (v["pooled"]["k"].as_f64().expect("k") - truth).abs() < 0.05 * truth,
            "{v}"
        );
        covered += usize::from(lo <= truth && truth <= hi);
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("measurements: the 95% interval held k = {truth} in {covered} of 20 seeds");
    assert!(
        covered >= 18,
        "the 95% interval held k = {truth} in {covered} of 20 seeds"
    );
}

#[test]
fn a_measurement_study_plots_and_writes_its_law_into_a_profile() {
    let dir = temp_dir("measure-out");
    let file = dir.join("readings.csv");
    std::fs::write(&file, simulated_readings(3, &[0, 8])).expect("write");
    let profile = dir.join("chip.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/sim-5x5.toml"),
        &profile,
    )
    .expect("copy");
    let out_dir = dir.join("out");
    let out = measurements(
        &file,
        &[
            "--c",
            "600",
            "--out",
            out_dir.to_str().expect("utf-8"),
            "--write-profile",
            profile.to_str().expect("utf-8"),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    if let Some(keep) = std::env::var_os("DMFB_KEEP_PLOT") {
        std::fs::copy(out_dir.join("fit.png"), keep).expect("keep the plot");
    }
    let png = image::open(out_dir.join("fit.png")).expect("a PNG").to_rgb8();
    assert_eq!(png.dimensions(), (900, 600));
    // Each electrode's readings in its own colour (antialiased, so within a few levels).
    for e in 0..2 {
        let c = dmfb::study::plot::series_colour(e);
        let near = |p: &image::Rgb<u8>| p.0.iter().zip([c.0, c.1, c.2]).all(|(a, b)| a.abs_diff(b) <= 12);
        assert!(
            png.pixels().filter(|p| near(p)).count() > 50,
            "electrode {e}'s readings are drawn"
        );
    }
    let points = std::fs::read_to_string(out_dir.join("points.csv")).expect("points");
    assert_eq!(points.lines().count(), 1 + 2 * 11);
    let p = dmfb::profile::Profile::load(&profile).expect("the edited profile loads");
    let [lo, hi] = p.simulator.tau_range;
    assert!(0.5 < lo && lo <= hi && hi < 0.7, "{lo} {hi}");
    assert_eq!(p.simulator.c_range, [600.0, 600.0]);
    assert_eq!(p.simulator.degradation, dmfb::profile::DegradationModel::Continuous);
    // One electrode is one electrode (it said "11 readings of 1 electrodes").
    let one = dir.join("one.csv");
    std::fs::write(&one, simulated_readings(3, &[0])).expect("write");
    let out = measurements(&one, &["--c", "600"]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains(": 11 readings of 1 electrode\n"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_measurement_files_and_flags_exit_2_naming_the_problem() {
    let dir = temp_dir("measure-bad");
    let cases: [(&str, &[&str], &str); 5] = [
        ("row,col,count,charge_time_s\n0,0,0,0.001\n0,0,zz,0.002\n", &[], ":3:"),
        ("row,col,charge_time_s\n0,0,0.001\n", &[], "no `count` column"),
        (
            "row,col,count,capacitance_f\n0,0,0,1e-9\n0,0,9,2e-9\n",
            &["--reading", "capacitance"],
            "--resistance",
        ),
        (
            "row,col,count,charge_time_s\n0,0,0,0.001\n0,0,100,0.001\n",
            &["--threshold", "1.5"],
            "--threshold",
        ),
        (
            "row,col,count,charge_time_s\n0,0,0,0.001\n0,0,100,0.0011\n",
            &[],
            "too few",
        ),
    ];
    for (i, (text, args, expect)) in cases.iter().enumerate() {
        let file = dir.join(format!("bad{i}.csv"));
        std::fs::write(&file, text).expect("write");
        let out = measurements(&file, args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(expect), "case {i}: {err}");
    }
    let out = measurements(&dir.join("missing.csv"), &[]);
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}
