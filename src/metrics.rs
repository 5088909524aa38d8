//! The paper's metrics (§4.2) and a few more.
//!
//! * **NLL** of the demonstrated future path under a policy, `−Σ_t log π(a_t|s_t)` over the
//!   path's transitions, divided by the number of **points** on the path (the authors'
//!   `compute_nll` normalisation). Computed in log space. A step of probability zero makes the
//!   NLL `+∞`; it is counted in [`Nll::zero_probability_steps`] and never turned into 0, NaN or a
//!   clipped value.
//! * **Hausdorff distance**: the symmetric Hausdorff distance (in cells) between the demonstrated
//!   path and a path sampled from the policy, `max(h(A, B), h(B, A))` with
//!   `h(A, B) = max_{a∈A} min_{b∈B} |a − b|`, averaged over N sampled paths (default 1000).
//!   Samples start at the path's first cell and take as many steps as the path has points, as
//!   the authors' `traj_sample`.
//! * Beyond the paper: ADE/FDE, the mean and final displacement of predicted paths, and their
//!   minimum over the first K samples. Both paths move one cell per step from the same start,
//!   and point `k` of the prediction is compared with point `k` of the demonstration, for
//!   `k = 1 … n − 1` (`n` points on the demonstration; the common start `k = 0` is left out):
//!   aligned in steps, not in time — a forecast at another speed is compared with the
//!   demonstration's point of the same step count. FDE is the displacement at `k = n − 1`. A
//!   prediction shorter than the demonstration (the EKF's mean path, which ends at its horizon
//!   or the grid's edge) is held at its last point.
//! * [`mean_ci`]: a mean with its 95% confidence interval (Student t).

use crate::error::{Error, Result};
use crate::mdp::grid::{Cell, Grid};
use crate::mdp::policy::Policy;
use crate::mdp::sample::sample_path;
use rand::Rng;
use serde::Serialize;

/// Negative log-likelihood of one path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Nll {
    /// `−Σ log π / points`, or `+∞` when a step has probability zero.
    pub value: f64,
    /// Transitions whose probability under the policy is exactly zero.
    pub zero_probability_steps: usize,
    /// Transitions scored (`points − 1`).
    pub transitions: usize,
    /// Points on the path (the normaliser).
    pub points: usize,
}

/// NLL of `path` under `policy`; `source` names the path in errors (non-4-connected steps).
pub fn nll(policy: &Policy, path: &[Cell], source: &str) -> Result<Nll> {
    nll_seq(std::slice::from_ref(policy), path, source)
}

/// NLL under a time-indexed policy: transition `t` is scored by `policies[min(t, len − 1)]`
/// (a single policy is a stationary one).
pub fn nll_seq(policies: &[Policy], path: &[Cell], source: &str) -> Result<Nll> {
    let g = policies.first().ok_or_else(|| Error::invalid("NLL", "no policy"))?.grid;
    g.check_path(path, source)?;
    let mut sum = 0.0;
    let mut zero = 0;
    for (t, w) in path.windows(2).enumerate() {
        let a = Grid::action_between(w[0], w[1]).expect("checked to be 4-connected");
        let lp = policies[t.min(policies.len() - 1)].log_prob(a, g.index(w[0]));
        if lp == f64::NEG_INFINITY {
            zero += 1;
        } else {
            sum -= lp;
        }
    }
    let value = if zero > 0 { f64::INFINITY } else { sum / path.len() as f64 };
    Ok(Nll { value, zero_probability_steps: zero, transitions: path.len() - 1, points: path.len() })
}

fn dist(a: Cell, b: Cell) -> f64 {
    (((a.0 - b.0).pow(2) + (a.1 - b.1).pow(2)) as f64).sqrt()
}

/// Directed Hausdorff distance `max_{a∈A} min_{b∈B} |a − b|`.
fn directed(a: &[Cell], b: &[Cell]) -> f64 {
    a.iter()
        .map(|&p| b.iter().map(|&q| (p.0 - q.0).pow(2) + (p.1 - q.1).pow(2)).min().unwrap_or(i64::MAX))
        .max()
        .map_or(0.0, |d| (d as f64).sqrt())
}

