//! The training run shared by deep IRL (ours and environment-only) and behaviour cloning:
//! batches, the objective's step, the optimizer, validation-based model selection,
//! checkpoints, resuming, the step log and trace hooks.
//!
//! One step:
//!
//! 1. the next batch of training samples, augmented, as network inputs ([`batch`]);
//! 2. the objective's gradient on it ([`step`]): for deep IRL the paper's Alg. 1 — forward,
//!    value iteration, policy, expected SVF, the seed `E[μ] − μ_D` at the reward map, backward;
//!    for BC the cross-entropy of the demonstrated actions;
//! 3. an optimizer step (Adam, lr 5e-4, weight decay 1e-4 by default, as the authors).
//!
//! Every `validate_every` steps the validation split's mean NLL is computed; the best model by
//! **validation** NLL is kept as `best.safetensors` (the test split is never looked at here).
//! `last.safetensors` and its optimizer state are written at the same times, atomically, and
//! [`Trainer::resume`] continues from them. Every step appends a line to `train_log.jsonl`:
//! NLL, SVF gap, gradient norm per parameter tensor, value-iteration sweeps and residuals, β,
//! time.
//!
//! Every random draw comes from a stream keyed by the seed, the step and the batch slot, so a
//! resumed run continues exactly as an uninterrupted one would, whatever the thread count.

pub mod batch;
pub mod step;

use crate::config::RunConfig;
use crate::data::dataset::{Dataset, Item};
use crate::data::schema::Split;
use crate::error::{Error, Result};
use crate::method::{self, MethodKind, Objective};
use crate::nn::checkpoint::{self, CheckpointMeta};
use crate::nn::optim::Optimizer;
use crate::nn::Network;
use crate::progress::Progress;
use crate::trace::{StepTrace, TraceConfig};
use batch::{prepare, stack, Batches};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What one training step measured.
#[derive(Clone, Debug, Serialize)]
pub struct StepLog {
    /// Step number (1-based).
    pub step: u64,
    /// Mean NLL of the batch's demonstrations under the current policy.
    pub nll: f64,
    /// Mean `Σ|E[SVF] − SVF_demo|` (IRL only).
    pub svf_gap: Option<f64>,
    /// Training loss (BC cross-entropy; for IRL the batch's summed NLL).
    pub loss: f64,
    /// β at this step.
    pub beta: f64,
    /// Norm of the whole gradient.
    pub grad_norm: f64,
    /// Gradient norm per parameter tensor.
    pub grad_norms: BTreeMap<String, f64>,
    /// Weight norm per parameter tensor.
    pub weight_norms: BTreeMap<String, f64>,
    /// Mean value-iteration sweeps (IRL only).
    pub vi_iterations: Option<f64>,
    /// Largest final value-iteration residual (IRL only).
    pub vi_residual: Option<f64>,
    /// Samples whose value iteration hit the iteration cap.
    pub vi_unconverged: usize,
    /// Validation NLL, on validation steps.
    pub val_nll: Option<f64>,
    /// Wall time of the step (s).
    pub seconds: f64,
}

/// Result of a training run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Steps done.
    pub steps: u64,
    /// Best validation NLL and its step.
    pub best_val_nll: f64,
    /// Step of the best checkpoint.
    pub best_step: u64,
    /// The best checkpoint.
    pub best_checkpoint: PathBuf,
    /// Mean wall time per step (s) in this invocation.
    pub seconds_per_step: f64,
}

/// The best model of a run in `dir`, by validation NLL.
pub fn best_checkpoint(dir: &Path) -> PathBuf {
    dir.join("best.safetensors")
}

/// The resumable checkpoint of a run in `dir` (with its optimizer state beside it).
fn last_checkpoint(dir: &Path) -> PathBuf {
    dir.join("last.safetensors")
}

/// A training run: the network, its optimizer, its batches and where its outputs go.
pub struct Trainer<'a> {
    /// The network being trained.
    pub net: Network,
    /// Its optimizer.
    pub opt: Optimizer,
    objective: Objective,
    cfg: RunConfig,
    data: &'a Dataset,
    batches: Batches<'a>,
    seed: u64,
    out: PathBuf,
    step: u64,
    best: (f64, u64),
    run_config: serde_json::Value,
    trace: TraceConfig,
}

