//! The grid MDP: value iteration, the softmax policy, visitation frequencies and sampling.

pub mod grid;
pub mod policy;
pub mod sample;
mod simd;
pub mod svf;
pub mod value;

pub use grid::{Cell, Grid, ACTIONS, ACTION_NAMES, N_ACTIONS};
pub use policy::{Policy, SoftmaxSchedule};
pub use value::{value_iteration, Backup, Sweep, ValueIterationConfig, ValueResult};

use crate::error::Result;

/// Value iteration followed by the softmax policy: the forward-RL step of the paper's Alg. 1.
pub fn solve(grid: Grid, reward: &[f64], vi: &ValueIterationConfig, beta: f64) -> Result<(ValueResult, Policy)> {
    let v = value_iteration(grid, reward, vi, beta)?;
    let p = Policy::from_values(grid, reward, &v.value, vi.discount, vi.backup, beta)?;
    Ok((v, p))
}