/// Symmetric Hausdorff distance between two non-empty paths.
pub fn hausdorff(a: &[Cell], b: &[Cell]) -> f64 {
    directed(a, b).max(directed(b, a))
}

/// Sample-based metrics of a policy against one demonstrated path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SampledMetrics {
    /// Mean symmetric Hausdorff distance over the samples.
    pub hausdorff_mean: f64,
    /// Its standard deviation over the samples.
    pub hausdorff_std: f64,
    /// Mean step-aligned displacement (after the common start), averaged over samples.
    pub ade: f64,
    /// Final displacement (at the demo's last point), averaged over samples.
    pub fde: f64,
    /// Minimum ADE over the first `k` samples.
    pub min_ade_k: f64,
    /// Minimum FDE over the first `k` samples.
    pub min_fde_k: f64,
    /// Number of samples.
    pub samples: usize,
    /// K of the min-over-K metrics.
    pub k: usize,
}

/// Samples `n` paths from a (time-indexed) policy at the demo's start and scores them against
/// `demo`.
pub fn sampled_metrics<R: Rng>(
    policies: &[Policy],
    demo: &[Cell],
    n: usize,
    k: usize,
    rng: &mut R,
) -> Result<SampledMetrics> {
    if demo.is_empty() || n == 0 || policies.is_empty() {
        return Err(Error::invalid("sampled metrics", "needs a policy, a non-empty path and at least one sample"));
    }
    let paths: Vec<Vec<Cell>> = (0..n).map(|_| sample_path(policies, demo[0], demo.len(), rng)).collect();
    Ok(score_paths(&paths, demo, k))
}

/// Scores given predicted paths (e.g. sampled, or a single deterministic forecast) against a
/// demonstrated path.
pub fn score_paths(paths: &[Vec<Cell>], demo: &[Cell], k: usize) -> SampledMetrics {
    let n = paths.len();
    let mut h = Vec::with_capacity(n);
    let mut ade = Vec::with_capacity(n);
    let mut fde = Vec::with_capacity(n);
    let last = demo.len() - 1;
    for p in paths {
        h.push(hausdorff(demo, p));
        let at = |k: usize| p[k.min(p.len() - 1)];
        ade.push((1..demo.len()).map(|k| dist(demo[k], at(k))).sum::<f64>() / last.max(1) as f64);
        fde.push(dist(demo[last], at(last)));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let hm = mean(&h);
    let hs = (h.iter().map(|x| (x - hm).powi(2)).sum::<f64>() / n as f64).sqrt();
    let k = k.clamp(1, n);
    SampledMetrics {
        hausdorff_mean: hm,
        hausdorff_std: hs,
        ade: mean(&ade),
        fde: mean(&fde),
        min_ade_k: ade[..k].iter().copied().fold(f64::INFINITY, f64::min),
        min_fde_k: fde[..k].iter().copied().fold(f64::INFINITY, f64::min),
        samples: n,
        k,
    }
}

/// Two-sided 97.5% quantiles of Student's t for 1–30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// A mean with the half-width of its 95% confidence interval. Undefined values (no data, or a
/// single value's interval) are NaN in memory and `null` in JSON.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct MeanCi {
    /// Sample mean.
    #[serde(with = "nan_as_null")]
    pub mean: f64,
    /// Half-width of the 95% interval (`t₀.₉₇₅,ₙ₋₁ · s / √n`; NaN for a single value).
    #[serde(with = "nan_as_null")]
    pub ci95: f64,
    /// Number of values.
    pub n: usize,
}

impl Default for MeanCi {
    /// No data: NaN mean and interval, `n = 0` (shown as `—`).
    fn default() -> Self {
        MeanCi { mean: f64::NAN, ci95: f64::NAN, n: 0 }
    }
}

