//! Gradient checks by central finite differences in `f64`.
//!
//! For a scalar function `L(θ₁, …, θₘ)` built on a [`Tape<f64>`], the analytic gradient from
//! [`Tape::backward`] is compared with `(L(θ + εeᵢ) − L(θ − εeᵢ)) / 2ε` for each checked
//! element. The error measure is `|g_analytic − g_numeric| / max(1, |g_analytic|, |g_numeric|)`
//! (absolute for small gradients, relative for large ones). A check can fail: see the tests,
//! which break a backward rule on purpose with [`Fault`] and watch the checker catch it.
//!
//! ReLU and max are not differentiable at their kinks, and a trained network has many
//! pre-activations near zero: when a pre-activation lies within ε of its kink, the central
//! difference straddles it and disagrees with the (one-sided) analytic gradient. An element
//! that fails is therefore checked again with the step ε/100; if it passes then, it is
//! reported as a kink (and the finer difference is the one recorded). A wrong backward rule
//! fails at every step size, so it is still caught.

use super::{Fault, Tape, Var};
use crate::error::{Error, Result};
use crate::tensor::Tensor;
use rand::seq::index::sample;

/// How a gradient check runs.
#[derive(Clone, Debug)]
pub struct CheckOptions {
    /// Finite-difference step ε.
    pub eps: f64,
    /// Largest accepted error (see the module documentation).
    pub tolerance: f64,
    /// At most this many elements per input are checked (chosen with a seeded RNG).
    pub max_per_input: usize,
    /// Seed for choosing the elements.
    pub seed: u64,
    /// A backward rule to break on purpose (for demonstrating that the check fails).
    pub fault: Option<Fault>,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions { eps: 1e-6, tolerance: 1e-6, max_per_input: 64, seed: 0, fault: None }
    }
}

/// One checked element.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Entry {
    /// Which input.
    pub input: usize,
    /// Flat index of the element.
    pub index: usize,
    /// Gradient from the backward sweep.
    pub analytic: f64,
    /// Central finite difference.
    pub numeric: f64,
    /// Error measure.
    pub error: f64,
    /// Whether the step ε straddled a kink (the element passed at ε/100).
    pub kink: bool,
}

/// Result of a gradient check.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Every checked element.
    pub entries: Vec<Entry>,
    /// Largest error per input.
    pub worst_per_input: Vec<f64>,
    /// Tolerance used.
    pub tolerance: f64,
}

impl Report {
    /// Largest error over all inputs.
    pub fn worst(&self) -> f64 {
        self.worst_per_input.iter().copied().fold(0.0, f64::max)
    }

    /// Whether every checked element is within tolerance (and something was checked).
    pub fn passed(&self) -> bool {
        !self.entries.is_empty() && self.worst() <= self.tolerance
    }
}

/// Error measure between an analytic and a numeric derivative.
pub fn error_measure(analytic: f64, numeric: f64) -> f64 {
    (analytic - numeric).abs() / 1f64.max(analytic.abs()).max(numeric.abs())
}

