//! Inputs kept from fuzzing (`docs/FUZZING.md`), replayed on stable: every file under
//! `tests/fuzz-regressions/<target>/` goes through the same code as that fuzz target
//! (`fuzz/harness.rs`) and must give a value or an error, never a panic. Files named `seed-*`
//! are valid inputs the fuzz runs start from: they must still be accepted, so that the replay
//! reaches past the parsers; the others are inputs that once crashed a target.

use std::path::Path;

#[path = "../fuzz/harness.rs"]
mod harness;

#[test]
fn kept_fuzz_inputs_give_errors_not_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    for (name, target) in harness::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        let mut seeds = 0;
        for f in &files {
            let accepted = target(&std::fs::read(f).unwrap());
            if f.file_name().unwrap().to_string_lossy().starts_with("seed-") {
                assert!(accepted, "{}: a valid seed input is no longer accepted", f.display());
                seeds += 1;
            }
        }
        eprintln!("{name}: replayed {} kept inputs ({seeds} seeds)", files.len());
        assert!(seeds > 0, "no valid seed input for `{name}` in {}: the replay would test nothing", dir.display());
    }
}
