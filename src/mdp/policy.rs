//! The stochastic policy: a softmax over actions with temperature β, and the schedule that
//! anneals β during training.
//!
//! * `authors` backup: `π(a|s) = softmax_a(β · (r(s') + γ·V(s')))` — the authors'
//!   `find_stochastic_policy`, with β = 20 hard-coded there ("amplify"); here β is a parameter.
//! * `soft` backup: `π(a|s) = softmax_a(β · (r(s) + γ·V(s')))`, consistent with the soft
//!   value iteration in [`super::value`] (the `r(s)` term cancels in the softmax).
//!
//! Log-probabilities are computed in log space (`βQ − logsumexp βQ`) and in double precision,
//! so no probability is ever rounded to zero before it is scored; they are computed when asked
//! for ([`Policy::log_prob`], from the logits and each state's normaliser, which are kept):
//! only the NLL reads them, at the cells of a path, and the logarithm per state was a fifth of
//! the policy's arithmetic. Probabilities, which drive visitation propagation and sampling,
//! are kept in single precision: that halves the memory traffic of the visitation kernel, and
//! the visitation they produce agrees with a double-precision computation to about 1e-6 (the
//! golden-file test checks 1e-3).
//!
//! The paper calls its policy an "annealed softmax" (Alg. 2). The authors' public code keeps β
//! constant at 20; [`SoftmaxSchedule`] makes β a function of the training step — constant (the
//! default, as the code), or annealed linearly or geometrically from `start` to `end`.

use super::grid::{repeat_edge_rows, Grid, N_ACTIONS};
use super::simd::{exp, fmax, ln};
use super::value::Backup;
use crate::error::{Error, Result};
use crate::simd::simd_dispatch;
use serde::{Deserialize, Serialize};

/// A policy over the four actions for every state, stored per action (structure of arrays).
#[derive(Clone, Debug)]
pub struct Policy {
    /// The grid.
    pub grid: Grid,
    /// `π(a|s)` as `prob[a][s]` (single precision).
    pub prob: [Vec<f32>; N_ACTIONS],
    /// The logits.
    logits: Logits,
    /// `Σ_a exp(l[a][s] − max_a l[a][s])` per state, in [1, 4] (NaN when every logit is −∞).
    norm: Vec<f64>,
}

/// Where a policy's logits come from.
#[derive(Clone, Debug)]
enum Logits {
    /// `l[a][s]` per action (a network's output, the EKF's, the uniform policy's).
    PerAction([Vec<f64>; N_ACTIONS]),
    /// A solved MDP's: `l[a][s]` is `β·Q(s')`, a function of the next cell `s'` only, kept once
    /// per cell in a buffer of rows `cols + 2` wide with a ghost cell around the grid that
    /// repeats the edge cell (a move off the grid stays put), so that the four logits of a
    /// cell are its four neighbours in the buffer.
    OfNextCell(Vec<f64>),
}

/// Two policies are equal when their grids, probabilities, normalisers and logits are, however
/// the logits are kept.
impl PartialEq for Policy {
    fn eq(&self, other: &Self) -> bool {
        self.grid == other.grid
            && self.prob == other.prob
            && self.norm == other.norm
            && (0..self.grid.len()).all(|s| (0..N_ACTIONS).all(|a| self.logit(a, s) == other.logit(a, s)))
    }
}

impl Policy {
    /// Builds a policy from per-action logits `logit[a][s]` (normalised per state).
    pub fn from_logits(grid: Grid, logit: [Vec<f64>; N_ACTIONS]) -> Result<Self> {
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
        let policy = Policy::normalised(grid, logit);
        if policy.norm.iter().fold(false, |bad, v| bad | v.is_nan()) {
            let s = policy.norm.iter().position(|v| v.is_nan()).expect("found above");
            return Err(Error::invalid(
                "policy logits",
                format!("every action has zero probability at cell {:?}", grid.cell(s)),
            ));
        }
        Ok(policy)
    }

