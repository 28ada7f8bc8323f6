//! The fuzz corpora (`fuzz/corpus/<target>/`, seeds and what `cargo fuzz` kept) replayed
//! through the entry points the fuzz targets call (`dmfb::fuzzing`): every input is answered
//! without a panic. The fuzzer itself (`fuzz/README.md`) holds each input to a second; here
//! a generous bound only catches a hang in the debug build.

use std::path::Path;
use std::time::{Duration, Instant};

/// A fuzz target's entry point.
type Entry = fn(&[u8]);

/// Each target with its entry point.
const TARGETS: [(&str, Entry); 11] = [
    ("profile", dmfb::fuzzing::profile),
    ("protocol", dmfb::fuzzing::protocol),
    ("model", dmfb::fuzzing::model),
    ("image", dmfb::fuzzing::image),
    ("purpledrop", dmfb::fuzzing::purpledrop),
    ("puddle", dmfb::fuzzing::puddle),
    ("opendrop", dmfb::fuzzing::opendrop),
    ("microdrop", dmfb::fuzzing::microdrop),
    ("bioviz", dmfb::fuzzing::bioviz),
    ("mfsim", dmfb::fuzzing::mfsim),
    ("measurements", dmfb::fuzzing::measurements),
];

#[test]
fn every_fuzz_corpus_input_is_answered_without_a_panic() {
    let corpora = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (target, entry) in TARGETS {
        let dir = corpora.join(target);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("corpus entry").path())
            .collect();
        inputs.sort();
        assert!(inputs.len() >= 3, "{target}: only {} inputs", inputs.len());
        let (mut slowest, mut total) = (Duration::ZERO, Duration::ZERO);
        for input in &inputs {
            let bytes = std::fs::read(input).expect("corpus input");
            let start = Instant::now();
            entry(&bytes);
            let took = start.elapsed();
            assert!(took < Duration::from_secs(20), "{}: {took:?}", input.display());
            slowest = slowest.max(took);
            total += took;
        }
        eprintln!(
            "{target}: {} inputs in {total:.2?} (slowest {slowest:.2?})",
            inputs.len()
        );
    }
}
