//! Every SIMD variant of the kernels this machine can run (scalar, AVX2, AVX-512; see
//! `kinirl::simd`) gives bit-identical results to the scalar one: value iteration (both
//! backups), the softmax policy, the visitation frequencies, and the convolution forward and
//! backward on its Winograd, im2col and direct paths. Without the override only the widest
//! variant would ever be tested.

use kinirl::autograd::conv::{self, Conv2dParams};
use kinirl::autograd::{PadMode, WinogradTile};
use kinirl::mdp::{svf, value_iteration, Backup, Grid, Policy, Sweep, ValueIterationConfig};
use kinirl::simd::{self, Level};
use kinirl::Tensor;
use rand::{RngExt, SeedableRng};

/// Everything the dispatched kernels compute on one seeded problem, as raw bits.
fn outputs() -> Vec<u64> {
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(7);
    let g = Grid { rows: 37, cols: 41 };
    let reward: Vec<f64> = (0..g.len()).map(|_| rng.random_range(-1.0..0.0)).collect();
    let mut bits = Vec::new();
    for backup in [Backup::Authors, Backup::Soft] {
        let vi = ValueIterationConfig { tolerance: 1e-9, sweep: Sweep::Synchronous, backup, ..Default::default() };
        let v = value_iteration(g, &reward, &vi, 20.0).unwrap();
        let p = Policy::from_values(g, &reward, &v.value, vi.discount, backup, 20.0).unwrap();
        let d = svf::expected_svf(&p, (18, 20), 60).unwrap();
        bits.extend(v.value.iter().map(|x| x.to_bits()));
        bits.extend((0..4).flat_map(|a| (0..g.len()).map(move |s| (a, s))).map(|(a, s)| p.log_prob(a, s).to_bits()));
        bits.extend(p.prob.iter().flatten().map(|x| x.to_bits() as u64));
        bits.extend(d.iter().map(|x| x.to_bits()));
    }
    let mut t = |shape: &[usize]| {
        let n = shape.iter().product();
        Tensor::from_vec(shape, (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()).unwrap()
    };
    // The wide dilated 3×3 layers take the Winograd path (Cin ≥ 16), with reflection and zero
    // padding, with either Winograd algorithm; the narrow 3×3 layer and the 1×1 layers the
    // im2col and direct paths.
    for (cin, kernel, dilation, pad, pad_mode, winograd) in [
        (16, 3, 2, 2, PadMode::Reflect, WinogradTile::F2x2),
        (16, 3, 5, 5, PadMode::Zero, WinogradTile::F2x2),
        (16, 3, 2, 2, PadMode::Reflect, WinogradTile::F4x4),
        (16, 3, 5, 5, PadMode::Zero, WinogradTile::F4x4),
        (5, 3, 1, 1, PadMode::Zero, WinogradTile::F2x2),
        (16, 1, 1, 0, PadMode::Zero, WinogradTile::F2x2),
    ] {
        let p = Conv2dParams { kernel, dilation, pad, pad_mode, relu: true, winograd };
        let (x, w, b) = (t(&[2, cin, 19, 23]), t(&[8, cin, kernel, kernel]), t(&[8]));
        let y = conv::forward(&x, &w, Some(&b), p).unwrap();
        let dy = t(y.shape());
        let (dx, dw, db) = conv::backward(&x, &w, Some(&b), &y, &dy, p, [true; 3]).unwrap();
        for out in [&y, &dx.unwrap(), &dw.unwrap(), &db.unwrap()] {
            bits.extend(out.data().iter().map(|x| x.to_bits() as u64));
        }
    }
    bits
}

#[test]
fn every_available_variant_matches_the_scalar_one() {
    let levels = simd::available();
    eprintln!("SIMD variants on this machine: {levels:?}");
    assert_eq!(levels[0], Level::Scalar);
    let scalar = simd::with_level(Level::Scalar, outputs).unwrap();
    assert!(!scalar.is_empty());
    for &level in &levels[1..] {
        let got = simd::with_level(level, || {
            assert_eq!(simd::level(), level);
            outputs()
        })
        .unwrap();
        let differ = scalar.iter().zip(&got).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{level:?}: {differ} of {} values differ from the scalar variant", scalar.len());
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        assert!(levels.contains(&Level::Avx512), "an AVX-512 machine must test its AVX-512 kernels");
    }
}
