//! Content fingerprints: 64-bit FNV-1a over bytes, finished with the SplitMix64 mixer so that
//! nearby inputs get unrelated hashes, written as 16 hex digits.
//!
//! What is fingerprinted: the crate's sources (by `build.rs`, which includes this file, for the
//! code version of [`crate::io::code_version`]), a dataset's files ([`crate::data::dataset`]),
//! and a run's canonical JSON key ([`crate::experiment`]). A file enters with its path relative
//! to the root (`/`-separated), its length and its bytes, so that moving bytes between files or
//! renaming one changes the fingerprint. The file is self-contained (no `crate::` paths) so that
//! the build script can include it.

use std::path::{Path, PathBuf};

/// FNV-1a's offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01B3;

/// FNV-1a of `bytes`, continuing from the state `h` (start from [`FNV_OFFSET`]).
pub fn fnv1a(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| (h ^ b as u64).wrapping_mul(FNV_PRIME))
}

/// SplitMix64 finaliser: a bijective 64-bit mixer.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The fingerprint of one byte string.
pub fn of_bytes(bytes: &[u8]) -> String {
    format!("{:016x}", mix(fnv1a(FNV_OFFSET, bytes)))
}

/// The fingerprint of `files` (in the given order), each entering with its path relative to
/// `root`, its length and its contents. An unreadable file is returned with its error.
pub fn of_files(root: &Path, files: &[PathBuf]) -> Result<String, (PathBuf, std::io::Error)> {
    let mut h = FNV_OFFSET;
    for f in files {
        let bytes = std::fs::read(f).map_err(|e| (f.clone(), e))?;
        let rel = f.strip_prefix(root).unwrap_or(f);
        let name: Vec<String> = rel.components().map(|c| c.as_os_str().to_string_lossy().to_string()).collect();
        h = fnv1a(h, name.join("/").as_bytes());
        h = fnv1a(h, &[0]);
        h = fnv1a(h, &(bytes.len() as u64).to_le_bytes());
        h = fnv1a(h, &bytes);
    }
    Ok(format!("{:016x}", mix(h)))
}

/// Every file under `dir`, recursively, in sorted order; names starting with `.` (editor and
/// temporary files) are skipped.
pub fn walk(dir: &Path) -> Result<Vec<PathBuf>, (PathBuf, std::io::Error)> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| (dir.to_path_buf(), e))?
        .map(|e| e.map(|e| e.path()).map_err(|e| (dir.to_path_buf(), e)))
        .collect::<Result<_, _>>()?;
    entries.retain(|p| !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')));
    entries.sort();
    let mut files = Vec::new();
    for p in entries {
        if p.is_dir() {
            files.extend(walk(&p)?);
        } else {
            files.push(p);
        }
    }
    Ok(files)
}

/// The compiled sources of the crate rooted at `root`: everything under `src/`, `Cargo.toml`,
/// `Cargo.lock` and `build.rs`. Their fingerprint is the code version's.
pub fn crate_sources(root: &Path) -> Result<Vec<PathBuf>, (PathBuf, std::io::Error)> {
    let mut files = walk(&root.join("src"))?;
    files.extend(["Cargo.toml", "Cargo.lock", "build.rs"].map(|f| root.join(f)));
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_see_contents_names_and_boundaries() {
        let dir = std::env::temp_dir().join(format!("kinirl-fingerprint-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let (a, b) = (dir.join("a"), dir.join("sub/b"));
        let write = |x: &[u8], y: &[u8]| {
            std::fs::write(&a, x).unwrap();
            std::fs::write(&b, y).unwrap();
            of_files(&dir, &walk(&dir).unwrap()).unwrap()
        };
        let base = write(b"12", b"3");
        assert_eq!(write(b"12", b"3"), base);
        assert_ne!(write(b"1", b"23"), base, "bytes moved between files");
        assert_ne!(write(b"12", b"4"), base, "contents");
        std::fs::write(dir.join(".swap"), b"x").unwrap();
        assert_eq!(write(b"12", b"3"), base, "dotfiles are skipped");
        std::fs::rename(&b, dir.join("sub/c")).unwrap();
        assert_ne!(of_files(&dir, &walk(&dir).unwrap()).unwrap(), base, "a renamed file");
        assert!(of_files(&dir, &[dir.join("missing")]).is_err());
        assert_eq!(of_bytes(b"abc"), of_bytes(b"abc"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
