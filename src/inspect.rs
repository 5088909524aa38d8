//! `kinirl gradcheck`: the autodiff gradients of the real network under the real IRL objective,
//! compared with central finite differences in `f64`.
//!
//! At a chosen training step the trainer's batch is taken, the max-ent seed
//! `E[SVF] − SVF_demo` is computed at the current weights (as the trainer does), and with that
//! seed held fixed the objective `L(θ) = Σ_s r_θ(s) · seed(s)` — the one whose gradient the
//! trainer follows (see [`crate::irl`]) — is checked for a sample of elements of every
//! parameter tensor, in double precision. The report gives, per layer, the worst error; the
//! check fails when any exceeds the tolerance. A backward rule can be broken on purpose
//! ([`Fault`]) to see the check fail.

use crate::autograd::gradcheck::{check, CheckOptions, Report};
use crate::autograd::Fault;
use crate::error::{Error, Result};
use crate::irl::irl_sample;
use crate::mdp::Grid;
use crate::train::{stack, Trainer};
use serde::Serialize;

/// Settings of a gradient check.
#[derive(Clone, Debug)]
pub struct GradcheckConfig {
    /// The training step whose batch and seed are used (1-based).
    pub step: u64,
    /// Samples of the batch used (the first ones).
    pub samples: usize,
    /// Elements checked per parameter tensor.
    pub per_tensor: usize,
    /// Finite-difference step.
    pub eps: f64,
    /// Largest accepted error (`|a − n| / max(1, |a|, |n|)`).
    pub tolerance: f64,
    /// A backward rule broken on purpose.
    pub fault: Option<Fault>,
}

/// One layer's line of the report.
#[derive(Clone, Debug, Serialize)]
pub struct LayerCheck {
    /// Parameter tensor.
    pub name: String,
    /// Elements checked.
    pub checked: usize,
    /// Worst error.
    pub worst_error: f64,
    /// Largest analytic gradient among the checked elements.
    pub max_abs_grad: f64,
    /// Elements whose first finite difference straddled a ReLU kink (checked at ε/100).
    pub kinks: usize,
    /// Whether it is within tolerance.
    pub passed: bool,
}

/// Runs the check on a trainer's network and data.
pub fn gradcheck(trainer: &mut Trainer, cfg: &GradcheckConfig) -> Result<(Vec<LayerCheck>, Report)> {
    let mut batch = trainer.batch(cfg.step.max(1))?;
    batch.truncate(cfg.samples.max(1));
    let x = stack(&batch)?;
    let [n, _, rows, cols] = x.dims4("gradcheck")?;
    let g = Grid { rows, cols };
    let run = trainer.config().clone();
    let net = trainer.net.clone();
    if net.config.output_channels() != 1 {
        return Err(Error::invalid("gradcheck", "the IRL objective needs a reward network (ours or env_only)"));
    }
    let reward = net.predict(&x)?;
    let beta = run.mdp.softmax.beta_at(cfg.step);
    let mut seed = Vec::with_capacity(n * g.len());
    for (i, p) in batch.iter().enumerate() {
        let r: Vec<f64> = reward.data()[i * g.len()..(i + 1) * g.len()].iter().map(|&v| v as f64).collect();
        seed.extend(irl_sample(g, &r, &p.future, &run.mdp.train_vi(), beta, &p.source)?.seed());
    }
    let seed = crate::Tensor::from_vec(reward.shape(), seed)?;
    let x64 = x.cast::<f64>();
    let params: Vec<crate::Tensor<f64>> = net.params.iter().map(|p| p.cast::<f64>()).collect();
    let opts = CheckOptions {
        eps: cfg.eps,
        tolerance: cfg.tolerance,
        max_per_input: cfg.per_tensor,
        seed: cfg.step,
        fault: cfg.fault.clone(),
    };
    let report = check(
        &params,
        |tape, vars| {
            let input = tape.input(x64.clone());
            let out = net.forward(tape, input, vars)?.output;
            let s = tape.input(seed.clone());
            let prod = tape.mul(out, s)?;
            Ok(tape.sum(prod))
        },
        &opts,
    )?;
    let layers = net
        .names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let entries: Vec<_> = report.entries.iter().filter(|e| e.input == i).collect();
            let worst = report.worst_per_input[i];
            LayerCheck {
                name: name.clone(),
                checked: entries.len(),
                worst_error: worst,
                max_abs_grad: entries.iter().map(|e| e.analytic.abs()).fold(0.0, f64::max),
                kinks: entries.iter().filter(|e| e.kink).count(),
                passed: worst <= cfg.tolerance,
            }
        })
        .collect();
    Ok((layers, report))
}
