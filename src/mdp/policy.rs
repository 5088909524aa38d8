//! The stochastic policy: a softmax over actions with temperature β, and the schedule that
//! anneals β during training.
//!
//! * `authors` backup: `π(a|s) = softmax_a(β · (r(s') + γ·V(s')))` — the authors'
//!   `find_stochastic_policy`, with β = 20 hard-coded there ("amplify"); here β is a parameter.
//! * `soft` backup: `π(a|s) = softmax_a(β · (r(s) + γ·V(s')))`, consistent with the soft
//!   value iteration in [`super::value`] (the `r(s)` term cancels in the softmax).
//!
//! Log-probabilities are computed in log space (`βQ − logsumexp βQ`) and kept in double
//! precision, so no probability is ever rounded to zero before it is scored. Probabilities,
//! which drive visitation propagation and sampling, are kept in single precision: that halves
//! the memory traffic of the visitation kernel, and the visitation they produce agrees with a
//! double-precision computation to about 1e-6 (the golden-file test checks 1e-3).
//!
//! The paper calls its policy an "annealed softmax" (Alg. 2). The authors' public code keeps β
//! constant at 20; [`SoftmaxSchedule`] makes β a function of the training step — constant (the
//! default, as the code), or annealed linearly or geometrically from `start` to `end`.

use super::grid::{Grid, N_ACTIONS};
use super::simd::{exp, fmax, ln};
use super::value::Backup;
use crate::error::{Error, Result};
use crate::simd::simd_dispatch;
use serde::{Deserialize, Serialize};

/// A policy over the four actions for every state, stored per action (structure of arrays).
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    /// The grid.
    pub grid: Grid,
    /// `π(a|s)` as `prob[a][s]` (single precision).
    pub prob: [Vec<f32>; N_ACTIONS],
    /// `log π(a|s)` as `log_prob[a][s]`.
    pub log_prob: [Vec<f64>; N_ACTIONS],
}

impl Policy {
    /// Builds a policy from per-action logits `logit[a][s]` (normalised per state).
    pub fn from_logits(grid: Grid, mut logit: [Vec<f64>; N_ACTIONS]) -> Result<Self> {
        for (a, l) in logit.iter().enumerate() {
            if l.len() != grid.len() {
                return Err(Error::shape("Policy::from_logits", &[&[l.len()], &[grid.len()]], "one logit per state"));
            }
            // A branch-free scan first (it vectorises); the position only when something is wrong.
            if l.iter().fold(false, |bad, v| bad | v.is_nan() | (*v == f64::INFINITY)) {
                let s = l.iter().position(|v| v.is_nan() || *v == f64::INFINITY).expect("found above");
                return Err(Error::invalid(
                    "policy logits",
                    format!("action {a} at cell {:?} is {}", grid.cell(s), l[s]),
                ));
            }
        }
        let prob = normalise(&mut logit);
        let log_prob = logit;
        if log_prob[0].iter().fold(false, |bad, v| bad | v.is_nan()) {
            let s = log_prob[0].iter().position(|v| v.is_nan()).expect("found above");
            return Err(Error::invalid(
                "policy logits",
                format!("every action has zero probability at cell {:?}", grid.cell(s)),
            ));
        }
        Ok(Policy { grid, prob, log_prob })
    }

    /// The uniform random policy (the paper's "Random" row).
    pub fn uniform(grid: Grid) -> Self {
        let n = grid.len();
        Policy {
            grid,
            prob: std::array::from_fn(|_| vec![0.25f32; n]),
            log_prob: std::array::from_fn(|_| vec![0.25f64.ln(); n]),
        }
    }

    /// The policy of a solved MDP: softmax over `β · Q(s, a)` with `Q` as the backup defines it.
    pub fn from_values(
        grid: Grid,
        reward: &[f64],
        value: &[f64],
        discount: f64,
        backup: Backup,
        beta: f64,
    ) -> Result<Self> {
        if reward.len() != grid.len() || value.len() != grid.len() {
            return Err(Error::shape(
                "Policy::from_values",
                &[&[reward.len()], &[value.len()], &[grid.len()]],
                "one reward and value per state",
            ));
        }
        // Authors: Q(s, a) = r(s') + γV(s'), a function of the next cell only; soft: the r(s)
        // term is the same for every action and cancels in the softmax, so Q = γV(s').
        let next_term: Vec<f64> = match backup {
            Backup::Authors => reward.iter().zip(value).map(|(r, v)| beta * (r + discount * v)).collect(),
            Backup::Soft => value.iter().map(|v| beta * discount * v).collect(),
        };
        Self::from_logits(grid, shifted(grid, &next_term))
    }
}