/// Checks the gradient of the scalar `f(tape, params)` with respect to every tensor in
/// `inputs`, each recorded as a parameter.
pub fn check<F>(inputs: &[Tensor<f64>], f: F, opts: &CheckOptions) -> Result<Report>
where
    F: Fn(&mut Tape<f64>, &[Var]) -> Result<Var>,
{
    let eval = |values: &[Tensor<f64>]| -> Result<(Tape<f64>, Vec<Var>, Var)> {
        let mut tape = Tape::new();
        tape.set_fault(opts.fault.clone());
        let vars: Vec<Var> =
            values.iter().enumerate().map(|(i, t)| tape.param(t.clone(), &format!("input{i}"))).collect();
        let out = f(&mut tape, &vars)?;
        if tape.value(out).len() != 1 {
            return Err(Error::shape(
                "gradcheck",
                &[tape.value(out).shape()],
                "the checked function must return a scalar",
            ));
        }
        Ok((tape, vars, out))
    };
    let (tape, vars, out) = eval(inputs)?;
    let grads = tape.backward(out)?;
    let mut rng = crate::rng::stream(opts.seed, "gradcheck", 0);
    let mut entries = Vec::new();
    let mut worst_per_input = Vec::new();
    let mut perturbed = inputs.to_vec();
    for (i, input) in inputs.iter().enumerate() {
        let analytic = grads.get(vars[i]).cloned().unwrap_or_else(|| Tensor::zeros(input.shape()));
        let n = input.len();
        let mut chosen: Vec<usize> =
            if n <= opts.max_per_input { (0..n).collect() } else { sample(&mut rng, n, opts.max_per_input).into_vec() };
        chosen.sort_unstable();
        let mut worst = 0.0f64;
        for idx in chosen {
            let x0 = input.data()[idx];
            let mut central = |eps: f64| -> Result<f64> {
                perturbed[i].data_mut()[idx] = x0 + eps;
                let plus = scalar_of(&eval(&perturbed)?);
                perturbed[i].data_mut()[idx] = x0 - eps;
                let minus = scalar_of(&eval(&perturbed)?);
                perturbed[i].data_mut()[idx] = x0;
                Ok((plus - minus) / (2.0 * eps))
            };
            let a = analytic.data()[idx];
            let mut numeric = central(opts.eps)?;
            let mut kink = false;
            if error_measure(a, numeric) > opts.tolerance {
                let fine = central(opts.eps / 100.0)?;
                if error_measure(a, fine) <= opts.tolerance {
                    (numeric, kink) = (fine, true);
                }
            }
            let error = error_measure(a, numeric);
            worst = worst.max(error);
            entries.push(Entry { input: i, index: idx, analytic: a, numeric, error, kink });
        }
        worst_per_input.push(worst);
    }
    Ok(Report { entries, worst_per_input, tolerance: opts.tolerance })
}

fn scalar_of((tape, _, out): &(Tape<f64>, Vec<Var>, Var)) -> f64 {
    tape.value(*out).data()[0]
}

#[cfg(test)]
mod tests {
    use super::super::{Conv2dParams, PadMode};
    use super::*;
    use rand::RngExt;

    fn random(shape: &[usize], seed: u64) -> Tensor<f64> {
        let mut rng = crate::rng::stream(seed, "gradcheck-test", 0);
        let n = shape.iter().product();
        Tensor::from_vec(shape, (0..n).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect()).unwrap()
    }

    /// Contracts any tensor to a scalar with fixed random weights, so that every output
    /// element's gradient matters.
    fn contract(tape: &mut Tape<f64>, y: Var, seed: u64) -> Result<Var> {
        let w = tape.input(random(tape.value(y).shape(), seed));
        let p = tape.mul(y, w)?;
        Ok(tape.sum(p))
    }

    fn assert_passes(name: &str, inputs: Vec<Tensor<f64>>, f: impl Fn(&mut Tape<f64>, &[Var]) -> Result<Var>) {
        let report = check(&inputs, f, &CheckOptions::default()).unwrap();
        assert!(report.passed(), "{name}: worst error {:.3e}", report.worst());
    }

