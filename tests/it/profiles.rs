//! Profile fixtures: every valid one loads, every invalid one makes `dmfb profile check` exit 2
//! with the message written on its first line, and never panics.

use std::path::Path;
use std::process::Command;

fn toml_files(dir: &str) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(dir))
        .expect("fixture dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn shipped_and_valid_profiles_load() {
    let files: Vec<_> = toml_files("profiles")
        .into_iter()
        .chain(toml_files("tests/profiles/valid"))
        .collect();
    assert!(
        files.len() >= 11,
        "expected the shipped profiles and the valid fixtures"
    );
    for f in files {
        dmfb::profile::Profile::load(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
}

#[test]
fn the_embedded_default_is_the_shipped_sim_10x10() {
    let p = dmfb::profile::Profile::default_embedded();
    assert_eq!(p.name, "sim-10x10");
    assert_eq!((p.grid.rows, p.grid.cols), (10, 10));
}

#[test]
fn every_invalid_fixture_exits_2_with_its_message() {
    let files = toml_files("tests/profiles/invalid");
    assert!(files.len() >= 10);
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read fixture");
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .expect("first line '# expect: …'");
        let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(["profile", "check"])
            .arg(&f)
            .output()
            .expect("run dmfb");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {stderr}", f.display());
        assert!(
            stderr.contains(expect),
            "{}: expected '{expect}' in:\n{stderr}",
            f.display()
        );
        assert!(
            stderr.contains(&*f.display().to_string()),
            "{}: the message must name the file",
            f.display()
        );
        assert!(!stderr.contains("panicked"), "{}: panicked", f.display());
    }
}

#[test]
fn the_fabricated_profile_has_the_papers_bench() {
    let p = dmfb::profile::Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/fabricated-6x6.toml"))
        .expect("load");
    assert_eq!((p.grid.rows, p.grid.cols), (6, 6));
    assert_eq!(p.reservoirs.len(), 4);
    assert_eq!(p.reservoirs.iter().map(|r| r.relays).sum::<usize>(), 8);
    assert_eq!(p.wiring.as_ref().map(|w| w.registers), Some(6));
    assert_eq!(
        (p.drive.vpp, p.drive.frequency_hz, p.drive.cycle_ms),
        (200.0, 1000.0, 1000)
    );
}
