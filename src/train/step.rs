//! One training step of each objective, as a function of the network and a prepared batch:
//! the gradient of the objective and what it measured. The optimizer update and everything
//! around it (logs, checkpoints) is the run loop's, in [`super`].
//!
//! [`maxent_irl`] is the paper's Alg. 1 (after Wulfmeier et al. 2015; Ziebart et al. 2008):
//! forward to the reward maps, per demonstration value iteration, policy, expected visitation
//! `E[μ]` and demonstrated visitation `μ_D`, the seed `∂L/∂r = E[μ] − μ_D` injected at the reward
//! map, backward. [`behaviour_cloning`] is the cross-entropy of the demonstrated actions.

use super::batch::{stack, Prepared};
use crate::autograd::{Grads, Tape, Var};
use crate::baselines::bc;
use crate::error::Result;
use crate::irl::{self, IrlSample};
use crate::mdp::{Grid, ValueIterationConfig};
use crate::method::Objective;
use crate::metrics;
use crate::nn::Network;
use crate::tensor::Tensor;
use rayon::prelude::*;

/// Magnitude below which an entry of the IRL gradient seed is treated as zero.
pub const SEED_FLUSH: f64 = 1e-20;

/// Value iteration and visitation of one demonstration of a max-ent IRL step.
#[derive(Clone, Copy, Debug)]
pub struct MdpStats {
    /// `Σ_s |E[μ](s) − μ_D(s)|`.
    pub svf_gap: f64,
    /// Value-iteration sweeps.
    pub vi_iterations: usize,
    /// Final value-iteration residual.
    pub vi_residual: f64,
    /// Whether value iteration met its tolerance before the sweep cap.
    pub vi_converged: bool,
}

/// The tape and every gradient of a traced step.
pub struct Traced {
    /// The step's tape.
    pub tape: Tape<f32>,
    /// The gradient of every node.
    pub grads: Grads<f32>,
    /// The network input node.
    pub input: Var,
    /// The stage-one features node.
    pub features: Var,
    /// The output node.
    pub output: Var,
    /// The parameter nodes, in state-dict order.
    pub params: Vec<Var>,
    /// The first demonstration's IRL quantities (max-ent IRL only).
    pub irl: Option<IrlSample>,
}

/// What one objective step computed.
pub struct Gradient {
    /// `∂L/∂θ` of each parameter tensor, in state-dict order.
    pub grads: Vec<Tensor<f32>>,
    /// The batch's loss: BC's cross-entropy; for max-ent IRL the summed NLL.
    pub loss: f64,
    /// Each demonstration's NLL under the current policy.
    pub nll: Vec<f64>,
    /// Each demonstration's MDP statistics (max-ent IRL only).
    pub mdp: Option<Vec<MdpStats>>,
    /// Everything on the tape, when traced.
    pub traced: Option<Traced>,
}

/// The network's forward pass over a batch, on a tape.
struct Recorded {
    tape: Tape<f32>,
    params: Vec<Var>,
    input: Var,
    features: Var,
    output: Var,
}

impl Recorded {
    fn new(net: &Network, batch: &[Prepared]) -> Result<Recorded> {
        let mut tape = Tape::<f32>::new();
        let params = net.record_params(&mut tape);
        let input = tape.input(stack(batch)?);
        let fwd = net.forward(&mut tape, input, &params)?;
        Ok(Recorded { tape, params, input, features: fwd.features, output: fwd.output })
    }

    fn grid(&self) -> Grid {
        let s = self.tape.value(self.input).shape();
        Grid { rows: s[2], cols: s[3] }
    }

    /// Sample `i`'s block of the output.
    fn output_of(&self, i: usize, n: usize) -> &[f32] {
        let out = self.tape.value(self.output).data();
        let per = out.len() / n;
        &out[i * per..(i + 1) * per]
    }

    /// Every parameter's gradient (zeros where none flowed), and the tape when traced.
    fn finish(self, g: Grads<f32>, trace: bool, irl: Option<IrlSample>) -> (Vec<Tensor<f32>>, Option<Traced>) {
        let grads = self
            .params
            .iter()
            .map(|&p| g.get(p).cloned().unwrap_or_else(|| Tensor::zeros(self.tape.value(p).shape())))
            .collect();
        let traced = trace.then_some(Traced {
            tape: self.tape,
            grads: g,
            input: self.input,
            features: self.features,
            output: self.output,
            params: self.params,
            irl,
        });
        (grads, traced)
    }
}

