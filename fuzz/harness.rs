//! What each fuzz target does with its input, shared by the fuzz targets (`fuzz_targets/`) and
//! by the regression test that replays kept inputs on stable (`tests/fuzz_regressions.rs`).
//! Any input must give a value or an error — never a panic, a hang or an allocation beyond a
//! bound (the fuzz runs set `-rss_limit_mb`, `-malloc_limit_mb` and `-timeout`; see
//! `docs/FUZZING.md`). Each returns whether the input was accepted, so that the regression
//! test can check that its valid seeds still reach the code behind the parser.

use kinirl::data::features::Normalisation;
use kinirl::data::mat::MatFile;
use kinirl::data::sample::{PathPolicy, Sample};
use std::path::Path;

/// A fuzz target: what it does with one input, and whether it was accepted.
pub type Target = fn(&[u8]) -> bool;

/// The targets by name (the directory names under `tests/fuzz-regressions/`).
pub const TARGETS: [(&str, Target); 4] =
    [("mat", mat), ("pth", pth), ("safetensors", safetensors), ("experiment", experiment)];

/// The MAT-file reader, and a sample and a normalisation read from what it parsed (accepted:
/// a sample).
pub fn mat(data: &[u8]) -> bool {
    let Ok(m) = MatFile::parse(Path::new("fuzz.mat"), data) else {
        return false;
    };
    let _ = Sample::from_mat(&m, PathPolicy::Repair);
    let _ = Normalisation::from_mat(&m);
    Sample::from_mat(&m, PathPolicy::Error).is_ok()
}

/// The pickle reader of the authors' legacy `.pth` checkpoints.
pub fn pth(data: &[u8]) -> bool {
    kinirl::nn::torch_import::parse_torch_legacy(Path::new("fuzz.pth"), data).is_ok()
}

/// A kinirl safetensors checkpoint: tensors, metadata and the network they make.
pub fn safetensors(data: &[u8]) -> bool {
    kinirl::nn::checkpoint::parse_model(Path::new("fuzz.safetensors"), data).is_ok()
}

/// An experiment file, parsed strictly and expanded into its runs (accepted: planned).
pub fn experiment(data: &[u8]) -> bool {
    let path = Path::new("fuzz.json");
    kinirl::experiment::Experiment::parse(path, data).is_ok_and(|(exp, _)| exp.plan(path).is_ok())
}