/// For a per-cell plane `f`, the four planes `f(step(s, a))` (moves off the grid stay put).
fn shifted(g: Grid, f: &[f64]) -> [Vec<f64>; N_ACTIONS] {
    let c = g.cols;
    let mut out: [Vec<f64>; N_ACTIONS] = std::array::from_fn(|_| vec![0.0; g.len()]);
    let [right, up, left, down] = &mut out;
    for x in 0..g.rows {
        let row = &f[x * c..(x + 1) * c];
        let (r, l) = (&mut right[x * c..(x + 1) * c], &mut left[x * c..(x + 1) * c]);
        r[..c - 1].copy_from_slice(&row[1..]);
        r[c - 1] = row[c - 1];
        l[1..].copy_from_slice(&row[..c - 1]);
        l[0] = row[0];
        let above = if x + 1 < g.rows { &f[(x + 1) * c..(x + 2) * c] } else { row };
        let below = if x > 0 { &f[(x - 1) * c..x * c] } else { row };
        up[x * c..(x + 1) * c].copy_from_slice(above);
        down[x * c..(x + 1) * c].copy_from_slice(below);
    }
    out
}

simd_dispatch! {
    /// Per state: `log π = l − max l − log Σ exp(l − max l)`, written over the logits in place,
    /// and `π = exp(l − max l) / Σ exp(l − max l)`, returned. The exponentials are computed once,
    /// in double precision, summed there and kept in single precision for `π`; the sum lies in
    /// [1, 4], so its logarithm needs no special cases. A state whose logits are all −∞ gets NaN
    /// (reported by the caller).
    fn normalise(logit: &mut [Vec<f64>; N_ACTIONS]) -> [Vec<f32>; N_ACTIONS] {
        let n = logit[0].len();
        let mut m = vec![0.0; n];
        {
            let l: [&[f64]; N_ACTIONS] = std::array::from_fn(|a| &logit[a][..n]);
            for (s, out) in m.iter_mut().enumerate() {
                *out = fmax(fmax(l[0][s], l[1][s]), fmax(l[2][s], l[3][s]));
            }
        }
        let mut sum = vec![0.0; n];
        let mut prob: [Vec<f32>; N_ACTIONS] = std::array::from_fn(|_| vec![0.0; n]);
        for (l, p) in logit.iter().zip(prob.iter_mut()) {
            for (((acc, &x), &mx), p) in sum.iter_mut().zip(&l[..n]).zip(&m).zip(&mut p[..n]) {
                let e = exp(x - mx);
                *acc += e;
                *p = e as f32;
            }
        }
        // `m` becomes the log-normaliser, `sum` the probability scale.
        for (m, s) in m.iter_mut().zip(sum.iter_mut()) {
            *m += ln(*s);
            *s = 1.0 / *s;
        }
        for (l, p) in logit.iter_mut().zip(prob.iter_mut()) {
            for (((x, p), &lse), &scale) in l[..n].iter_mut().zip(&mut p[..n]).zip(&m).zip(&sum) {
                *x -= lse;
                *p *= scale as f32;
            }
        }
        prob
    }
}

/// How β changes over training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anneal {
    /// β stays at `start`.
    Constant,
    /// β moves linearly from `start` to `end` over `steps` training steps, then stays.
    Linear,
    /// β moves geometrically (log-linearly) from `start` to `end` over `steps`, then stays.
    Geometric,
}

/// The softmax temperature β as a function of the training step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoftmaxSchedule {
    /// β at step 0 (default 20, the authors' constant).
    pub start: f64,
    /// β after annealing (default 20).
    pub end: f64,
    /// Steps over which β is annealed (default 0).
    pub steps: u64,
    /// Shape of the schedule (default `constant`).
    pub anneal: Anneal,
}

