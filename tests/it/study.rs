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
