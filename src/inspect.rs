//! `kinirl gradcheck`: the autodiff gradients of the real network under the real IRL objective,
//! compared with central finite differences in `f64`.
//!
//! At a chosen training step the batch that training would see is taken, the max-ent seed
//! `E[SVF] − SVF_demo` is computed at the current weights (as the training step does, without
//! flushing tiny entries), and with that seed held fixed the objective
//! `L(θ) = Σ_s r_θ(s) · seed(s)` — the one whose gradient training follows (see [`crate::irl`])
//! — is checked for a sample of elements of every parameter tensor, in double precision. The report gives, per layer, the worst error; the
//! check fails when any exceeds the tolerance. A backward rule can be broken on purpose
//! ([`Fault`]) to see the check fail.

use crate::autograd::gradcheck::{check, CheckOptions, Report};
use crate::autograd::Fault;
use crate::config::RunConfig;
use crate::data::dataset::Dataset;
use crate::data::sample::PathPolicy;
use crate::error::{Error, Result};
use crate::method::MethodKind;
use crate::nn::{checkpoint, Network};
use crate::train::batch::{stack, Batches};
use crate::train::step::demonstrations;
use serde::Serialize;
use std::fmt;
use std::path::Path;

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

/// What a gradient check found.
#[derive(Clone, Debug)]
pub struct GradcheckReport {
    /// One line per parameter tensor.
    pub layers: Vec<LayerCheck>,
    /// Every checked element.
    pub report: Report,
    /// The tolerance used.
    pub tolerance: f64,
}

impl GradcheckReport {
    /// Parameter tensors beyond the tolerance.
    pub fn failed(&self) -> usize {
        self.layers.iter().filter(|l| !l.passed).count()
    }

    /// Whether every checked element is within the tolerance.
    pub fn passed(&self) -> bool {
        self.failed() == 0 && self.report.passed()
    }
}

impl fmt::Display for GradcheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<28} {:>7} {:>12} {:>12} {:>6}  result",
            "parameter", "checked", "worst error", "max |grad|", "kinks"
        )?;
        for l in &self.layers {
            writeln!(
                f,
                "{:<28} {:>7} {:>12.3e} {:>12.3e} {:>6}  {}",
                l.name,
                l.checked,
                l.worst_error,
                l.max_abs_grad,
                l.kinks,
                if l.passed { "ok" } else { "FAILED" }
            )?;
        }
        write!(
            f,
            "worst error {:.3e} over {} elements (tolerance {:.1e}); {} straddled a ReLU kink at ε = 1e-6 and passed at 1e-8",
            self.report.worst(),
            self.report.entries.len(),
            self.tolerance,
            self.report.entries.iter().filter(|e| e.kink).count()
        )
    }
}

/// Checks the network of `checkpoint` (or, without one, a fresh `method` network initialised
/// from `seed`) on the batch that training step `cfg.step` of a run on the dataset in `data`
/// with settings `run` and `seed` would see.
pub fn gradcheck(
    data: &Path,
    checkpoint: Option<&Path>,
    method: MethodKind,
    run: &RunConfig,
    seed: u64,
    cfg: &GradcheckConfig,
) -> Result<GradcheckReport> {
    run.validate()?;
    let data = Dataset::load(data, PathPolicy::Error)?;
    let net = match checkpoint {
        Some(c) => checkpoint::load_model(c)?.0,
        None => Network::new(method.network(&run.network)?, run.train.init, seed)?,
    };
    let step = cfg.step.max(1);
    let mut batch = Batches::new(&data, run, seed).get(step)?;
    batch.truncate(cfg.samples.max(1));
    let x = stack(&batch)?;
    let [_, _, rows, cols] = x.dims4("gradcheck")?;
    let g = crate::mdp::Grid { rows, cols };
    if net.config.output_channels() != 1 {
        return Err(Error::invalid("gradcheck", "the IRL objective needs a reward network (ours or env_only)"));
    }
    let reward = net.predict(&x)?;
    let beta = run.mdp.softmax.beta_at(cfg.step);
    let seed: Vec<f64> =
        demonstrations(g, &reward, &batch, &run.mdp.train_vi(), beta)?.iter().flat_map(|d| d.seed()).collect();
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
    Ok(GradcheckReport { layers, report, tolerance: cfg.tolerance })
}