    /// The policy of logits `logit[a][s]`: their softmax per state (see [`normalise`]).
    fn normalised(grid: Grid, logit: [Vec<f64>; N_ACTIONS]) -> Self {
        let n = grid.len();
        let mut prob: [Vec<f32>; N_ACTIONS] = std::array::from_fn(|_| vec![0.0; n]);
        let mut norm = vec![0.0; n];
        {
            let [p0, p1, p2, p3] = &mut prob;
            let [l0, l1, l2, l3] = &logit;
            normalise([l0, l1, l2, l3], [p0, p1, p2, p3], &mut norm);
        }
        Policy { grid, prob, logits: Logits::PerAction(logit), norm }
    }

    /// The logit `l[a][s]`.
    #[inline]
    fn logit(&self, a: usize, s: usize) -> f64 {
        match &self.logits {
            Logits::PerAction(l) => l[a][s],
            Logits::OfNextCell(q) => {
                let (k, w) = (padded(self.grid, s), self.grid.cols + 2);
                q[[k + 1, k + w, k - 1, k - w][a]]
            }
        }
    }

    /// `log π(a|s)`: `l − max l − log Σ exp(l − max l)` over the state's logits `l`.
    #[inline]
    pub fn log_prob(&self, a: usize, s: usize) -> f64 {
        let l = |b: usize| self.logit(b, s);
        l(a) - (fmax(fmax(l(0), l(1)), fmax(l(2), l(3))) + ln(self.norm[s]))
    }

    /// The uniform random policy (the paper's "Random" row).
    pub fn uniform(grid: Grid) -> Self {
        let n = grid.len();
        Policy::normalised(grid, std::array::from_fn(|_| vec![0.0; n]))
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
        // term is the same for every action and cancels in the softmax, so Q = γV(s'). β·Q of
        // each cell goes into a buffer with a ghost cell around the grid that repeats the edge.
        let (rows, c) = (grid.rows, grid.cols);
        let w = c + 2;
        let mut q = vec![0.0; (rows + 2) * w];
        for (x, (r, v)) in reward.chunks_exact(c).zip(value.chunks_exact(c)).enumerate() {
            let row = &mut q[(x + 1) * w..(x + 2) * w];
            let cells = &mut row[1..=c];
            match backup {
                Backup::Authors => {
                    cells.iter_mut().zip(r.iter().zip(v)).for_each(|(q, (r, v))| *q = beta * (r + discount * v))
                }
                Backup::Soft => cells.iter_mut().zip(v).for_each(|(q, v)| *q = beta * discount * v),
            }
            (row[0], row[c + 1]) = (row[1], row[c]);
        }
        repeat_edge_rows(&mut q, rows, w);
        // A branch-free scan first (it vectorises); the cell only when something is wrong.
        if q.iter().fold(false, |bad, v| bad | !v.is_finite()) {
            let s = (0..grid.len()).find(|&s| !q[padded(grid, s)].is_finite()).expect("found above");
            return Err(Error::invalid(
                "policy",
                format!("β·Q is {} at cell {:?} (reward or value not finite)", q[padded(grid, s)], grid.cell(s)),
            ));
        }
        // The logits of a row's cells are the buffer's rows shifted by one column either
        // way, and the rows below and above.
        let n = grid.len();
        let mut prob: [Vec<f32>; N_ACTIONS] = std::array::from_fn(|_| vec![0.0; n]);
        let mut norm = vec![0.0; n];
        for x in 0..rows {
            let k = (x + 1) * w + 1;
            let [p0, p1, p2, p3] = prob.each_mut().map(|p| &mut p[x * c..(x + 1) * c]);
            let logit = [&q[k + 1..][..c], &q[k + w..][..c], &q[k - 1..][..c], &q[k - w..][..c]];
            normalise(logit, [p0, p1, p2, p3], &mut norm[x * c..(x + 1) * c]);
        }
        Ok(Policy { grid, prob, logits: Logits::OfNextCell(q), norm })
    }
}

/// Where state `s` lies in [`Logits::OfNextCell`]'s buffer (rows `cols + 2` wide, after a
/// ghost row and a ghost column).
fn padded(grid: Grid, s: usize) -> usize {
    (s / grid.cols + 1) * (grid.cols + 2) + s % grid.cols + 1
}

