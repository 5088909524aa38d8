//! Shared helpers for integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The authors' reference data, or `None` after saying loudly that it is missing — outside CI;
/// under CI (`CI=true`) a missing folder fails the test (see `kinirl::io::reference_dir_for_test`).
pub fn reference_dir(test: &str) -> Option<PathBuf> {
    kinirl::io::reference_dir_for_test(test)
}

/// The golden file as JSON.
pub fn golden(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("golden/demo_input.json")).expect("golden file readable");
    serde_json::from_str(&text).expect("golden file is JSON")
}

/// A nested JSON array flattened to f64s.
pub fn flat(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(flat).collect(),
        serde_json::Value::Number(n) => vec![n.as_f64().expect("number")],
        other => panic!("not a numeric array: {other}"),
    }
}

/// Largest absolute difference.
pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}
