//! A short fuzzing run of every decoder over the repository's corpus (the long run is
//! `cargo run --profile fuzz -p fuzz -- --cases 1000000`, docs/fuzzing.md).

use std::path::Path;
use std::time::Duration;

use fuzz::Target;

#[test]
fn every_decoder_survives_a_short_fuzzing_run() {
    let corpus_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    for target in Target::ALL {
        let corpus = fuzz::corpus(target, Some(&corpus_dir)).unwrap();
        let outcome = fuzz::fuzz(target, &corpus, 5_000, 7, |_| {});
        assert!(
            outcome.panics.is_empty(),
            "{}: {} panics, the first on {:?}",
            target.name(),
            outcome.panics.len(),
            outcome.panics[0]
        );
        assert!(
            outcome.slowest.0 < Duration::from_secs(2),
            "{}: a decode took {:?}",
            target.name(),
            outcome.slowest.0
        );
        // Mutations must reach past the first check: some inputs decode.
        assert!(outcome.accepted > 0, "{}: nothing decoded", target.name());
    }
}

/// The corpus in the repository holds every built-in seed as it is encoded today: an encoding
/// change that left it stale would make the fuzzer start from old formats only.
#[test]
fn the_corpus_holds_the_built_in_seeds() {
    let corpus_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    for target in Target::ALL {
        let corpus = fuzz::corpus(target, Some(&corpus_dir)).unwrap();
        for (index, seed) in fuzz::seeds(target).iter().enumerate() {
            assert!(
                corpus.contains(seed),
                "{}: seed {index} is not in the corpus: run `orca-fuzz --write-corpus fuzz/corpus`",
                target.name()
            );
        }
    }
}
