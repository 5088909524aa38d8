//! The training loop shared by deep IRL (ours and environment-only) and behaviour cloning.
//!
//! One step (the paper's Alg. 1 for IRL):
//!
//! 1. take the next `batch_size` training samples (epochs are seeded permutations, or balanced
//!    by trajectory type, see [`crate::data::balance`]);
//! 2. augment each (rotation, see [`crate::data::augment`]; and, with probability
//!    `more_kinematic`, the authors' replacement of the environment channels by the constants of
//!    a flat open area) and compute its ten input channels;
//! 3. forward the batch through the network;
//! 4. IRL: per sample in parallel, value iteration, policy, expected SVF, and the seed
//!    `E[SVF] − SVF_demo` injected at the reward map ([`crate::irl`]); BC: the cross-entropy of
//!    the demonstrated actions ([`crate::baselines::bc`]);
//! 5. backward and an optimizer step (Adam, lr 5e-4, weight decay 1e-4 by default, as the
//!    authors).
//!
//! Every `validate_every` steps the validation split's mean NLL is computed; the best model by
//! **validation** NLL is kept as `best.safetensors` (the test split is never looked at here).
//! `last.safetensors` and its optimizer state are written at the same times, atomically, and a
//! run resumes from them. Every step appends a line to `train_log.jsonl`: NLL, SVF gap,
//! gradient norm per parameter tensor, value-iteration sweeps and residuals, β, time.
//!
//! Every random draw comes from a stream keyed by the seed, the step and the batch slot, so a
//! resumed run continues exactly as an uninterrupted one would, whatever the thread count.

use crate::autograd::Tape;
use crate::baselines::bc;
use crate::config::RunConfig;
use crate::data::augment;
use crate::data::balance::epoch_order;
use crate::data::dataset::{Dataset, Item};
use crate::data::features::{input_channels, kinematics_only};
use crate::data::synthetic::Split;
use crate::error::{Error, Result};
use crate::irl::irl_sample;
use crate::mdp::Grid;
use crate::nn::checkpoint::{self, CheckpointMeta};
use crate::nn::optim::Optimizer;
use crate::nn::{Network, NetworkConfig, NetworkKind};
use crate::progress::Progress;
use crate::tensor::Tensor;
use crate::trace::{StepTrace, TraceConfig};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Magnitude below which an entry of the IRL gradient seed is treated as zero.
pub const SEED_FLUSH: f64 = 1e-20;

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

/// One training sample prepared for a step.
pub struct Prepared {
    /// Ten input channels.
    pub input: Tensor<f32>,
    /// The (augmented) past path.
    pub past: Vec<crate::mdp::Cell>,
    /// The (augmented) future path.
    pub future: Vec<crate::mdp::Cell>,
    /// Where it came from.
    pub source: String,
}

/// Prepares items for the network: augmentation (when `rng_key` is given) and features.
pub fn prepare(items: &[&Item], cfg: &RunConfig, data: &Dataset, rng_key: Option<(u64, u64)>) -> Result<Vec<Prepared>> {
    items
        .par_iter()
        .enumerate()
        .map(|(slot, item)| {
            let (sample, more_kin) = match rng_key {
                Some((seed, step)) => {
                    let index = step * cfg.train.batch_size as u64 + slot as u64;
                    let mut rng = crate::rng::stream(seed, "augment", index);
                    let s = augment::augment(&item.sample, cfg.augment.rotation, &mut rng)?;
                    let p = cfg.augment.more_kinematic;
                    let mk = p > 0.0 && rng.random::<f64>() < p;
                    (s, mk)
                }
                None => (item.sample.clone(), false),
            };
            let (mut input, _) = input_channels(&sample, &data.norm, &cfg.features)?;
            if more_kin {
                kinematics_only(&mut input);
            }
            Ok(Prepared {
                input,
                past: sample.past.cells,
                future: sample.future.cells,
                source: sample.source.display().to_string(),
            })
        })
        .collect()
}

/// Stacks `[C, H, W]` inputs into a batch.
pub fn stack(prepared: &[Prepared]) -> Result<Tensor<f32>> {
    let shape = prepared[0].input.shape().to_vec();
    let mut data = Vec::with_capacity(prepared.len() * prepared[0].input.len());
    for p in prepared {
        p.input.expect_shape("stack", &shape)?;
        data.extend_from_slice(p.input.data());
    }
    Tensor::from_vec(&[prepared.len(), shape[0], shape[1], shape[2]], data)
}

