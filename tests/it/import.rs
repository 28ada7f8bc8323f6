//! `dmfb profile import`: a PurpleDrop board definition, Puddle architecture files (YAML and
//! JSON), an OpenDrop `hardware_def.h`, a MicroDrop device SVG and a BioViz `.bio` chip (test files written for dmfb from each format's documentation) become profiles that load, with what was
//! not mapped listed; malformed and unmappable files exit 2 naming the place.

use dmfb::profile::Profile;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/import")
        .join(name)
}

fn out_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-import-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    dir
}

fn import(file: &Path, from: &str, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args([
            "profile",
            "import",
            file.to_str().expect("utf-8"),
            "--from",
            from,
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .expect("run dmfb")
}

#[test]
fn a_purpledrop_board_becomes_a_profile_with_pins_a_reservoir_and_camera_corners() {
    let dir = out_dir("pd");
    let out = dir.join("board.toml");
    let run = import(
        &fixture("board-4x5.json"),
        "purpledrop",
        &out,
        &["--resolution", "640x480"],
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(err.contains("heater") && err.contains("oversized_electrodes"), "{err}");
    let p = Profile::load(&out).expect("the written profile loads");
    assert_eq!((p.grid.rows, p.grid.cols), (4, 5));
    assert_eq!(p.grid.missing, vec![[2, 2]]);
    assert_eq!(p.reservoirs.len(), 1);
    assert_eq!((p.reservoirs[0].port, p.reservoirs[0].relays), ([1, 0], 2));
    let w = p.wiring.as_ref().expect("wiring");
    assert!(w.electrode_bits.contains(&[2, 3, 12]) && w.electrode_bits.len() == 19);
    assert_eq!(w.reservoir_bits["R1"], vec![20, 21]);
    let corners = p.camera.as_ref().expect("camera").corners;
    // A whole grid coordinate is an electrode's top-left corner (PurpleDrop's own layout
    // code), so the array's outer edge runs from (0, 0) to (5, 4) in grid units.
    let want = [[100.0, 50.0], [350.0, 50.0], [350.0, 250.0], [100.0, 250.0]];
    for (c, w) in corners.iter().zip(want) {
        assert!((c[0] - w[0]).abs() < 1e-6 && (c[1] - w[1]).abs() < 1e-6, "{corners:?}");
    }
    let text = std::fs::read_to_string(&out).expect("read");
    assert!(
        text.starts_with("# Imported by `dmfb profile import --from purpledrop`"),
        "{text}"
    );
    let again = import(&fixture("board-4x5.json"), "purpledrop", &out, &[]);
    assert_eq!(
        again.status.code(),
        Some(2),
        "an existing --out is kept without --force"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bioviz_chip_becomes_a_profile_with_its_notch_reservoirs_and_modules() {
    let dir = out_dir("bio");
    let out = dir.join("chip.toml");
    let run = import(&fixture("chip-8x6.bio"), "bioviz", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("holds only for a time") && err.contains("section `routes`"),
        "{err}"
    );
    let p = Profile::load(&out).expect("loads");
    assert_eq!((p.grid.rows, p.grid.cols), (6, 8));
    assert_eq!(p.grid.missing.len(), 6);
    let ports: Vec<([usize; 2], &str, bool)> = p
        .reservoirs
        .iter()
        .map(|r| (r.port, r.reagent.as_str(), r.kind == dmfb::profile::ReservoirKind::Sink))
        .collect();
    assert_eq!(
        ports,
        vec![([1, 0], "sample", false), ([2, 7], "buffer", false), ([5, 2], "", true)]
    );
    let modules: Vec<([usize; 2], [usize; 2])> = p.modules.iter().map(|m| (m.origin, m.size)).collect();
    assert!(
        modules.contains(&([1, 6], [1, 1])) && modules.contains(&([1, 2], [2, 2])),
        "{modules:?}"
    );
    assert!(p.wiring.is_none(), "no pin assignments: the row-major default");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_puddle_board_becomes_a_profile_with_its_pins_holes_reservoirs_and_heater() {
    let dir = out_dir("puddle");
    let out = dir.join("board.toml");
    let run = import(&fixture("board-5x6.yaml"), "puddle", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(err.contains("type Magnet: not mapped") && err.contains("pi ("), "{err}");
    // A heater's channels are reported as a peripheral's, not as a reservoir's relays.
    assert!(
        err.contains("\"3, 2\": its PWM/SPI channels are not mapped") && !err.contains("relays"),
        "{err}"
    );
    let p = Profile::load(&out).expect("the written profile loads");
    assert_eq!((p.grid.rows, p.grid.cols), (5, 6));
    assert_eq!(p.grid.missing, vec![[1, 2], [4, 3], [4, 4], [4, 5]]);
    let ports: Vec<([usize; 2], &str, bool)> = p
        .reservoirs
        .iter()
        .map(|r| (r.port, r.reagent.as_str(), r.kind == dmfb::profile::ReservoirKind::Sink))
        .collect();
    // (1, 3) is inside the array, beside the hole at (1, 2): a port there is allowed.
    assert_eq!(ports, vec![([0, 0], "sample", false), ([1, 3], "", true)]);
    assert_eq!(p.modules.len(), 1);
    assert_eq!((p.modules[0].origin, p.modules[0].size), ([3, 2], [1, 1]));
    assert_eq!(p.modules[0].kind, dmfb::profile::ModuleKind::Heater);
    let w = p.wiring.as_ref().expect("every electrode has a pin: wiring");
    assert!(w.electrode_bits.contains(&[1, 3, 8]) && w.electrode_bits.len() == 26);
    // The JSON form, electrodes named "a" without pins, a short row.
    let out = dir.join("json.toml");
    let run = import(&fixture("board-3x4.json"), "puddle", &out, &[]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let p = Profile::load(&out).expect("loads");
    assert_eq!(p.grid.missing, vec![[1, 0], [2, 3]]);
    assert_eq!(p.reservoirs[0].port, [2, 0]);
    assert!(p.wiring.is_none(), "no pins: the row-major default");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_and_unmappable_chip_files_exit_2_naming_the_place() {
    let dir = out_dir("bad");
    let cases: [(&str, &str, &str); 22] = [
        (
            "purpledrop",
            "{\"layout\": {\"grid\": [[1, 2], [3, \"x\"]]}}",
            "layout.grid: [1][1]",
        ),
        ("purpledrop", "{\"layout\": {}}", "neither `grid` nor `grids`"),
        ("purpledrop", "{\n\"layout\": [1,", "line 2"),
        (
            "purpledrop",
            "{\"layout\": {\"grids\": [{\"pitch\": 1, \"pins\": [[1,2]]}, {\"pitch\": 1, \"origin\": [1, 0], \"pins\": [[3,4]]}]}}",
            "both have an electrode at grid cell (0, 1)",
        ),
        ("bioviz", "grid\n(1,1) (4,4)\n", "has no `end`"),
        ("bioviz", "grid\n(1,1) (1000,4)\nend\n", "more than 64x64"),
        (
            "bioviz",
            "grid\n(1,1) (4,4)\nend\ndispensers\n1 (9,9) W\nend\n",
            "line 5: (9,9) is not an electrode",
        ),
        ("puddle", "board: [[1, 2], [3, 4.5]]\n", "board[1][1]"),
        ("puddle", "board: [[1, 2]\n  oops: [\n", "line"),
        ("puddle", "peripherals: {}\n", "not a Puddle architecture file"),
        (
            "puddle",
            "{\"board\": [[1, 2], [3, 4]], \"peripherals\": {\"1; 0\": {\"type\": \"Input\"}}}",
            "\"y, x\"",
        ),
        (
            "puddle",
            "{\"board\": [[1, 2], [3, 4]], \"peripherals\": {\"5, 0\": {\"type\": \"Input\"}}}",
            "(5, 0) is not an electrode",
        ),
        ("opendrop", "#define FluxlPad_width 2\n", "no fluxel table"),
        (
            "opendrop",
            "#define FluxlPad_width 3\nconst byte FluxelID[2][2] = {{0,1},{2,3}};",
            "line 1: FluxlPad_width is 3 but FluxelID has 2",
        ),
        (
            "opendrop",
            "const byte FluxelID[2][2] = {{0,1},{2}};",
            "FluxelID[1] has 1 entries, not 2",
        ),
        (
            "opendrop",
            "const byte FluxelID[2][2] = {{0,1},{2,-3}};",
            "FluxelID[1][1] is `-3`",
        ),
        (
            "opendrop",
            "const byte FluxelID[2][2] = {{0,1},{2,1}};",
            "FluxelID[1][1]: output 1 is also FluxelID[0][1]",
        ),
        (
            "opendrop",
            "const byte FluxelID[2][2] = {{0,1},{2,3}",
            "expected `,` or `}`",
        ),
        (
            "microdrop",
            "<svg><g id=\"layer1\"/></svg>",
            "no layer labelled `Device`",
        ),
        ("microdrop", "<svg><g id=\"Device\"><path d=\"M 0 0 L\"/>", "line 1"),
        (
            "microdrop",
            "<svg><g id=\"Device\"><rect x=\"0\" y=\"0\" width=\"2\" height=\"1\"/><rect x=\"3\" y=\"0\" width=\"2\" height=\"1\"/></g></svg>",
            "not square",
        ),
        (
            "microdrop",
            "<svg><g id=\"Device\"><rect x=\"0\" y=\"0\" width=\"1\" height=\"1\"/><rect x=\"1\" y=\"0\" width=\"1\" height=\"1\"/><rect x=\"0\" y=\"1.5\" width=\"1\" height=\"1\"/></g></svg>",
            "several pitches",
        ),
    ];
    for (k, (from, text, expect)) in cases.iter().enumerate() {
        let file = dir.join(format!("bad{k}"));
        std::fs::write(&file, text).expect("write");
        let run = import(&file, from, &dir.join(format!("out{k}.toml")), &[]);
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "case {k}: {err}");
        assert!(err.contains(expect), "case {k}: {err}");
        assert!(!dir.join(format!("out{k}.toml")).exists(), "case {k} wrote nothing");
    }
    // The flag takes what camera.resolution takes: 10000x10000 is refused at the flag, where it
    // used to pass it and fail the imported profile's check.
    let board = fixture("board-4x5.json");
    let run = import(
        &board,
        "purpledrop",
        &dir.join("big.toml"),
        &["--resolution", "10000x10000"],
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(err.contains("invalid value '10000x10000' for '--resolution"), "{err}");
    assert!(err.contains("from 16 to 8192"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_opendrop_fluxel_table_becomes_a_full_array_wired_to_its_outputs() {
    let dir = out_dir("opendrop");
    let out = dir.join("opendrop.toml");
    let run = import(&fixture("hardware_def-6x4.h"), "opendrop", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("3 control pins (LE_pin, CLK_pin, DI_pin)")
            && err.contains("pad_lookup_x")
            && err.contains("no reservoirs"),
        "{err}"
    );
    let p = Profile::load(&out).expect("loads");
    // FluxelID[x][y]: x is the column (6 of them), y the row (4).
    assert_eq!((p.grid.rows, p.grid.cols), (4, 6));
    assert!(p.grid.missing.is_empty() && p.reservoirs.is_empty());
    let w = p.wiring.as_ref().expect("every pad has an output: wiring");
    assert_eq!(w.electrode_bits.len(), 24);
    for bit in [[0, 0, 0], [3, 1, 4], [0, 2, 8], [2, 3, 13], [0, 5, 23]] {
        assert!(w.electrode_bits.contains(&bit), "{bit:?} in {:?}", w.electrode_bits);
    }
    assert_eq!(w.registers, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_microdrop_device_becomes_its_square_grid_with_the_hole_and_the_pad_reported() {
    let dir = out_dir("microdrop");
    let out = dir.join("device.toml");
    let run = import(&fixture("device-5x4.svg"), "microdrop", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("1 electrodes of another size or shape (reservoir pads?): not mapped: reservoir-a")
            && err.contains("Connections layer")
            && err.contains("1 other elements"),
        "{err}"
    );
    let p = Profile::load(&out).expect("loads");
    assert_eq!((p.grid.rows, p.grid.cols), (4, 5));
    assert_eq!(p.grid.missing, vec![[1, 2]]);
    let w = p.wiring.as_ref().expect("one channel each: wiring");
    assert_eq!(w.electrode_bits.len(), 19);
    for bit in [[0, 0, 0], [1, 3, 8], [2, 3, 13], [3, 4, 19]] {
        assert!(w.electrode_bits.contains(&bit), "{bit:?} in {:?}", w.electrode_bits);
    }
    // Two electrodes on one channel: the profile cannot say so; wiring left out, said why.
    let text = std::fs::read_to_string(fixture("device-5x4.svg")).expect("read");
    let shared = dir.join("shared.svg");
    std::fs::write(&shared, text.replace("data-channels=\"13\"", "data-channels=\"12\"")).expect("write");
    let run = import(&shared, "microdrop", &dir.join("shared.toml"), &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("channel 12 drives electrode011 and electrode012") && err.contains("17 of 19"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_imported_fixture_passes_profile_check_and_runs_a_simulation() {
    let dir = out_dir("sim");
    let files = [
        ("board-4x5.json", "purpledrop"),
        ("board-5x6.yaml", "puddle"),
        ("hardware_def-6x4.h", "opendrop"),
        ("device-5x4.svg", "microdrop"),
        ("chip-8x6.bio", "bioviz"),
    ];
    for (name, from) in files {
        let out = dir.join(format!("{from}.toml"));
        let run = import(&fixture(name), from, &out, &[]);
        assert!(run.status.success(), "{name}: {}", String::from_utf8_lossy(&run.stderr));
        let path = out.to_str().expect("utf-8");
        for args in [
            vec!["profile", "check", path],
            vec!["sim", "--profile", path, "--tasks", "5", "--seed", "3", "--json"],
        ] {
            let run = Command::new(env!("CARGO_BIN_EXE_dmfb"))
                .args(&args)
                .output()
                .expect("run dmfb");
            let stdout = String::from_utf8_lossy(&run.stdout);
            assert!(
                run.status.success(),
                "{name}: {args:?}: {}{stdout}",
                String::from_utf8_lossy(&run.stderr)
            );
            if args[0] == "sim" {
                let v: serde_json::Value = serde_json::from_str(&stdout).expect("sim --json");
                assert_eq!(
                    (v["tasks"].as_u64(), v["completed"].as_u64()),
                    (Some(5), Some(5)),
                    "{name}: {stdout}"
                );
                assert_eq!(v["violations"].as_u64(), Some(0), "{name}: {stdout}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A board in the shape of PurpleDrop's v4 and v4.1 files: reservoirs beside the array (their
/// origins half a pitch outside its edge, as the boards' files put them), one with five
/// electrodes, and rows of no electrode below.
const PD_V4_LIKE: &str = r#"{"layout": {"grid": [
  [null, null, 30, 31, null, null],
  [0, 1, 2, 3, 4, 5],
  [6, 7, 8, 9, 10, 11],
  [12, 13, 14, 15, 16, 17],
  [null, null, null, null, null, null]
 ],
 "peripherals": [
  {"class": "reservoir", "type": "t", "id": 1, "origin": [-0.5, 1.5], "rotation": 180.0,
   "electrodes": [{"id": "A", "pin": 40}, {"id": "B", "pin": 41}, {"id": "C", "pin": 42}, {"id": "D", "pin": 43}, {"id": "E", "pin": 44}]},
  {"class": "reservoir", "type": "t", "id": 2, "origin": [6.5, 3.5],
   "electrodes": [{"id": "A", "pin": 45}, {"id": "B", "pin": 46}]},
  {"class": "reservoir", "type": "t", "id": 3, "origin": [20.0, 20.0], "electrodes": [{"id": "A", "pin": 47}]}
 ]}}"#;

/// A board in the shape of PurpleDrop's v5 file: -1 for no electrode, padding columns, and
/// open-top inputs of seven electrodes on a corner cell.
const PD_V5_LIKE: &str = r#"{"layout": {"grid": [
  [-1,  7, -1, -1, 20, -1],
  [-1,  0,  8,  9, 21, -1],
  [-1,  1, -1, -1, 22, -1]
 ],
 "peripherals": [
  {"class": "reservoir", "type": "OpenTopInputA", "id": 1, "origin": [0.5, 0.5], "rotation": 180.0,
   "electrodes": [{"id": "COM", "pin": 30}, {"id": "S1", "pin": 31}, {"id": "S2", "pin": 32}, {"id": "S3", "pin": 33},
                  {"id": "S4", "pin": 34}, {"id": "S5", "pin": 35}, {"id": "S6", "pin": 36}]}
 ]}}"#;

/// A board in the shape of PurpleDrop's v6 files: grids in millimetres, the main grid's origin
/// not on its own pitch's lattice, a second grid of another pitch, and reservoirs beside each.
const PD_V6_LIKE: &str = r#"{"layout": {"grids": [
   {"origin": [7.5, 4.5], "pitch": 3.75, "pins": [
     [null, null, null, null, null],
     [null, 1, 2, 3, null],
     [null, 4, 5, 6, null],
     [null, 7, 8, 9, null]]},
   {"origin": [4.375, 30.75], "pitch": 2.5, "pins": [[50, 51, 52], [53, null, 54]]}
  ],
  "peripherals": [
   {"class": "reservoir", "type": "dispense1", "id": 6, "origin": [11.25, 10.125], "rotation": 90.0,
    "electrodes": [{"id": "A", "pin": 13}, {"id": "B", "pin": 12}, {"id": "C", "pin": 11}]},
   {"class": "reservoir", "type": "chevron1", "id": 1, "origin": [6.875, 38.25],
    "electrodes": [{"id": "A", "pin": 44}]}
  ]},
 "registration": {"control_points": [
   {"grid": [11.25, 8.25], "image": [100.0, 100.0]},
   {"grid": [22.5, 8.25], "image": [400.0, 100.0]},
   {"grid": [22.5, 19.5], "image": [400.0, 400.0]},
   {"grid": [11.25, 19.5], "image": [100.0, 400.0]}]}}"#;

/// Imports `text` as a PurpleDrop board: the profile and the notes on stderr.
fn purpledrop(tag: &str, text: &str, extra: &[&str]) -> (Profile, String) {
    let dir = out_dir(tag);
    let file = dir.join("board.json");
    std::fs::write(&file, text).expect("write");
    let out = dir.join("board.toml");
    let run = import(&file, "purpledrop", &out, extra);
    let err = String::from_utf8_lossy(&run.stderr).to_string();
    assert!(run.status.success(), "{tag}: {err}");
    let check = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["profile", "check", out.to_str().expect("utf-8")])
        .output()
        .expect("profile check");
    assert!(
        check.status.success(),
        "{tag}: profile check: {}",
        String::from_utf8_lossy(&check.stderr)
    );
    (Profile::load(&out).expect("loads"), err)
}

#[test]
fn purpledrop_reservoirs_beside_the_array_are_kept_and_five_electrode_ones_load() {
    let (p, err) = purpledrop("pd-v4", PD_V4_LIKE, &[]);
    // The empty bottom row is left out; the top row keeps its two electrodes.
    assert_eq!((p.grid.rows, p.grid.cols), (4, 6));
    let ports: Vec<([usize; 2], usize)> = p.reservoirs.iter().map(|r| (r.port, r.relays)).collect();
    assert_eq!(ports, vec![([1, 0], 5), ([3, 5], 2)], "{err}");
    assert!(
        err.contains("reservoir 3 at (20, 20) is not beside an edge electrode of the imported grid: not mapped"),
        "{err}"
    );
}

#[test]
fn purpledrop_minus_one_is_no_electrode_and_padding_columns_are_left_out() {
    let (p, err) = purpledrop("pd-v5", PD_V5_LIKE, &[]);
    assert_eq!((p.grid.rows, p.grid.cols), (3, 4), "{err}");
    assert_eq!(p.grid.missing, vec![[0, 1], [0, 2], [2, 1], [2, 2]]);
    assert_eq!(p.reservoirs.len(), 1);
    assert_eq!((p.reservoirs[0].port, p.reservoirs[0].relays), ([0, 0], 7));
}

#[test]
fn purpledrop_grids_of_two_pitches_import_the_larger_lattice_and_name_the_other() {
    let (p, err) = purpledrop("pd-v6", PD_V6_LIKE, &["--resolution", "640x480"]);
    assert_eq!((p.grid.rows, p.grid.cols), (3, 3), "{err}");
    assert!(p.grid.missing.is_empty());
    assert_eq!(p.reservoirs.len(), 1);
    assert_eq!((p.reservoirs[0].id.as_str(), p.reservoirs[0].port), ("R6", [0, 0]));
    assert!(
        err.contains(
            "layout.grids[1] (5 electrodes, pitch 2.5): not mapped: a profile is one square lattice, and layout.grids[0]'s pitch 3.75 has the most electrodes"
        ),
        "{err}"
    );
    assert!(
        err.contains("reservoir 1 at (6.875, 38.25) is not beside an edge electrode"),
        "{err}"
    );
    // The control points are the array's own corners: (11.25, 8.25) is electrode (0,0)'s
    // top-left corner, (22.5, 19.5) the far corner of (2,2).
    let corners = p.camera.as_ref().expect("camera").corners;
    let want = [[100.0, 100.0], [400.0, 100.0], [400.0, 400.0], [100.0, 400.0]];
    for (c, w) in corners.iter().zip(want) {
        assert!((c[0] - w[0]).abs() < 1e-6 && (c[1] - w[1]).abs() < 1e-6, "{corners:?}");
    }
}

/// A Puddle arch in the shape of its purpledrop-thermocycle and purpledrop-nanopore files: a
/// YAML flow mapping with bare keys (`location: {y, x}`), peripherals as a list, inputs and
/// outputs without pins.
const PUDDLE_FLOW: &str = r#"{
    "board": [
        [ " ", " ",   0,   1,   2 ],
        [   4,   5,   6,   7, " " ],
        [   8,   9,  10,  11,  12 ],
        [  13, " ", " ",  14,  15 ]
    ],
    "peripherals": [
        { location: {y: 1, x: 3}, "type": "Input", "pwm_channel": 8, "name": "water" },
        { location: {y: 3, x: 0}, "type": "Output", "name": "minion" },
        { location: {y: 3, x: 4}, "type": "Heater", "pwm_channel": 9, "spi_channel": 0 },
        { location: {y: 0, x: 2}, "type": "Magnet" }
    ]
}
"#;

/// Block YAML with integer map keys (a driver's pin table), as Puddle's own parser reads.
const PUDDLE_INT_KEYS: &str = "board:\n  - [0, 1, 2]\n  - [3, 4, 5]\nperipherals:\n  \"1, 0\": {type: Input, name: buffer}\npi:\n  pins: {0: 17, 1: 27}\n";

#[test]
fn puddle_arches_in_flow_yaml_with_listed_peripherals_and_integer_keys_import() {
    let dir = out_dir("puddle-real");
    let file = dir.join("thermocycle.yaml");
    std::fs::write(&file, PUDDLE_FLOW).expect("write");
    let out = dir.join("thermocycle.toml");
    let run = import(&file, "puddle", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    let p = Profile::load(&out).expect("loads");
    let reservoirs: Vec<(&str, [usize; 2])> = p.reservoirs.iter().map(|r| (r.id.as_str(), r.port)).collect();
    assert_eq!(reservoirs, vec![("water", [1, 3]), ("minion", [3, 0])]);
    assert_eq!(p.modules.len(), 1);
    assert_eq!(
        (p.modules[0].kind, p.modules[0].origin),
        (dmfb::profile::ModuleKind::Heater, [3, 4])
    );
    for note in [
        "note: peripheral [3] of type Magnet: not mapped",
        "note: peripheral [0]: its PWM/SPI channels are not mapped",
        "note: peripheral [2]: its PWM/SPI channels are not mapped",
        "note: 2 reservoir(s) have no pin in the file: each is given the chain's next bit after pin 15",
    ] {
        assert!(err.contains(note), "'{note}' in:\n{err}");
    }
    let file = dir.join("keys.yaml");
    std::fs::write(&file, PUDDLE_INT_KEYS).expect("write");
    let run = import(&file, "puddle", &dir.join("keys.toml"), &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "integer keys are read: {err}");
    assert!(err.contains("pi (the high-voltage driver's pins"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A board in the shape of PurpleDrop's v7.0 file: one grid whose origin is off its pitch's
/// lattice (refused before), and reservoirs below interior columns, beside cells with no
/// electrode.
const PD_V7_LIKE: &str = r#"{"layout": {"grids": [
   {"origin": [11.25, 8.5], "pitch": 2.5, "pins": [
     [1, 2, 3, 4, 5],
     [6, null, 7, null, 8],
     [9, null, 10, null, 11],
     [12, 13, 14, 15, 16]]}],
  "peripherals": [
   {"class": "reservoir", "type": "fourtier", "id": 1, "origin": [16.25, 12.25],
    "electrodes": [{"id": "A", "pin": 20}, {"id": "B", "pin": 21}, {"id": "C", "pin": 22}, {"id": "D", "pin": 23}, {"id": "E", "pin": 24}]}
  ]}}"#;

#[test]
fn purpledrop_a_single_grid_off_its_lattice_imports_with_ports_beside_missing_cells() {
    let (p, err) = purpledrop("pd-v7", PD_V7_LIKE, &[]);
    assert_eq!((p.grid.rows, p.grid.cols), (4, 5), "{err}");
    assert_eq!(p.reservoirs.len(), 1, "{err}");
    // (16.25, 12.25) is half a pitch left of (1,2)'s centre, inside the array: (1,2) is no
    // edge electrode, but it is beside the missing (1,1) and (1,3), as a port may be.
    assert_eq!((p.reservoirs[0].port, p.reservoirs[0].relays), ([1, 2], 5));
}