simd_dispatch! {
    /// Per state: `π = exp(l − max l) / Σ exp(l − max l)` of the logits `l` into `prob`, and
    /// the sum into `norm`, for equally long runs of states. The exponentials are computed
    /// once, in double precision, summed there and kept in single precision for `π`; the sum
    /// lies in [1, 4], so its logarithm ([`Policy::log_prob`]) needs no special cases. A state
    /// whose logits are all −∞ gets NaN (reported by the caller).
    fn normalise(logit: [&[f64]; N_ACTIONS], prob: [&mut [f32]; N_ACTIONS], norm: &mut [f64]) -> () {
        let n = norm.len();
        let [l0, l1, l2, l3] = logit;
        let (l0, l1, l2, l3) = (&l0[..n], &l1[..n], &l2[..n], &l3[..n]);
        let [p0, p1, p2, p3] = prob;
        let (p0, p1, p2, p3) = (&mut p0[..n], &mut p1[..n], &mut p2[..n], &mut p3[..n]);
        for s in 0..n {
            let (e, sum) = softmax([l0[s], l1[s], l2[s], l3[s]]);
            let scale = (1.0 / sum) as f32;
            norm[s] = sum;
            p0[s] = e[0] as f32 * scale;
            p1[s] = e[1] as f32 * scale;
            p2[s] = e[2] as f32 * scale;
            p3[s] = e[3] as f32 * scale;
        }
    }
}

