//! Atomic file output.
//!
//! Nothing is lost: every artefact (samples, checkpoints, tables, figures) is written to a
//! temporary file in the destination directory and renamed into place, so a reader never sees
//! a half-written file and an interrupted run leaves the previous version intact.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically (temp file + fsync + rename), creating parent directories.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::invalid("output path", format!("{} has no file name", path.display())))?;
    let tmp = dir.join(format!(".{}.{}.tmp", file_name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json_atomic<S: serde::Serialize>(path: &Path, value: &S) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::invalid("JSON output", format!("{}: {e}", path.display())))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Reads a whole file, naming it in the error.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// The code version recorded in every artefact and compared before anything is reused: the
/// crate version and the fingerprint of the compiled sources (`KINIRL_SOURCE_HASH`, set by
/// `build.rs`: everything under `src/`, `Cargo.toml`, `Cargo.lock` and `build.rs`), e.g.
/// `0.1.0+src.1f0c…`. Two builds with the same version computed from the same code; an edit to
/// documentation alone keeps it.
pub fn code_version() -> String {
    concat!(env!("CARGO_PKG_VERSION"), "+src.", env!("KINIRL_SOURCE_HASH")).to_string()
}

/// The git commit the binary was built from (`-dirty` when the compiled files differ from it;
/// empty outside a git checkout): recorded beside the code version, for the reader.
pub fn git_commit() -> &'static str {
    env!("KINIRL_GIT_REV")
}

/// What `kinirl --version` prints: the code version and the git commit.
pub const VERSION: &str =
    concat!(env!("CARGO_PKG_VERSION"), "+src.", env!("KINIRL_SOURCE_HASH"), " (git ", env!("KINIRL_GIT_REV"), ")");

/// Where the authors' reference data folder should be: `KINIRL_REFERENCE_DIR`, or
/// `../shared/reference` beside the crate.
fn reference_location() -> std::path::PathBuf {
    std::env::var_os("KINIRL_REFERENCE_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")))
}

/// The authors' reference data folder (see [`reference_dir`]) when it is there.
pub fn find_reference_dir() -> Option<std::path::PathBuf> {
    let dir = reference_location();
    (dir.join("upstream-example").is_dir() && dir.join("golden").is_dir()).then_some(dir)
}

/// The authors' published weights (`upstream-example/example_weights6.34.pth` of the reference
/// folder), or an error naming `who` needed them when the folder is not at hand.
pub fn authors_weights(who: &str) -> crate::error::Result<std::path::PathBuf> {
    let dir = find_reference_dir().ok_or_else(|| {
        crate::error::Error::invalid(who, "the authors' reference folder (their weights) is not at hand: set KINIRL_REFERENCE_DIR (or, where the command has it, give --weights)")
    })?;
    Ok(dir.join("upstream-example/example_weights6.34.pth"))
}

/// The authors' reference data folder: `KINIRL_REFERENCE_DIR`, or `../shared/reference` beside
/// the crate. `None` — after saying so loudly on stderr, naming `who` needed it — when it is
/// absent, so that nothing that needs it passes in silence.
pub fn reference_dir(who: &str) -> Option<std::path::PathBuf> {
    let found = find_reference_dir();
    if found.is_none() {
        eprintln!(
            "\n*** REFERENCE DATA MISSING: {} not found; `{who}` checked NOTHING. \
             Set KINIRL_REFERENCE_DIR to the authors' reference folder. ***\n",
            reference_location().display()
        );
    }
    found
}

/// [`reference_dir`] for a test: outside CI a missing folder is `None` (said loudly, and the
/// test checks nothing); under CI (`CI=true`) it fails the test, since CI must check fidelity.
pub fn reference_dir_for_test(test: &str) -> Option<std::path::PathBuf> {
    let found = reference_dir(test);
    assert!(
        found.is_some() || std::env::var("CI").as_deref() != Ok("true"),
        "`{test}`: the authors' reference data is missing at {}, and CI=true: CI must provide it \
         (KINIRL_REFERENCE_DIR, .ci/run)",
        reference_location().display()
    );
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp_files() {
        let dir = std::env::temp_dir().join(format!("kinirl-io-{}", std::process::id()));
        let path = dir.join("sub").join("out.txt");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