impl Default for SoftmaxSchedule {
    fn default() -> Self {
        SoftmaxSchedule { start: 20.0, end: 20.0, steps: 0, anneal: Anneal::Constant }
    }
}

impl SoftmaxSchedule {
    /// Checks that β stays positive and finite.
    pub fn validate(&self) -> Result<()> {
        let ok = |b: f64| b > 0.0 && b.is_finite();
        if !ok(self.start) || !ok(self.end) {
            return Err(Error::invalid(
                "softmax schedule",
                format!("β must be positive (start {}, end {})", self.start, self.end),
            ));
        }
        Ok(())
    }

    /// β at training step `step`.
    pub fn beta_at(&self, step: u64) -> f64 {
        if self.anneal == Anneal::Constant || self.steps == 0 {
            return if self.anneal == Anneal::Constant { self.start } else { self.end };
        }
        let f = (step.min(self.steps) as f64) / self.steps as f64;
        match self.anneal {
            Anneal::Linear => self.start + (self.end - self.start) * f,
            Anneal::Geometric => (self.start.ln() + (self.end.ln() - self.start.ln()) * f).exp(),
            Anneal::Constant => unreachable!("handled above"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::value::{value_iteration, ValueIterationConfig};
    use super::*;

    #[test]
    fn rows_are_distributions_for_both_backups() {
        let g = Grid { rows: 7, cols: 9 };
        let r: Vec<f64> = (0..g.len()).map(|s| ((s * 31) % 7) as f64 * -0.3).collect();
        for backup in [Backup::Authors, Backup::Soft] {
            let cfg = ValueIterationConfig { backup, tolerance: 1e-8, ..Default::default() };
            let v = value_iteration(g, &r, &cfg, 20.0).unwrap();
            let p = Policy::from_values(g, &r, &v.value, 0.9, backup, 20.0).unwrap();
            for s in 0..g.len() {
                let total: f64 = (0..4).map(|a| p.prob[a][s] as f64).sum();
                assert!((total - 1.0).abs() < 1e-6);
                assert!((0..4).all(|a| p.prob[a][s] >= 0.0));
                assert!((0..4).all(
                    |a| (p.log_prob[a][s].exp() - p.prob[a][s] as f64).abs() <= 1e-6 * p.prob[a][s] as f64 + 1e-38
                ));
                let lse: f64 = (0..4).map(|a| p.log_prob[a][s].exp()).sum();
                assert!((lse - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn authors_policy_scores_reward_plus_discounted_value_of_the_next_cell() {
        // 1×3 grid, r = [0, 0, 1], V given: from the middle, right scores β(1 + γV₂),
        // left β(0 + γV₀), up/down stay: β(0 + γV₁).
        let g = Grid { rows: 1, cols: 3 };
        let (r, v) = ([0.0, 0.0, 1.0], [0.5, 1.0, 2.0]);
        let p = Policy::from_values(g, &r, &v, 0.9, Backup::Authors, 2.0).unwrap();
        let logits = [2.0 * (1.0 + 0.9 * 2.0), 2.0 * 0.9, 2.0 * 0.45, 2.0 * 0.9];
        let lse = logits.iter().map(|l: &f64| l.exp()).sum::<f64>().ln();
        for (a, l) in logits.iter().enumerate() {
            assert!((p.log_prob[a][1] - (l - lse)).abs() < 1e-12, "action {a}");
        }
    }

    #[test]
    fn schedules_anneal_between_their_ends() {
        let lin = SoftmaxSchedule { start: 1.0, end: 21.0, steps: 10, anneal: Anneal::Linear };
        assert_eq!(lin.beta_at(0), 1.0);
        assert_eq!(lin.beta_at(5), 11.0);
        assert_eq!(lin.beta_at(99), 21.0);
        let geo = SoftmaxSchedule { anneal: Anneal::Geometric, start: 1.0, end: 100.0, steps: 2 };
        assert!((geo.beta_at(1) - 10.0).abs() < 1e-12);
        assert_eq!(SoftmaxSchedule::default().beta_at(1000), 20.0);
        assert!(SoftmaxSchedule { start: 0.0, ..Default::default() }.validate().is_err());
    }
}
