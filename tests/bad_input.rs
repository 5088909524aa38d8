//! Bad input gets a clear error naming the file, field or index — never a panic trace, never
//! silent clamping.

use kinirl::data::features::{input_channels, FeatureConfig, NanPolicy, Normalisation};
use kinirl::data::sample::{PathPolicy, Sample, TimedPath};
use kinirl::Tensor;
use std::process::Command;

fn sample_with(past: Vec<(i64, i64)>, future: Vec<(i64, i64)>) -> Sample {
    let times = |n: usize| (0..n).map(|i| i as f64 * 0.1).collect();
    Sample {
        source: "x.mat".into(),
        feat: Tensor::from_vec(&[5, 80, 80], (0..5 * 6400).map(|i| (i % 200) as f32).collect()).unwrap(),
        past: TimedPath { times: times(past.len()), cells: past },
        future: TimedPath { times: times(future.len()), cells: future },
        cover: None,
        cost: None,
    }
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("kinirl-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn a_path_that_skips_a_cell_names_the_file_and_index_and_can_be_repaired() {
    let future = vec![(40, 40), (40, 41), (40, 43), (41, 43)];
    let past: Vec<(i64, i64)> = (30..40).map(|x| (x, 40)).collect();
    let path = temp("gap.mat");
    sample_with(past, future).write(&path).unwrap();
    let e = Sample::read(&path, PathPolicy::Error).unwrap_err().to_string();
    assert!(e.contains("gap.mat") && e.contains("future_traj") && e.contains("index 2"), "{e}");
    let fixed = Sample::read(&path, PathPolicy::Repair).unwrap();
    assert_eq!(fixed.future.cells, vec![(40, 40), (40, 41), (40, 42), (40, 43), (41, 43)]);
}

#[test]
fn nan_features_are_refused_or_filled_on_request() {
    let past: Vec<(i64, i64)> = (30..40).map(|x| (x, 40)).collect();
    let mut s = sample_with(past, vec![(40, 40), (41, 40)]);
    s.feat.data_mut()[2 * 6400 + 5 * 80 + 7] = f32::NAN;
    let norm = Normalisation { variance: (1.0, 1.0), red: (100.0, 30.0), green: (100.0, 30.0), blue: (100.0, 30.0) };
    let e = input_channels(&s, &norm, &FeatureConfig::default()).unwrap_err().to_string();
    assert!(e.contains("x.mat") && e.contains("channel 2") && e.contains("(5, 7)"), "{e}");
    let cfg = FeatureConfig { nan: NanPolicy::FillMean, ..FeatureConfig::default() };
    let (x, _) = input_channels(&s, &norm, &cfg).unwrap();
    assert!(x.first_non_finite().is_none());
}

#[test]
fn the_cli_reports_errors_without_a_panic_trace() {
    let bin = env!("CARGO_BIN_EXE_kinirl");
    let not_mat = temp("not-a-mat.mat");
    std::fs::write(&not_mat, b"hello, this is not a MAT-file").unwrap();
    let bad_cfg = temp("bad.json");
    std::fs::write(&bad_cfg, r#"{"train": {"lr": 0.001, "learning_rate": 2}}"#).unwrap();
    let weights = temp("weights.pth");
    std::fs::write(&weights, b"PK\x03\x04 a zip file").unwrap();
    let no_samples = temp("no-samples");
    std::fs::create_dir_all(&no_samples).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["predict", "--sample", not_mat.to_str().unwrap(), "--weights", "w", "--mean-std", "m"], "not-a-mat.mat"),
        (
            vec!["train", "--data", "/nonexistent", "--out", "/tmp/x", "--config", bad_cfg.to_str().unwrap()],
            "learning_rate",
        ),
        (vec!["import-torch", weights.to_str().unwrap(), "/tmp/out.safetensors"], "zip"),
        (vec!["sweep", "run", "experiments/quick.json", "--shard", "3/2"], "shard"),
        (vec!["realism", "--samples", no_samples.to_str().unwrap(), "--mean-std", "m.mat"], "no .mat sample files"),
    ];
    for (args, needle) in cases {
        let out = Command::new(bin).args(&args).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    // A missing file is named once with the system's reason once (not repeated by the chain).
    let missing = temp("missing.pth");
    let _ = std::fs::remove_file(&missing);
    let out =
        Command::new(bin).args(["import-torch", missing.to_str().unwrap(), "/tmp/out.safetensors"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.matches("missing.pth").count(), 1, "{err}");
    assert_eq!(err.matches("os error").count(), 1, "{err}");
}
