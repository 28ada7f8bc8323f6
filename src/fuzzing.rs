//! The parsers a user's file reaches, bytes in: the entry points of the fuzz targets (`fuzz/`)
//! and of the test that replays their corpora. Each returns for any input — an error is the
//! expected answer to most — and must never panic, hang or allocate without bound.

use crate::assay::Protocol;
use crate::profile::Profile;
use crate::profile::import::{Format, import_text};
use crate::route::rl::Policy;
use crate::vision::detect::Detector;
use crate::vision::register::Registration;
use crate::vision::source::decode_image;
use std::path::Path;
use std::sync::OnceLock;

/// A chip profile as TOML (parsed and validated).
pub fn profile(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Profile::from_toml(text, "fuzz.toml");
    }
}

/// An assay protocol as TOML (parsed, then planned on the default chip when it parses).
pub fn protocol(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    static CHIP: OnceLock<Profile> = OnceLock::new();
    if let Ok(protocol) = Protocol::from_toml(text, "fuzz.toml") {
        let _ = crate::assay::Plan::new(&protocol, CHIP.get_or_init(Profile::default_embedded));
    }
}

/// An ONNX routing policy (parsed, its contract checked, one decision run when it passes).
/// A panic that the policy loader catches (tract's, on a malformed file) is an error it
/// reports, not a crash: the fuzzer's own panic hook, which aborts, is told to let those pass.
pub fn model(data: &[u8]) {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let outer = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !crate::route::rl::in_tract_guard() {
                outer(info);
            }
        }));
    });
    let _ = Policy::from_bytes(data, Path::new("fuzz.onnx"));
}

/// A camera frame as PNG or JPEG (decoded, then read by a detector for a 10×10 array over
/// the middle 80 % of the frame, whatever its size).
pub fn image(data: &[u8]) {
    let Ok(frame) = decode_image(data, Path::new("fuzz.png")) else {
        return;
    };
    let (w, h) = (f64::from(frame.width()), f64::from(frame.height()));
    let (x0, y0, x1, y1) = (0.1 * w, 0.1 * h, 0.9 * w, 0.9 * h);
    if let Ok(reg) = Registration::from_corners([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], 10, 10) {
        let _ = Detector::single_frame(reg).detect(&frame);
    }
}

/// A chip file of another tool as `format` (imported into a profile and validated).
fn chip_file(data: &[u8], format: Format) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = import_text(text, "fuzz", format, "fuzz", Some([640, 480]));
    }
}

/// A PurpleDrop board definition (JSON).
pub fn purpledrop(data: &[u8]) {
    chip_file(data, Format::Purpledrop);
}

/// A Puddle architecture file (YAML or JSON).
pub fn puddle(data: &[u8]) {
    chip_file(data, Format::Puddle);
}

/// An OpenDrop hardware definition (C header).
pub fn opendrop(data: &[u8]) {
    chip_file(data, Format::Opendrop);
}

/// A MicroDrop device file (SVG).
pub fn microdrop(data: &[u8]) {
    chip_file(data, Format::Microdrop);
}

/// A BioViz chip file.
pub fn bioviz(data: &[u8]) {
    chip_file(data, Format::Bioviz);
}

/// An MFSim assay graph (converted into a protocol for the default chip).
pub fn mfsim(data: &[u8]) {
    static CHIP: OnceLock<Profile> = OnceLock::new();
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::assay::mfsim::import(text, "fuzz.txt", CHIP.get_or_init(Profile::default_embedded));
    }
}

/// An oscilloscope measurement CSV (read as charge times, then as capacitances).
pub fn measurements(data: &[u8]) {
    use crate::study::measure::{Charging, read_from};
    let _ = read_from(data, "fuzz.csv", Charging::Time { threshold: 0.632 }, 1e-3);
    let _ = read_from(data, "fuzz.csv", Charging::Capacitance { resistance: 1e6 }, 1e-3);
}
