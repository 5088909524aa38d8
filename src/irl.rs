//! The maximum-entropy deep IRL gradient (the paper's Alg. 1; Wulfmeier et al. 2015; Ziebart
//! et al. 2008).
//!
//! For one demonstration with future path `ζ = (s₀, …, s_{T−1})` and reward map `r = f_θ(x)`:
//!
//! 1. value iteration on `r` and the softmax policy `π` (see [`crate::mdp`]);
//! 2. the expected state visitation `E[μ]` of `π` from `s₀` over `T` time steps;
//! 3. the demonstrated visitation `μ_D` (one count per point of `ζ`);
//! 4. the gradient of the negative log-likelihood at the reward map,
//!    `∂L/∂r = E[μ] − μ_D`, which is injected at `r` with
//!    [`crate::autograd::Tape::backward_with_seed`] and back-propagated into θ.
//!
//! The authors' code does the same with `torch.autograd.backward([r], [-(μ_D − E[μ])])` and an
//! optimizer step (gradient descent on `L`). Per-sample seeds are not divided by the batch
//! size: gradients are summed over the batch, as the authors' code does for any batch size.

use crate::error::Result;
use crate::mdp::grid::{Cell, Grid};
use crate::mdp::{self, svf, Policy, ValueIterationConfig, ValueResult};
use crate::metrics::{self, Nll};

/// The reward map `r = f_θ(x)` of one sample's network output `[1, H, W]`, in `f64` for the MDP.
pub fn reward_map(grid: Grid, output: &[f32]) -> Vec<f64> {
    output[..grid.len()].iter().map(|&v| v as f64).collect()
}

/// Everything the IRL step computes for one demonstration.
#[derive(Clone, Debug)]
pub struct IrlSample {
    /// Value iteration's result.
    pub value: ValueResult,
    /// The policy.
    pub policy: Policy,
    /// `E[μ]`.
    pub expected_svf: Vec<f64>,
    /// `μ_D`.
    pub demo_svf: Vec<f64>,
    /// The demonstration's NLL under the current policy.
    pub nll: Nll,
}

impl IrlSample {
    /// The gradient seed at the reward map, `E[μ] − μ_D`.
    pub fn seed(&self) -> Vec<f64> {
        self.expected_svf.iter().zip(&self.demo_svf).map(|(e, d)| e - d).collect()
    }

    /// `Σ_s |E[μ](s) − μ_D(s)|`: how far the policy's visitation is from the demonstration's.
    pub fn svf_gap(&self) -> f64 {
        self.expected_svf.iter().zip(&self.demo_svf).map(|(e, d)| (e - d).abs()).sum()
    }
}

/// Steps 1–3 (and the NLL) for one demonstration.
pub fn irl_sample(
    grid: Grid,
    reward: &[f64],
    future: &[Cell],
    vi: &ValueIterationConfig,
    beta: f64,
    source: &str,
) -> Result<IrlSample> {
    grid.check_path(future, source)?;
    let (value, policy) = mdp::solve(grid, reward, vi, beta)?;
    let expected_svf = svf::expected_svf(&policy, future[0], future.len())?;
    let demo_svf = svf::demo_svf(grid, future)?;
    let nll = metrics::nll(&policy, future, source)?;
    Ok(IrlSample { value, policy, expected_svf, demo_svf, nll })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mdp::Backup;

    /// Plain gradient descent on a free reward table with the max-ent seed, on a tiny MDP
    /// whose demonstrations run from (3, 0) straight along row 3 to the right: returns the
    /// first and last step's sample and the learned reward.
    fn descend(backup: Backup, beta: f64, lr: f64, steps: usize) -> (IrlSample, IrlSample, Vec<f64>) {
        let g = Grid::square(7);
        let demo: Vec<Cell> = (0..7).map(|y| (3, y)).collect();
        let vi = ValueIterationConfig { tolerance: 1e-8, backup, ..Default::default() };
        let mut reward = vec![0.0; g.len()];
        let first = irl_sample(g, &reward, &demo, &vi, beta, "t").unwrap();
        let mut last = first.clone();
        for _ in 0..steps {
            last = irl_sample(g, &reward, &demo, &vi, beta, "t").unwrap();
            for (r, s) in reward.iter_mut().zip(last.seed()) {
                *r -= lr * s;
            }
        }
        (first, last, reward)
    }

    /// The SVF gap shrinks, the NLL falls, and the learned reward is highest along the
    /// demonstrated row.
    fn assert_descends(first: &IrlSample, last: &IrlSample, reward: &[f64]) {
        let g = Grid::square(7);
        assert!(last.svf_gap() < 0.25 * first.svf_gap(), "gap {} → {}", first.svf_gap(), last.svf_gap());
        assert!(last.nll.value < 0.5 * first.nll.value, "nll {} → {}", first.nll.value, last.nll.value);
        let on: f64 = (0..7).map(|y| reward[g.index((3, y))]).sum::<f64>() / 7.0;
        let off: f64 = (0..7).map(|y| reward[g.index((0, y))]).sum::<f64>() / 7.0;
        assert!(on > off, "on the row {on}, off it {off}");
    }

    #[test]
    fn maxent_gradient_drives_the_svf_gap_down_on_a_tiny_mdp() {
        let (first, last, reward) = descend(Backup::Soft, 1.0, 0.05, 300);
        assert_descends(&first, &last, &reward);
    }

    /// The same with the default configuration's backup and temperature: the authors' backup
    /// (r(s') counted twice in the policy) at β = 20, the setting every experiment trains with.
    #[test]
    fn maxent_gradient_descends_with_the_authors_backup_at_the_default_beta() {
        let beta = crate::config::MdpConfig::default().softmax.start;
        assert_eq!(crate::config::MdpConfig::default().backup, Backup::Authors);
        let (first, last, reward) = descend(Backup::Authors, beta, 0.01, 300);
        assert_descends(&first, &last, &reward);
    }
}
