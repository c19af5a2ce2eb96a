//! The corpus regression test: every committed input of `corpus/<target>/` (the seed inputs of
//! [`pwa_fuzz::seeds`], with the crashes and edge cases of issue 15, and any input a fuzzing run
//! found) is fed to its harness, which checks that the reader returns a valid value or a clear
//! error and never panics. The seeds are also checked to be committed as generated.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

#[test]
fn every_corpus_input_gives_a_value_or_a_clear_error() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let mut failures = Vec::new();
    let mut count = 0;
    for (target, harness) in pwa_fuzz::TARGETS {
        let mut files: Vec<_> = std::fs::read_dir(root.join(target))
            .unwrap_or_else(|e| panic!("corpus/{target}: {e}"))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for f in files {
            let bytes = std::fs::read(&f).unwrap();
            count += 1;
            if catch_unwind(AssertUnwindSafe(|| harness(&bytes))).is_err() {
                failures.push(f.display().to_string());
            }
        }
    }
    assert!(
        failures.is_empty(),
        "inputs that broke a harness: {failures:?}"
    );
    assert!(count >= pwa_fuzz::seeds().len(), "{count} inputs");
}

#[test]
fn the_seeds_are_committed_as_generated() {
    // Regenerate with `cargo run -p pwa-fuzz --example write_corpus`.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    for (target, name, bytes) in pwa_fuzz::seeds() {
        let path = root.join(target).join(&name);
        let committed = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            committed == bytes,
            "{} differs from its generator",
            path.display()
        );
    }
}
