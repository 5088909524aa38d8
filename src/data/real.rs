//! Real samples in the authors' layout: a directory of `.mat` demonstrations such as the
//! authors' published `example_data/` (`demo_input.mat`, `example_input_narrow_trail.mat`
//! beside `data_mean_std.mat`).
//!
//! Every `.mat` file of the directory except `data_mean_std.mat` is a sample; the directory's
//! `data_mean_std.mat`, when present, is the normalisation its samples were recorded with.

use super::sample::{PathPolicy, Sample};
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The normalisation file's name, which is not a sample.
pub const NORMALISATION_FILE: &str = "data_mean_std.mat";

/// The sample files of `dir`, sorted by name.
pub fn sample_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mat") && p.file_name().is_some_and(|n| n != NORMALISATION_FILE))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::invalid(format!("real samples {}", dir.display()), "no .mat sample files in the directory"));
    }
    Ok(files)
}

/// Reads every sample of `dir` (paths must be 4-connected; each on its own file's grid).
pub fn load_samples(dir: &Path) -> Result<Vec<Sample>> {
    sample_files(dir)?.iter().map(|f| Sample::read(f, PathPolicy::Error)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_directory_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("kinirl-real-empty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(NORMALISATION_FILE), b"not read").unwrap();
        let e = load_samples(&dir).unwrap_err().to_string();
        assert!(e.contains("no .mat sample files") && e.contains("kinirl-real-empty"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