impl MeanCi {
    /// `mean ± ci95` with `digits` decimals (`—` without data, the mean alone without an
    /// interval).
    pub fn display(&self, digits: usize) -> String {
        if self.n == 0 || self.mean.is_nan() {
            "—".into()
        } else if self.ci95.is_nan() {
            format!("{:.*}", digits, self.mean)
        } else {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.ci95)
        }
    }

    /// As [`MeanCi::display`], but `N.A.` without data (a score the method does not have).
    pub fn display_or_na(&self, digits: usize) -> String {
        if self.n == 0 {
            "N.A.".into()
        } else {
            self.display(digits)
        }
    }

    /// As [`MeanCi::display_or_na`], followed by `(count what)` when `count` values were left
    /// out.
    pub fn display_left_out(&self, digits: usize, count: usize, what: &str) -> String {
        if count > 0 {
            format!("{} ({count} {what})", self.display_or_na(digits))
        } else {
            self.display_or_na(digits)
        }
    }
}

/// Serde for `f64` fields that may be NaN or infinite: `null` in JSON.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes a non-finite value as `null`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    /// Reads `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// Mean and 95% interval of finite values (non-finite values must be filtered by the caller
/// and reported).
pub fn mean_ci(values: &[f64]) -> MeanCi {
    let n = values.len();
    if n == 0 {
        return MeanCi { mean: f64::NAN, ci95: f64::NAN, n };
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return MeanCi { mean, ci95: f64::NAN, n };
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = T975.get(n - 2).copied().unwrap_or(1.96);
    MeanCi { mean, ci95: t * (var / n as f64).sqrt(), n }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_policy_nll_is_log4_times_transitions_over_points() {
        let g = Grid::square(5);
        let path = [(2, 2), (2, 3), (3, 3), (3, 4)];
        let r = nll(&Policy::uniform(g), &path, "t").unwrap();
        assert!((r.value - 4f64.ln() * 3.0 / 4.0).abs() < 1e-12);
        assert_eq!((r.transitions, r.points, r.zero_probability_steps), (3, 4, 0));
        assert!(nll(&Policy::uniform(g), &[(2, 2), (3, 3)], "f.mat").unwrap_err().to_string().contains("index 1"));
    }

    #[test]
    fn zero_probability_steps_are_counted_not_hidden() {
        let g = Grid::square(3);
        let logit = std::array::from_fn(|a| vec![if a == 0 { 0.0 } else { f64::NEG_INFINITY }; 9]);
        let p = Policy::from_logits(g, logit).unwrap();
        let r = nll(&p, &[(0, 0), (0, 1), (1, 1)], "t").unwrap();
        assert_eq!(r.zero_probability_steps, 1);
        assert_eq!(r.value, f64::INFINITY);
    }

    #[test]
    fn hausdorff_is_symmetric_and_exact_on_small_cases() {
        let a = [(0, 0), (0, 1), (0, 2)];
        let b = [(0, 0), (1, 0), (2, 0)];
        assert!((hausdorff(&a, &b) - 2.0).abs() < 1e-12);
        assert_eq!(hausdorff(&a, &b), hausdorff(&b, &a));
        assert_eq!(hausdorff(&a, &a), 0.0);
        // One far point dominates: max over points of the distance to the other set.
        assert!((hausdorff(&a, &[(0, 0), (3, 4)]) - 13f64.sqrt()).abs() < 1e-12);
        // (3,4)↔(0,2)
    }

    /// ADE over points 1 … n − 1 (the common start left out), step-aligned; a short
    /// prediction is held at its last point.
    #[test]
    fn displacement_metrics_of_a_known_forecast() {
        let demo = [(0, 0), (0, 1), (0, 2)];
        let m = score_paths(&[vec![(0, 0), (1, 1), (2, 2), (2, 3)], demo.to_vec()], &demo, 1);
        assert!((m.ade - (1.0 + 2.0) / 2.0 / 2.0).abs() < 1e-12, "{}", m.ade);
        assert!((m.fde - 1.0).abs() < 1e-12);
        assert!((m.min_ade_k - 1.5).abs() < 1e-12);
        let short = score_paths(&[vec![(0, 0), (1, 0)]], &demo, 1);
        assert!((short.ade - (2f64.sqrt() + 5f64.sqrt()) / 2.0).abs() < 1e-12, "{}", short.ade);
        assert!((short.fde - 5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn confidence_interval_uses_student_t() {
        let c = mean_ci(&[1.0, 2.0, 3.0]);
        assert_eq!(c.mean, 2.0);
        assert!((c.ci95 - 4.303 * (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(mean_ci(&[5.0]).ci95.is_nan());
    }
}
