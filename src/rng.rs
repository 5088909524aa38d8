//! Seeded random streams.
//!
//! Every random draw in kinirl comes from a [`ChaCha8Rng`] derived from the run's seed, a label
//! naming its purpose, and an index (a sample, a scene, a step). Streams therefore never depend
//! on the order in which threads happen to run, and the same seed gives the same numbers
//! whatever the thread count.

pub use rand::rngs::ChaCha8Rng;
use rand::SeedableRng;

use crate::fingerprint::{fnv1a, mix, FNV_OFFSET};

/// FNV-1a hash of a label (stable across platforms and Rust versions).
fn label_hash(label: &str) -> u64 {
    fnv1a(FNV_OFFSET, label.as_bytes())
}

/// The random stream for (`seed`, `label`, `index`).
pub fn stream(seed: u64, label: &str, index: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    let mut state = mix(seed) ^ label_hash(label);
    for (k, chunk) in key.chunks_mut(8).enumerate() {
        state = mix(state ^ mix(index.wrapping_add(k as u64)));
        chunk.copy_from_slice(&state.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, "x", 1), |r, _: u64| Some(r.random())).collect();
        let b: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, "x", 1), |r, _: u64| Some(r.random())).collect();
        let c: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, "x", 2), |r, _: u64| Some(r.random())).collect();
        let d: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, "y", 1), |r, _: u64| Some(r.random())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
