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
//! Every `validate_every` steps the validation split's mean NLL is computed, with the β that
//! evaluation uses (the schedule's final β, so that an annealed run is selected at the β it is
//! tested at); the best model by **validation** NLL is kept as `best.safetensors` (the test
//! split is never looked at here). `last.safetensors` and its optimizer state are written at
//! the same times, atomically, and [`Trainer::resume`] continues from them — only when they
//! belong to the same run: every checkpoint records the run's [`identity`](Trainer::identity)
//! (method, seed, the dataset's content fingerprint, the code version and every setting
//! training reads), and a run that differs in any of them is refused, naming what differs. Only
//! `train.steps` may grow: a finished run can be continued for more steps. Every step appends a line to `train_log.jsonl`:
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

/// Whether the output directory holds a run to resume (see [`Trainer::resumable`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Resumable {
    /// No checkpoint there: the run starts afresh.
    Fresh,
    /// The checkpoint there belongs to this run.
    Same,
    /// The checkpoint there belongs to another run: what differs, e.g. `seed (0 there, 1 here)`.
    Differs(Vec<String>),
}

/// Appends the differences between JSON values `there` and `here` to `out`, by dotted path.
fn json_diff(path: &str, there: &serde_json::Value, here: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (there, here) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for k in keys {
                let sub = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                json_diff(&sub, a.get(k).unwrap_or(&Value::Null), b.get(k).unwrap_or(&Value::Null), out);
            }
        }
        _ if there != here => out.push(format!("{path} ({there} there, {here} here)")),
        _ => {}
    }
}

/// A training run: the network, its optimizer, its batches and where its outputs go.
pub struct Trainer<'a> {
    /// The network being trained.
    pub net: Network,
    /// Its optimizer.
    pub opt: Optimizer,
    method: MethodKind,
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
            method,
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

    /// What makes this run this run, as recorded in its checkpoints: the method, the seed, the
    /// dataset's content fingerprint, the code version, and every setting training reads (all
    /// sections but `evaluate`, without `train.steps`, which may grow).
    pub fn identity(&self) -> serde_json::Value {
        let mut id = serde_json::to_value(&self.cfg).expect("serialisable");
        let sections = id.as_object_mut().expect("an object");
        sections.remove("evaluate");
        sections["train"].as_object_mut().expect("an object").remove("steps");
        sections.insert("method".into(), serde_json::to_value(self.method).expect("serialisable"));
        sections.insert("seed".into(), self.seed.into());
        sections.insert("dataset".into(), self.data.fingerprint.clone().into());
        sections.insert("code_version".into(), crate::io::code_version().into());
        id
    }

    /// Whether `out/last.safetensors` exists and belongs to this run: the same
    /// [`identity`](Trainer::identity), and no more steps done than `train.steps`.
    pub fn resumable(&self) -> Result<Resumable> {
        let last = last_checkpoint(&self.out);
        if !last.is_file() {
            return Ok(Resumable::Fresh);
        }
        let (_, meta) = checkpoint::load_model(&last)?;
        let mut differs = Vec::new();
        match meta.config.get("identity") {
            Some(there) => json_diff("", there, &self.identity(), &mut differs),
            None => differs.push("identity (not recorded: written by older code)".into()),
        }
        if meta.step > self.cfg.train.steps {
            differs.push(format!("train.steps ({} done there, {} here)", meta.step, self.cfg.train.steps));
        }
        Ok(if differs.is_empty() { Resumable::Same } else { Resumable::Differs(differs) })
    }

    /// Continues from `out/last.safetensors` and its optimizer state when they exist and belong
    /// to this run (after dropping log lines from after that checkpoint, which will be written
    /// again); a checkpoint of another run is an error naming what differs. Returns whether
    /// there was a run to resume.
    pub fn resume(&mut self) -> Result<bool> {
        match self.resumable()? {
            Resumable::Fresh => return Ok(false),
            Resumable::Differs(d) => {
                return Err(Error::invalid(
                    format!("resuming {}", self.out.display()),
                    format!(
                        "it holds another run, which differs in {}; remove it or choose another output directory",
                        d.join(", ")
                    ),
                ))
            }
            Resumable::Same => {}
        }
        let last = last_checkpoint(&self.out);
        let (net, meta) = checkpoint::load_model(&last)?;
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
    /// training value iteration, and the β evaluation uses).
    pub fn evaluate_nll(&self, split: Split) -> Result<f64> {
        let items: Vec<&Item> = self.data.split(split).iter().collect();
        if items.is_empty() {
            return Err(Error::invalid("validation", format!("the {} split is empty", split.name())));
        }
        let beta = self.cfg.mdp.eval_beta();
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
        config["identity"] = self.identity();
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