/// `exp(l − max l)` of a state's four logits and their sum `((e₀ + e₁) + e₂) + e₃`, with
/// `max l = max(max(l₀, l₁), max(l₂, l₃))`. The maximum's own term is `exp(0) = 1` exactly,
/// so three exponentials are computed, not four: of each pair the smaller (`q`, `t`), and the
/// smaller of the pairs' maxima (`u`); each goes through [`exp`] as the very logit it is, so
/// every term has the bits `exp(l_a − max l)` gives (a tie gives `exp(0) = 1` either way) —
/// unless every logit is −∞, where the sum, and so `norm` and `π`, are NaN either way and the
/// caller reports it.
#[inline(always)]
fn softmax([a, b, c, d]: [f64; N_ACTIONS]) -> ([f64; N_ACTIONS], f64) {
    let (ab, cd) = (a > b, c > d);
    let (p, q) = if ab { (a, b) } else { (b, a) };
    let (r, t) = if cd { (c, d) } else { (d, c) };
    let left = p > r;
    let m = if left { p } else { r };
    let u = if left { r } else { p };
    let (eq, et, eu) = (exp(q - m), exp(t - m), exp(u - m));
    // The pair maxima's terms: 1 for the one that is the maximum, `eu` for the other.
    let (ep, er) = if left { (1.0, eu) } else { (eu, 1.0) };
    let e = [if ab { ep } else { eq }, if ab { eq } else { ep }, if cd { er } else { et }, if cd { et } else { er }];
    (e, ((e[0] + e[1]) + e[2]) + e[3])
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

    /// β at training step `step`; exactly `end` from step `steps` on (the β evaluation and
    /// model selection use, which a geometric `exp(ln …)` would miss by a rounding error).
    pub fn beta_at(&self, step: u64) -> f64 {
        if self.anneal == Anneal::Constant {
            return self.start;
        }
        if step >= self.steps {
            return self.end;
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
                    |a| (p.log_prob(a, s).exp() - p.prob[a][s] as f64).abs() <= 1e-6 * p.prob[a][s] as f64 + 1e-38
                ));
                let lse: f64 = (0..4).map(|a| p.log_prob(a, s).exp()).sum();
                assert!((lse - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_uniform_policy_is_a_quarter_per_action() {
        let p = Policy::uniform(Grid { rows: 3, cols: 4 });
        for (a, s) in [(0, 0), (3, 11), (1, 5)] {
            assert_eq!(p.prob[a][s], 0.25);
            assert_eq!(p.log_prob(a, s).to_bits(), 0.25f64.ln().to_bits());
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
            assert!((p.log_prob(a, 1) - (l - lse)).abs() < 1e-12, "action {a}");
        }
    }

    #[test]
    fn from_values_equals_from_logits_of_the_next_cells_and_rejects_non_finite_values() {
        // Grids with one row and one column too, where the ghost cells are on both sides.
        for g in [Grid { rows: 5, cols: 6 }, Grid { rows: 1, cols: 4 }, Grid { rows: 3, cols: 1 }] {
            let r: Vec<f64> = (0..g.len()).map(|s| ((s * 13) % 5) as f64 * 0.2).collect();
            let v: Vec<f64> = (0..g.len()).map(|s| ((s * 7) % 11) as f64 * 0.3).collect();
            for backup in [Backup::Authors, Backup::Soft] {
                let p = Policy::from_values(g, &r, &v, 0.9, backup, 20.0).unwrap();
                let mut logit: [Vec<f64>; N_ACTIONS] = std::array::from_fn(|a| {
                    (0..g.len())
                        .map(|s| {
                            let n = g.index(g.step(g.cell(s), a));
                            match backup {
                                Backup::Authors => 20.0 * (r[n] + 0.9 * v[n]),
                                Backup::Soft => 20.0 * 0.9 * v[n],
                            }
                        })
                        .collect()
                });
                assert_eq!(p, Policy::from_logits(g, logit.clone()).unwrap(), "{g:?} {backup:?}");
                // The comparison sees a logit that differs in its last bit.
                logit[2][g.len() - 1] = f64::from_bits(logit[2][g.len() - 1].to_bits() ^ 1);
                assert_ne!(p, Policy::from_logits(g, logit).unwrap());
            }
        }
        let g = Grid { rows: 5, cols: 6 };
        let r = vec![0.1; g.len()];
        let mut bad = vec![0.3; g.len()];
        bad[8] = f64::NAN;
        let err = Policy::from_values(g, &r, &bad, 0.9, Backup::Authors, 20.0).unwrap_err().to_string();
        assert!(err.contains(&format!("{:?}", g.cell(8))), "{err}");
    }

    /// Three exponentials give the bits of four: on ties, signed zeros, −∞ and spread logits.
    #[test]
    fn softmax_of_three_exponentials_has_the_bits_of_four() {
        let values = [0.0, -0.0, 1.5, -1.5, 1.5, -700.0, -800.0, f64::NEG_INFINITY, 3.25, 1e-300, -2.0];
        let mut cases = 0;
        for &a in &values {
            for &b in &values {
                for &c in &values {
                    for &d in &values {
                        let l = [a, b, c, d];
                        let m = fmax(fmax(a, b), fmax(c, d));
                        if m == f64::NEG_INFINITY {
                            continue;
                        }
                        let want = l.map(|v| exp(v - m));
                        let (got, sum) = softmax(l);
                        assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{l:?}");
                        assert_eq!(sum.to_bits(), (((want[0] + want[1]) + want[2]) + want[3]).to_bits());
                        cases += 1;
                    }
                }
            }
        }
        assert!(cases > 10_000);
    }

    #[test]
    fn schedules_anneal_between_their_ends() {
        let lin = SoftmaxSchedule { start: 1.0, end: 21.0, steps: 10, anneal: Anneal::Linear };
        assert_eq!(lin.beta_at(0), 1.0);
        assert_eq!(lin.beta_at(5), 11.0);
        assert_eq!(lin.beta_at(99), 21.0);
        let geo = SoftmaxSchedule { anneal: Anneal::Geometric, start: 1.0, end: 100.0, steps: 2 };
        assert!((geo.beta_at(1) - 10.0).abs() < 1e-12);
        let to_20 = SoftmaxSchedule { anneal: Anneal::Geometric, start: 1.0, end: 20.0, steps: 100 };
        assert_eq!(to_20.beta_at(100), 20.0, "the schedule ends exactly at `end`");
        assert_eq!(SoftmaxSchedule::default().beta_at(1000), 20.0);
        assert!(SoftmaxSchedule { start: 0.0, ..Default::default() }.validate().is_err());
    }
}