/// Per-sample outcome of a forward pass: NLL, and for IRL the seed and VI statistics.
struct SampleOutcome {
    irl: Option<crate::irl::IrlSample>,
    nll: f64,
    seed: Vec<f64>,
    gap: f64,
    vi_iterations: usize,
    vi_residual: f64,
    vi_converged: bool,
}

/// What a forward (and optionally backward) pass over a batch produced.
struct Pass {
    outcomes: Vec<SampleOutcome>,
    loss: f64,
    grads: Option<Vec<Tensor<f32>>>,
    traced: Option<Traced>,
}

/// The tape and all gradients of a traced step.
struct Traced {
    tape: Tape<f32>,
    grads: crate::autograd::Grads<f32>,
    input: crate::autograd::Var,
    features: crate::autograd::Var,
    output: crate::autograd::Var,
    params: Vec<crate::autograd::Var>,
    irl: Option<crate::irl::IrlSample>,
}

/// How much of a pass to run.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Forward only (validation).
    Forward,
    /// Forward and backward (training).
    Train,
    /// Training, keeping every gradient and the first sample's IRL quantities.
    Trace,
}

/// A trainer: the network, its optimizer and where its outputs go.
pub struct Trainer<'a> {
    /// The network being trained.
    pub net: Network,
    /// Its optimizer.
    pub opt: Optimizer,
    cfg: RunConfig,
    data: &'a Dataset,
    seed: u64,
    out: PathBuf,
    step: u64,
    best: (f64, u64),
    epochs: Vec<Vec<usize>>,
    run_config: serde_json::Value,
    trace: TraceConfig,
}

impl<'a> Trainer<'a> {
    /// A trainer for `network` on `data`, writing into `out`; resumes from `out/last.safetensors`
    /// when it exists. `run_config` (method, dataset) is recorded in every checkpoint beside
    /// the resolved configuration.
    pub fn new(
        data: &'a Dataset,
        network: NetworkConfig,
        cfg: RunConfig,
        seed: u64,
        out: &Path,
        run_config: serde_json::Value,
    ) -> Result<Self> {
        cfg.validate()?;
        let net = Network::new(network, cfg.train.init, seed)?;
        let opt = Optimizer::new(cfg.train.optimizer_config(), &net.params);
        let mut t = Trainer {
            net,
            opt,
            cfg,
            data,
            seed,
            out: out.to_path_buf(),
            step: 0,
            best: (f64::INFINITY, 0),
            epochs: Vec::new(),
            run_config,
            trace: TraceConfig::default(),
        };
        let last = out.join("last.safetensors");
        if last.is_file() {
            t.resume(&last)?;
        }
        Ok(t)
    }

    fn resume(&mut self, last: &Path) -> Result<()> {
        let (net, meta) = checkpoint::load_model(last)?;
        if net.config != self.net.config {
            return Err(Error::format(last, "network", "the checkpoint's architecture differs from the requested one"));
        }
        self.net = net;
        checkpoint::load_optimizer(last, &mut self.opt, &self.net.names, meta.step)?;
        self.step = meta.step;
        let best = &meta.config["best"];
        self.best = (best["val_nll"].as_f64().unwrap_or(f64::INFINITY), best["step"].as_u64().unwrap_or(0));
        // Drop log lines from after the checkpoint: they will be written again.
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
        Ok(())
    }

    /// Traces the given steps (see [`crate::trace`]).
    pub fn set_trace(&mut self, trace: TraceConfig) {
        self.trace = trace;
    }

    /// Steps done so far.
    pub fn step(&self) -> u64 {
        self.step
    }

    fn irl(&self) -> bool {
        self.net.config.kind != NetworkKind::BehaviourCloning
    }