impl<'a> Trainer<'a> {
    /// A fresh run of `method` on `data`, writing into `out` (see [`Trainer::resume`] to continue
    /// an earlier one). `run_config` (method, dataset) is recorded in every checkpoint beside the
    /// resolved configuration.
    pub fn new(
        data: &'a Dataset,
        method: MethodKind,
        cfg: RunConfig,
        seed: u64,
        out: &Path,
        run_config: serde_json::Value,
    ) -> Result<Self> {
        cfg.validate()?;
        let network = method.network(&cfg.network)?;
        let (_, objective) = method.training().expect("a method with a network trains it");
        let net = Network::new(network, cfg.train.init, seed)?;
        let opt = Optimizer::new(cfg.train.optimizer_config(), &net.params);
        Ok(Trainer {
            net,
            opt,
            objective,
            batches: Batches::new(data, &cfg, seed),
            cfg,
            data,
            seed,
            out: out.to_path_buf(),
            step: 0,
            best: (f64::INFINITY, 0),
            run_config,
            trace: TraceConfig::default(),
        })
    }

    /// Continues from `out/last.safetensors` and its optimizer state when they exist (after
    /// dropping log lines from after that checkpoint, which will be written again). Returns
    /// whether there was a run to resume.
    pub fn resume(&mut self) -> Result<bool> {
        let last = last_checkpoint(&self.out);
        if !last.is_file() {
            return Ok(false);
        }
        let (net, meta) = checkpoint::load_model(&last)?;
        if net.config != self.net.config {
            return Err(Error::format(
                &last,
                "network",
                "the checkpoint's architecture differs from the requested one",
            ));
        }
        self.net = net;
        checkpoint::load_optimizer(&last, &mut self.opt, &self.net.names, meta.step)?;
        self.step = meta.step;
        let best = &meta.config["best"];
        self.best = (best["val_nll"].as_f64().unwrap_or(f64::INFINITY), best["step"].as_u64().unwrap_or(0));
        let log = self.out.join("train_log.jsonl");
        if let Ok(text) = std::fs::read_to_string(&log) {
            let kept: String = text
                .lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v["step"].as_u64())
                        .is_some_and(|s| s <= self.step)
                })
                .map(|l| format!("{l}\n"))
                .collect();
            crate::io::write_atomic(&log, kept.as_bytes())?;
        }
        Ok(true)
    }

    /// Traces the given steps (see [`crate::trace`]).
    pub fn set_trace(&mut self, trace: TraceConfig) {
        self.trace = trace;
    }

    /// Steps done so far.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Mean NLL of a split (no augmentation), in batches, under the current policy (the
    /// training value iteration and β).
    pub fn evaluate_nll(&self, split: Split) -> Result<f64> {
        let items: Vec<&Item> = self.data.split(split).iter().collect();
        if items.is_empty() {
            return Err(Error::invalid("validation", format!("the {} split is empty", split.name())));
        }
        let beta = self.cfg.mdp.softmax.beta_at(self.step);
        let vi = self.cfg.mdp.train_vi();
        let mut total = 0.0;
        for chunk in items.chunks(self.cfg.train.batch_size) {
            let prepared = prepare(chunk, &self.cfg, self.data, None)?;
            let (_, solved) = method::solve(&self.net, self.objective, &stack(&prepared)?, &vi, beta)?;
            let nll = prepared
                .iter()
                .zip(&solved)
                .map(|(p, s)| Ok(crate::metrics::nll(&s.policy, &p.future, &p.source)?.value))
                .collect::<Result<Vec<f64>>>()?;
            total += nll.iter().sum::<f64>();
        }
        Ok(total / items.len() as f64)
    }

    /// One optimizer step: the next batch, the objective's gradient ([`step::step`]), Adam.
    pub fn train_step(&mut self) -> Result<StepLog> {
        let t0 = Instant::now();
        let step = self.step + 1;
        let batch = self.batches.get(step)?;
        let beta = self.cfg.mdp.softmax.beta_at(step);
        let traced = self.trace.traces(step);
        let g = step::step(self.objective, &self.net, &batch, &self.cfg.mdp.train_vi(), beta, traced)?;
        if let Some((i, _)) = g.grads.iter().enumerate().find(|(_, g)| g.first_non_finite().is_some()) {
            return Err(Error::invalid(
                format!("training step {step}"),
                format!("non-finite gradient for `{}`", self.net.names[i]),
            ));
        }
        let grad_norms: BTreeMap<String, f64> =
            self.net.names.iter().cloned().zip(g.grads.iter().map(|g| g.norm())).collect();
        let before = g.traced.as_ref().map(|_| self.net.params.clone());
        self.opt.step(&mut self.net.params, &g.grads)?;
        self.step = step;
        if let (Some(t), Some(before)) = (&g.traced, &before) {
            crate::trace::write_step(
                &TraceConfig::dir(&self.out, step),
                &StepTrace {
                    step,
                    tape: &t.tape,
                    grads: &t.grads,
                    input: t.input,
                    features: t.features,
                    output: t.output,
                    irl: t.irl.as_ref(),
                    names: &self.net.names,
                    before,
                    after: &self.net.params,
                    params: &t.params,
                    source: &batch[0].source,
                    past: &batch[0].past,
                    future: &batch[0].future,
                },
            )?;
        }
        let n = g.nll.len() as f64;
        let mean = |f: &dyn Fn(&step::MdpStats) -> f64| g.mdp.as_ref().map(|m| m.iter().map(f).sum::<f64>() / n);
        Ok(StepLog {
            step,
            nll: g.nll.iter().sum::<f64>() / n,
            svf_gap: mean(&|m| m.svf_gap),
            loss: g.loss,
            beta,
            grad_norm: grad_norms.values().map(|v| v * v).sum::<f64>().sqrt(),
            weight_norms: self.net.names.iter().cloned().zip(self.net.params.iter().map(|p| p.norm())).collect(),
            grad_norms,
            vi_iterations: mean(&|m| m.vi_iterations as f64),
            vi_residual: g.mdp.as_ref().map(|m| m.iter().map(|m| m.vi_residual).fold(0.0, f64::max)),
            vi_unconverged: g.mdp.as_ref().map_or(0, |m| m.iter().filter(|m| !m.vi_converged).count()),
            val_nll: None,
            seconds: t0.elapsed().as_secs_f64(),
        })
    }

    fn meta(&self) -> CheckpointMeta {
        let mut config = self.run_config.clone();
        config["run"] = serde_json::to_value(&self.cfg).expect("serialisable");
        config["best"] = serde_json::json!({ "val_nll": self.best.0, "step": self.best.1 });
        CheckpointMeta {
            network: self.net.config.clone(),
            step: self.step,
            seed: self.seed,
            code_version: crate::io::code_version(),
            config,
        }
    }

    /// Validates, keeps the best model, and writes the resumable checkpoint.
    fn checkpoint(&mut self) -> Result<f64> {
        let val = self.evaluate_nll(Split::Val)?;
        if val < self.best.0 {
            self.best = (val, self.step);
            checkpoint::save_model(&best_checkpoint(&self.out), &self.net, &self.meta())?;
        }
        let last = last_checkpoint(&self.out);
        let meta = self.meta();
        checkpoint::save_optimizer(&last, &self.opt, &self.net.names, &meta)?;
        checkpoint::save_model(&last, &self.net, &meta)?;
        Ok(val)
    }

    /// Trains to `cfg.steps`, logging every step and checkpointing on validation steps.
    pub fn run(&mut self, label: &str) -> Result<TrainSummary> {
        std::fs::create_dir_all(&self.out).map_err(|e| Error::io(&self.out, e))?;
        let log_path = self.out.join("train_log.jsonl");
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| Error::io(&log_path, e))?;
        let total = self.cfg.train.steps;
        let mut progress = Progress::new(label, total);
        progress.inc(self.step.min(total), "resumed");
        let t0 = Instant::now();
        let first = self.step;
        while self.step < total {
            let mut entry = self.train_step()?;
            if self.step.is_multiple_of(self.cfg.train.validate_every) || self.step == total {
                entry.val_nll = Some(self.checkpoint()?);
            }
            let line = serde_json::to_string(&entry).map_err(|e| Error::invalid("log line", e.to_string()))?;
            writeln!(log, "{line}").map_err(|e| Error::io(&log_path, e))?;
            let msg = match entry.val_nll {
                Some(v) => format!("nll {:.3} val {:.3}", entry.nll, v),
                None => format!("nll {:.3}", entry.nll),
            };
            progress.inc(1, &msg);
        }
        progress.finish();
        if !best_checkpoint(&self.out).is_file() {
            self.checkpoint()?;
        }
        crate::trace::write_viewer(&self.out, &self.trace)?;
        let done = (self.step - first).max(1);
        let summary = TrainSummary {
            steps: self.step,
            best_val_nll: self.best.0,
            best_step: self.best.1,
            best_checkpoint: best_checkpoint(&self.out),
            seconds_per_step: t0.elapsed().as_secs_f64() / done as f64,
        };
        crate::io::write_json_atomic(&self.out.join("train_summary.json"), &summary)?;
        Ok(summary)
    }
}
