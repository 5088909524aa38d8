//! `kinirl`: the command line. It parses arguments and calls the library; errors are printed
//! with their context and exit with status 1 (never a panic trace).

mod cli;

use anyhow::{Context, Result};
use clap::Parser;
use cli::{Cli, Command, SweepAction};
use kinirl::autograd::Fault;
use kinirl::config::{read_json, RunConfig};
use kinirl::data::dataset::Dataset;
use kinirl::data::sample::PathPolicy;
use kinirl::data::synthetic::{self, GeneratorConfig};
use kinirl::experiment::{runner, slurm, Experiment};
use kinirl::inspect::GradcheckConfig;
use kinirl::predict::PredictConfig;
use kinirl::trace::TraceConfig;
use kinirl::train::Trainer;
use std::path::Path;

/// Writes to stdout; a closed pipe (`kinirl … | head`) ends the program quietly instead of
/// panicking.
fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

macro_rules! outln {
    ($($t:tt)*) => { emit(&format!("{}\n", format!($($t)*))) };
}

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

fn main() {
    kinirl::recycle::enable(kinirl::recycle::DEFAULT_BUDGET);
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

/// The settings of `--config`, or the defaults.
fn settings<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T> {
    Ok(path.map(read_json).transpose()?.unwrap_or_default())
}

/// The reuse policy of `--keep-stale`.
fn reuse(keep_stale: bool) -> runner::Reuse {
    if keep_stale {
        runner::Reuse::AnyCode
    } else {
        runner::Reuse::SameCode
    }
}

fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global().context("setting up threads")?;
    }
    match cli.command {
        Command::ImportTorch { input, output } => {
            let net = kinirl::nn::checkpoint::import_torch(&input, &output)?;
            outln!("wrote {} ({} tensors, {} parameters)", output.display(), net.names.len(), net.num_parameters());
        }
        Command::Predict { sample, weights, mean_std, out, config, repair_paths, kinematics_alone } => {
            let paths = if repair_paths { PathPolicy::Repair } else { PathPolicy::Error };
            let mut cfg: PredictConfig = settings(config.as_deref())?;
            cfg.kinematics_alone |= kinematics_alone;
            let p = kinirl::predict::predict_files(&sample, &weights, &mean_std, &out, &cfg, paths)?;
            if !p.value.converged {
                eprintln!(
                    "warning: value iteration stopped at {} sweeps with residual {:.3e}",
                    p.value.iterations, p.value.residual
                );
            }
            outln!("{p}\nwrote {}", out.display());
        }
        Command::Generate { out, samples, seed, config, preview } => {
            let mut cfg: GeneratorConfig = settings(config.as_deref())?;
            cfg.samples = samples.unwrap_or(cfg.samples);
            let t0 = std::time::Instant::now();
            let manifest = runner::generate_with_progress(&out, &cfg, seed)?;
            outln!(
                "wrote {} samples to {} in {:.1} s",
                manifest.samples.len(),
                out.display(),
                t0.elapsed().as_secs_f64()
            );
            for f in if preview { synthetic::write_preview(&out)? } else { Vec::new() } {
                outln!("preview {}", f.display());
            }
        }
        Command::DatasetStats { dir, compare_real, split } => {
            outln!("{}", synthetic::dataset_stats(&dir)?);
            if let Some(real) = compare_real {
                let real = match real {
                    Some(r) => r,
                    None => kinirl::io::reference_dir("dataset-stats --compare-real")
                        .context("no real samples: pass --compare-real DIR")?
                        .join("upstream-example"),
                };
                outln!("\n{}", kinirl::data::compare::compare_with_real(&dir, split, &real)?);
            }
        }
        Command::Train { method, data, out, config, seed, trace_every, trace_steps } => {
            let cfg: RunConfig = settings(config.as_deref())?;
            let ds = Dataset::load(&data, PathPolicy::Error)?;
            let run = serde_json::json!({ "method": method, "data": data.display().to_string() });
            let mut trainer = Trainer::new(&ds, method, cfg, seed, &out, run)?;
            trainer.set_trace(TraceConfig { every: trace_every, steps: trace_steps });
            if trainer.resume()? {
                eprintln!("resuming {} from step {}", out.display(), trainer.step());
            }
            let s = trainer.run(&method.name())?;
            outln!(
                "trained {} steps ({:.3} s/step); best validation NLL {:.4} at step {} -> {}",
                s.steps,
                s.seconds_per_step,
                s.best_val_nll,
                s.best_step,
                s.best_checkpoint.display()
            );
        }
        Command::Run { experiment, keep_stale } => {
            let (exp, name) = Experiment::read(&experiment)?;
            let t0 = std::time::Instant::now();
            let counts = runner::run_plan(&exp, &name, &experiment, runner::Share::All, reuse(keep_stale))?;
            let (md, missing) = runner::collect(&exp, &name, &experiment)?;
            emit(&md);
            let secs = t0.elapsed().as_secs_f64();
            eprintln!("{name}: {counts}, in {secs:.0} s; tables in {}", exp.output(&name).display());
            anyhow::ensure!(missing.is_empty(), "{} runs have no result", missing.len());
        }
        Command::Sweep { action: SweepAction::Plan { experiment } } => {
            let (exp, name) = Experiment::read(&experiment)?;
            emit(&runner::plan_listing(&exp, &name, &experiment)?);
        }
        Command::Sweep { action: SweepAction::Run { experiment, shard, claim, keep_stale } } => {
            let (exp, name) = Experiment::read(&experiment)?;
            let (share, part) = match claim {
                true => (runner::Share::Claim, "claimed runs".to_string()),
                false => (runner::Share::Shard(runner::Shard::parse(&shard)?), format!("shard {shard}")),
            };
            let counts = runner::run_plan(&exp, &name, &experiment, share, reuse(keep_stale))?;
            eprintln!("{name} {part}: {counts}");
        }
        Command::Sweep { action: SweepAction::Collect { experiment } } => {
            let (exp, name) = Experiment::read(&experiment)?;
            let (md, missing) = runner::collect(&exp, &name, &experiment)?;
            emit(&md);
            if !missing.is_empty() {
                eprintln!("warning: {} runs have no result yet: {}", missing.len(), missing.join(", "));
            }
        }
        Command::Sweep { action: SweepAction::Prepare { experiment } } => {
            let dir = slurm::prepare(&experiment)?;
            eprintln!("dataset ready in {}", dir.display());
        }
        Command::Sweep { action: SweepAction::Slurm { experiment, shards, cpus_per_task, time, partition, out } } => {
            let opts = slurm::SlurmOptions { shards, cpus_per_task, time, partition };
            let script = slurm::Submission::of_this_process(&experiment)?.script(&opts)?;
            match out {
                Some(path) => {
                    kinirl::io::write_atomic(&path, script.as_bytes())?;
                    eprintln!("wrote {}: submit with `bash {}`", path.display(), path.display());
                }
                None => emit(&script),
            }
        }
        Command::Gradcheck {
            data,
            checkpoint,
            method,
            config,
            step,
            samples,
            per_tensor,
            tolerance,
            break_op,
            break_factor,
            seed,
        } => {
            let cfg: RunConfig = settings(config.as_deref())?;
            let fault = break_op.map(|op| Fault { op, factor: break_factor });
            let gc = GradcheckConfig { step, samples, per_tensor, eps: 1e-6, tolerance, fault };
            let report = kinirl::inspect::gradcheck(&data, checkpoint.as_deref(), method, &cfg, seed, &gc)?;
            outln!("{report}");
            let (failed, total) = (report.failed(), report.layers.len());
            anyhow::ensure!(report.passed(), "gradient check FAILED in {failed} of {total} parameter tensors");
        }
        Command::Realism { data, samples, mean_std, weights, split } => {
            let model =
                weights.as_ref().map_or("The authors' model".to_string(), |w| format!("The model {}", w.display()));
            match (data, samples, mean_std) {
                (Some(data), _, _) => {
                    let r = kinirl::realism::realism_of_dataset(&data, weights.as_deref(), split)?;
                    outln!("{model} on {} {} samples of {}:\n{r}", r.samples, split.name(), data.display());
                }
                (None, Some(dir), Some(mean_std)) => {
                    let r = kinirl::realism::realism_of_samples(&dir, &mean_std, weights.as_deref())?;
                    outln!(
                        "{model} on the {} samples of {}, normalised with {}:\n{r}",
                        r.samples,
                        dir.display(),
                        mean_std.display()
                    );
                    for s in &r.per_sample {
                        let swaps: Vec<String> = r
                            .variants
                            .iter()
                            .zip(&s.variants)
                            .map(|(v, n)| format!("{} {:+.3}", v.name, n - s.full))
                            .collect();
                        outln!(
                            "  {}: NLL with every channel {:.3}, kinematics alone {:.3}; minus full: {}",
                            s.id,
                            s.full,
                            s.kinematics_alone(),
                            swaps.join(", ")
                        );
                    }
                }
                // clap already requires `--data`, or `--samples` with `--mean-std`.
                _ => return Err(kinirl::Error::invalid("realism", "give --data, or --samples with --mean-std").into()),
            }
        }
        Command::Figures { experiment, reference, out } => {
            for line in kinirl::figures::write_figures(experiment.as_deref(), reference.as_deref(), &out)? {
                outln!("{line}");
            }
            outln!("wrote {}", out.display());
        }
        Command::Evaluate { data, split, methods, out, config, seed } => {
            let cfg: RunConfig = settings(config.as_deref())?;
            emit(&kinirl::evaluate::evaluate_split(&data, split, &methods, &out, &cfg, seed)?);
        }
    }
    Ok(())
}