/// The objective's step on `batch`; `vi` and `beta` are the MDP's (max-ent IRL only). `trace`
/// keeps the tape and every gradient.
pub fn step(
    objective: Objective,
    net: &Network,
    batch: &[Prepared],
    vi: &ValueIterationConfig,
    beta: f64,
    trace: bool,
) -> Result<Gradient> {
    match objective {
        Objective::MaxEntIrl => maxent_irl(net, batch, vi, beta, trace),
        Objective::BehaviourCloning => behaviour_cloning(net, batch, trace),
    }
}

/// Steps 2–4 of Alg. 1 for every demonstration of a batch, in parallel, from the network's
/// reward maps `[N, 1, H, W]`: value iteration, the softmax policy π, the expected visitation
/// `E[μ]` of π and the demonstrated `μ_D` (see [`irl::irl_sample`]).
pub fn demonstrations(
    grid: Grid,
    rewards: &Tensor<f32>,
    batch: &[Prepared],
    vi: &ValueIterationConfig,
    beta: f64,
) -> Result<Vec<IrlSample>> {
    let hw = grid.len();
    batch
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let reward = irl::reward_map(grid, &rewards.data()[i * hw..(i + 1) * hw]);
            irl::irl_sample(grid, &reward, &p.future, vi, beta, &p.source)
        })
        .collect()
}

/// Maximum-entropy deep IRL, one iteration of the paper's Alg. 1 without the parameter update.
pub fn maxent_irl(
    net: &Network,
    batch: &[Prepared],
    vi: &ValueIterationConfig,
    beta: f64,
    trace: bool,
) -> Result<Gradient> {
    // 1. Forward: the reward map r = f_θ(x) of every demonstration.
    let rec = Recorded::new(net, batch)?;
    let grid = rec.grid();
    // 2–4. Value iteration on r, the policy π, E[μ] and μ_D, per demonstration.
    let mut demos = demonstrations(grid, rec.tape.value(rec.output), batch, vi, beta)?;
    // 5. The NLL's gradient at the reward map, ∂L/∂r = E[μ] − μ_D. Visitation far from the
    //    start is astronomically small (1e-60 and less); in f32, multiplied through the
    //    layers, such values become subnormal, which makes every backward GEMM they reach
    //    several times slower, so entries below `SEED_FLUSH` (negligible against visitation
    //    counts of order 1) are set to zero.
    let flush = |v: f64| if v.abs() < SEED_FLUSH { 0.0 } else { v as f32 };
    let seed: Vec<f32> = demos.iter().flat_map(|d| d.seed().into_iter().map(flush)).collect();
    let seed = Tensor::from_vec(rec.tape.value(rec.output).shape(), seed)?;
    // 6. Backward: ∂L/∂θ = (∂r/∂θ)ᵀ (E[μ] − μ_D), summed over the batch.
    let g = if trace {
        rec.tape.backward_with_seed(rec.output, &seed)?
    } else {
        rec.tape.param_grads_with_seed(rec.output, &seed)?
    };
    let nll: Vec<f64> = demos.iter().map(|d| d.nll.value).collect();
    let mdp = demos
        .iter()
        .map(|d| MdpStats {
            svf_gap: d.svf_gap(),
            vi_iterations: d.value.iterations,
            vi_residual: d.value.residual,
            vi_converged: d.value.converged,
        })
        .collect();
    let first = trace.then(|| demos.swap_remove(0));
    let (grads, traced) = rec.finish(g, trace, first);
    Ok(Gradient { grads, loss: nll.iter().sum(), nll, mdp: Some(mdp), traced })
}

/// Behaviour cloning, one step without the parameter update: forward to the action logits, the
/// cross-entropy `L = −Σ_t log π(a_t | s_t)` of the demonstrated actions, backward.
pub fn behaviour_cloning(net: &Network, batch: &[Prepared], trace: bool) -> Result<Gradient> {
    let mut rec = Recorded::new(net, batch)?;
    let grid = rec.grid();
    let n = batch.len();
    let nll = (0..n)
        .into_par_iter()
        .map(|i| {
            let policy = bc::policy(grid, rec.output_of(i, n))?;
            Ok(metrics::nll(&policy, &batch[i].future, &batch[i].source)?.value)
        })
        .collect::<Result<Vec<f64>>>()?;
    let paths: Vec<&[crate::mdp::Cell]> = batch.iter().map(|p| p.future.as_slice()).collect();
    let targets = bc::action_targets(grid, &paths)?;
    let loss = bc::loss(&mut rec.tape, rec.output, targets)?;
    let g = if trace { rec.tape.backward(loss)? } else { rec.tape.param_grads(loss)? };
    let loss_value = rec.tape.value(loss).data()[0] as f64;
    let (grads, traced) = rec.finish(g, trace, None);
    Ok(Gradient { grads, loss: loss_value, nll, mdp: None, traced })
}