    /// Indices of the training items of step `step` (1-based).
    fn batch_indices(&mut self, step: u64) -> Vec<usize> {
        let train = self.data.split(Split::Train);
        let types: Vec<_> = train.iter().map(|i| i.info.trajectory_type).collect();
        let b = self.cfg.train.batch_size;
        let start = (step - 1) as usize * b;
        let mut out = Vec::with_capacity(b);
        let (mut epoch, mut offset) = (0usize, 0usize);
        while out.len() < b {
            while self.epochs.len() <= epoch {
                let mut rng = crate::rng::stream(self.seed, "epoch", self.epochs.len() as u64);
                self.epochs.push(epoch_order(&types, self.cfg.augment.balance, &mut rng));
            }
            let order = &self.epochs[epoch];
            let want = start + out.len();
            if want < offset + order.len() {
                out.push(order[want - offset]);
            } else {
                offset += order.len();
                epoch += 1;
            }
        }
        out
    }

    /// Forward pass, per-sample outcomes and (when `grads` is set) the backward pass.
    fn forward_backward(&self, prepared: &[Prepared], beta: f64, mode: Mode) -> Result<Pass> {
        let grid = Grid { rows: prepared[0].input.shape()[1], cols: prepared[0].input.shape()[2] };
        let mut tape = Tape::<f32>::new();
        let params = self.net.record_params(&mut tape);
        let x = tape.input(stack(prepared)?);
        let fwd = self.net.forward(&mut tape, x, &params)?;
        let out = fwd.output;
        let hw = grid.len();
        let value = tape.value(out).clone();
        let outcomes: Vec<SampleOutcome> = prepared
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                if self.irl() {
                    let reward: Vec<f64> = value.data()[i * hw..(i + 1) * hw].iter().map(|&v| v as f64).collect();
                    let s = irl_sample(grid, &reward, &p.future, &self.cfg.mdp.train_vi(), beta, &p.source)?;
                    Ok(SampleOutcome {
                        nll: s.nll.value,
                        seed: s.seed(),
                        gap: s.svf_gap(),
                        vi_iterations: s.value.iterations,
                        vi_residual: s.value.residual,
                        vi_converged: s.value.converged,
                        irl: (mode == Mode::Trace && i == 0).then_some(s),
                    })
                } else {
                    let policy = bc::policy(grid, &value.data()[i * 4 * hw..(i + 1) * 4 * hw])?;
                    let nll = crate::metrics::nll(&policy, &p.future, &p.source)?;
                    Ok(SampleOutcome {
                        nll: nll.value,
                        seed: Vec::new(),
                        gap: 0.0,
                        vi_iterations: 0,
                        vi_residual: 0.0,
                        vi_converged: true,
                        irl: None,
                    })
                }
            })
            .collect::<Result<_>>()?;
        if mode == Mode::Forward {
            return Ok(Pass { loss: outcomes.iter().map(|o| o.nll).sum(), outcomes, grads: None, traced: None });
        }
        let keep = mode == Mode::Trace;
        let (loss, g) = if self.irl() {
            // Visitation far from the start is astronomically small (1e-60 and less); in f32,
            // multiplied through the layers, such values become subnormal, which makes every
            // backward GEMM they reach several times slower. Seed entries below
            // `SEED_FLUSH` (negligible against visitation counts of order 1) are set to zero.
            let flush = |v: f64| if v.abs() < SEED_FLUSH { 0.0 } else { v as f32 };
            let seed: Vec<f32> = outcomes.iter().flat_map(|o| o.seed.iter().map(|&v| flush(v))).collect();
            let seed = Tensor::from_vec(value.shape(), seed)?;
            let g = if keep { tape.backward_with_seed(out, &seed)? } else { tape.param_grads_with_seed(out, &seed)? };
            (outcomes.iter().map(|o| o.nll).sum(), g)
        } else {
            let paths: Vec<&[crate::mdp::Cell]> = prepared.iter().map(|p| p.future.as_slice()).collect();
            let loss_var = bc::loss(&mut tape, out, bc::action_targets(grid, &paths)?)?;
            let g = if keep { tape.backward(loss_var)? } else { tape.param_grads(loss_var)? };
            (tape.value(loss_var).data()[0] as f64, g)
        };
        let grads: Vec<Tensor<f32>> =
            params.iter().map(|&p| g.get(p).cloned().unwrap_or_else(|| Tensor::zeros(tape.value(p).shape()))).collect();
        let mut outcomes = outcomes;
        let traced = keep.then(|| Traced {
            irl: outcomes.first_mut().and_then(|o| o.irl.take()),
            tape,
            grads: g,
            input: x,
            features: fwd.features,
            output: out,
            params,
        });
        Ok(Pass { outcomes, loss, grads: Some(grads), traced })
    }

    /// Mean NLL of a split (no augmentation), in batches.
    pub fn evaluate_nll(&self, split: Split) -> Result<f64> {
        let items: Vec<&Item> = self.data.split(split).iter().collect();
        if items.is_empty() {
            return Err(Error::invalid("validation", format!("the {} split is empty", split.name())));
        }
        let beta = self.cfg.mdp.softmax.beta_at(self.step);
        let mut total = 0.0;
        for chunk in items.chunks(self.cfg.train.batch_size) {
            let prepared = prepare(chunk, &self.cfg, self.data, None)?;
            let outcomes = self.forward_backward(&prepared, beta, Mode::Forward)?.outcomes;
            total += outcomes.iter().map(|o| o.nll).sum::<f64>();
        }
        Ok(total / items.len() as f64)
    }

    /// The prepared (augmented) batch of step `step` (1-based), as training sees it.
    pub fn batch(&mut self, step: u64) -> Result<Vec<Prepared>> {
        let indices = self.batch_indices(step);
        let train = self.data.split(Split::Train);
        let items: Vec<&Item> = indices.iter().map(|&i| &train[i]).collect();
        prepare(&items, &self.cfg, self.data, Some((self.seed, step)))
    }

    /// The configuration in use.
    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    /// One optimizer step.
    pub fn train_step(&mut self) -> Result<StepLog> {
        let t0 = Instant::now();
        let step = self.step + 1;
        let prepared = self.batch(step)?;
        let beta = self.cfg.mdp.softmax.beta_at(step);
        let mode = if self.trace.traces(step) { Mode::Trace } else { Mode::Train };
        let Pass { outcomes, loss, grads, traced } = self.forward_backward(&prepared, beta, mode)?;
        let grads = grads.expect("gradients were asked for");
        let before = traced.as_ref().map(|_| self.net.params.clone());
        if let Some((i, _)) = grads.iter().enumerate().find(|(_, g)| g.first_non_finite().is_some()) {
            return Err(Error::invalid(
                format!("training step {step}"),
                format!("non-finite gradient for `{}`", self.net.names[i]),
            ));
        }
        let grad_norms: BTreeMap<String, f64> =
            self.net.names.iter().cloned().zip(grads.iter().map(|g| g.norm())).collect();
        self.opt.step(&mut self.net.params, &grads)?;
        self.step = step;
        if let (Some(t), Some(before)) = (&traced, &before) {
            let dir = TraceConfig::dir(&self.out, step);
            crate::trace::write_step(
                &dir,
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
                    source: &prepared[0].source,
                    past: &prepared[0].past,
                    future: &prepared[0].future,
                },
            )?;
        }
        let n = outcomes.len() as f64;
        let irl = self.irl();
        Ok(StepLog {
            step,
            nll: outcomes.iter().map(|o| o.nll).sum::<f64>() / n,
            svf_gap: irl.then(|| outcomes.iter().map(|o| o.gap).sum::<f64>() / n),
            loss,
            beta,
            grad_norm: grad_norms.values().map(|v| v * v).sum::<f64>().sqrt(),
            weight_norms: self.net.names.iter().cloned().zip(self.net.params.iter().map(|p| p.norm())).collect(),
            grad_norms,
            vi_iterations: irl.then(|| outcomes.iter().map(|o| o.vi_iterations as f64).sum::<f64>() / n),
            vi_residual: irl.then(|| outcomes.iter().map(|o| o.vi_residual).fold(0.0, f64::max)),
            vi_unconverged: outcomes.iter().filter(|o| !o.vi_converged).count(),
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
            checkpoint::save_model(&self.out.join("best.safetensors"), &self.net, &self.meta())?;
        }
        let last = self.out.join("last.safetensors");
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
        if !self.out.join("best.safetensors").is_file() {
            self.checkpoint()?;
        }
        crate::trace::write_viewer(&self.out, &self.trace)?;
        let done = (self.step - first).max(1);
        let summary = TrainSummary {
            steps: self.step,
            best_val_nll: self.best.0,
            best_step: self.best.1,
            best_checkpoint: self.out.join("best.safetensors"),
            seconds_per_step: t0.elapsed().as_secs_f64() / done as f64,
        };
        crate::io::write_json_atomic(&self.out.join("train_summary.json"), &summary)?;
        Ok(summary)
    }
}