    #[test]
    fn every_primitive_passes() {
        let x = random(&[2, 3, 6, 7], 1);
        let y = random(&[2, 3, 6, 7], 2);
        let c = random(&[3], 3);
        assert_passes("add", vec![x.clone(), y.clone()], |t, v| {
            let o = t.add(v[0], v[1])?;
            contract(t, o, 9)
        });
        assert_passes("sub", vec![x.clone(), y.clone()], |t, v| {
            let o = t.sub(v[0], v[1])?;
            contract(t, o, 9)
        });
        assert_passes("mul", vec![x.clone(), y.clone()], |t, v| {
            let o = t.mul(v[0], v[1])?;
            contract(t, o, 9)
        });
        assert_passes("add_channel", vec![x.clone(), c.clone()], |t, v| {
            let o = t.add_channel(v[0], v[1])?;
            contract(t, o, 9)
        });
        assert_passes("mul_channel", vec![x.clone(), c.clone()], |t, v| {
            let o = t.mul_channel(v[0], v[1])?;
            contract(t, o, 9)
        });
        assert_passes("scale", vec![x.clone()], |t, v| {
            let o = t.scale(v[0], -1.7);
            contract(t, o, 9)
        });
        assert_passes("relu", vec![x.clone()], |t, v| {
            let o = t.relu(v[0]);
            contract(t, o, 9)
        });
        for mode in [PadMode::Zero, PadMode::Reflect] {
            assert_passes("pad", vec![x.clone()], |t, v| {
                let o = t.pad(v[0], 2, mode)?;
                contract(t, o, 9)
            });
        }
        assert_passes("concat", vec![x.clone(), random(&[2, 1, 6, 7], 4)], |t, v| {
            let o = t.concat(&[v[0], v[1], v[0]])?;
            contract(t, o, 9)
        });
        assert_passes("slice_channels", vec![x.clone()], |t, v| {
            let o = t.slice_channels(v[0], 1, 2)?;
            contract(t, o, 9)
        });
        assert_passes("sum/mean", vec![x.clone()], |t, v| {
            let m = t.mean(v[0]);
            let s = t.sum(v[0]);
            let o = t.mul(m, s)?;
            Ok(t.sum(o))
        });
        assert_passes("log_softmax_channels", vec![x.clone()], |t, v| {
            let o = t.log_softmax_channels(v[0])?;
            contract(t, o, 9)
        });
        for (k, d, pad, relu) in [(1, 1, 0, false), (3, 1, 0, false), (3, 2, 2, true), (3, 1, 1, true)] {
            let p = Conv2dParams { pad, pad_mode: PadMode::Reflect, relu, ..Conv2dParams::plain(k, d) };
            assert_passes("conv2d", vec![x.clone(), random(&[4, 3, k, k], 5), random(&[4], 6)], |t, v| {
                let o = t.conv2d(v[0], v[1], Some(v[2]), p)?;
                contract(t, o, 9)
            });
        }
    }

    #[test]
    fn a_broken_backward_rule_is_caught() {
        let x = random(&[1, 2, 5, 5], 7);
        let f = |t: &mut Tape<f64>, v: &[Var]| {
            let r = t.relu(v[0]);
            contract(t, r, 3)
        };
        let good = check(std::slice::from_ref(&x), f, &CheckOptions::default()).unwrap();
        assert!(good.passed());
        let opts = CheckOptions { fault: Some(Fault { op: "relu".into(), factor: 1.01 }), ..CheckOptions::default() };
        let bad = check(&[x], f, &opts).unwrap();
        assert!(!bad.passed(), "a 1% error in relu's backward went unnoticed");
        assert!(bad.worst() > 1e-4);
    }

    #[test]
    fn a_kink_within_the_step_is_recognised_and_a_wrong_rule_there_still_fails() {
        // ReLU at 3e-7: the step 1e-6 straddles the kink (central difference 0.65, not 1).
        let x = Tensor::from_vec(&[1, 1, 1, 2], vec![3e-7, 0.5]).unwrap();
        let f = |t: &mut Tape<f64>, v: &[Var]| {
            let r = t.relu(v[0]);
            Ok(t.sum(r))
        };
        let r = check(std::slice::from_ref(&x), f, &CheckOptions::default()).unwrap();
        assert!(r.passed(), "{r:?}");
        assert!(r.entries[0].kink && !r.entries[1].kink);
        let opts = CheckOptions { fault: Some(Fault { op: "relu".into(), factor: 1.01 }), ..CheckOptions::default() };
        let bad = check(&[x], f, &opts).unwrap();
        assert!(!bad.passed() && bad.entries.iter().all(|e| !e.kink));
    }
}
