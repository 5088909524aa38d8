//! Parameter initialisation like PyTorch's, seeded.
//!
//! * Kaiming-normal weights (He et al. 2015; `nn.init.kaiming_normal_` with `a = 0`, fan-in
//!   mode): `w ~ N(0, (√2 / √fan_in)²)`, `fan_in = Cin · k · k`.
//! * PyTorch's default `Conv2d` weights: `kaiming_uniform_(a = √5)`, i.e. `U(±1/√fan_in)`.
//! * Biases: PyTorch's default `U(±1/√fan_in)`.
//!
//! The authors call `init_weights()`, which applies Kaiming-normal to the convs of their
//! `feat_block` — stage one, and in the environment-only network (`OnlyEnvDilated`) also its
//! 1 × 1 output conv, which lives there; stage two keeps PyTorch's default.
//! [`InitScheme::Authors`] reproduces that; [`InitScheme::Kaiming`] applies Kaiming-normal
//! everywhere.

use super::network::ConvLayer;
use crate::tensor::Tensor;
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Which layers get Kaiming-normal weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitScheme {
    /// As the authors' `init_weights()`: Kaiming-normal in `feat_block` (stage one, and the
    /// environment-only head), PyTorch defaults in stage two.
    Authors,
    /// Kaiming-normal for every conv.
    Kaiming,
}

/// Weight and bias of one conv layer, from the stream for (`seed`, layer `index`).
pub fn init_conv(layer: &ConvLayer, kaiming: bool, seed: u64, index: u64) -> (Tensor<f32>, Tensor<f32>) {
    let k = layer.params.kernel;
    let fan_in = (layer.cin * k * k) as f64;
    let bound = 1.0 / fan_in.sqrt();
    let mut rng = crate::rng::stream(seed, "init", index);
    let n = layer.cout * layer.cin * k * k;
    let w: Vec<f32> = if kaiming {
        let normal = Normal::new(0.0, 2f64.sqrt() / fan_in.sqrt()).expect("positive std");
        (0..n).map(|_| normal.sample(&mut rng) as f32).collect()
    } else {
        (0..n).map(|_| rng.random_range(-bound..bound) as f32).collect()
    };
    let b: Vec<f32> = (0..layer.cout).map(|_| rng.random_range(-bound..bound) as f32).collect();
    (
        Tensor::from_vec(&[layer.cout, layer.cin, k, k], w).expect("shape matches"),
        Tensor::from_vec(&[layer.cout], b).expect("shape matches"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autograd::Conv2dParams;

    fn layer(cin: usize, cout: usize, k: usize) -> ConvLayer {
        ConvLayer { name: "l".into(), cin, cout, params: Conv2dParams::plain(k, 1) }
    }

    #[test]
    fn kaiming_normal_has_the_right_spread_and_biases_stay_in_bounds() {
        let l = layer(64, 64, 3);
        let (w, b) = init_conv(&l, true, 3, 0);
        let n = w.len() as f64;
        let mean: f64 = w.data().iter().map(|&x| x as f64).sum::<f64>() / n;
        let var: f64 = w.data().iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        let want = 2.0 / 576.0;
        assert!((var / want - 1.0).abs() < 0.03, "variance {var} vs {want}");
        assert!(mean.abs() < 3.0 * (want / n).sqrt());
        assert!(b.data().iter().all(|&x| x.abs() <= 1.0 / 24.0));
        let (u, _) = init_conv(&layer(30, 64, 1), false, 3, 1);
        let bound = 1.0 / 30f32.sqrt();
        assert!(u.data().iter().all(|&x| x.abs() <= bound));
        assert!(u.data().iter().any(|&x| x.abs() > 0.9 * bound));
    }

    #[test]
    fn initialisation_is_seeded() {
        let l = layer(5, 8, 3);
        assert_eq!(init_conv(&l, true, 1, 0), init_conv(&l, true, 1, 0));
        assert_ne!(init_conv(&l, true, 1, 0).0, init_conv(&l, true, 2, 0).0);
    }
}
