//! `kinirl`: the command-line front end. Every subcommand is a thin layer over the library;
//! errors are printed with their context and exit with status 1 (never a panic trace).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use kinirl::autograd::Fault;
use kinirl::config::{read_json, RunConfig};
use kinirl::data::dataset::Dataset;
use kinirl::data::features::Normalisation;
use kinirl::data::sample::{PathPolicy, Sample};
use kinirl::data::synthetic::{self, GeneratorConfig, Split};
use kinirl::evaluate::{evaluate, markdown, Method, MethodReport};
use kinirl::experiment::{runner, Experiment};
use kinirl::inspect::{gradcheck, GradcheckConfig};
use kinirl::mdp::Grid;
use kinirl::nn::checkpoint::load_weights;
use kinirl::nn::{NetworkConfig, NetworkKind};
use kinirl::predict::{predict, PredictConfig};
use kinirl::progress::Progress;
use kinirl::trace::TraceConfig;
use kinirl::train::Trainer;
use kinirl::viz::{heatmap, sample_rgb, Image, Scale};
use std::path::{Path, PathBuf};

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

macro_rules! out {
    ($($t:tt)*) => { emit(&format!($($t)*)) };
}

macro_rules! outln {
    ($($t:tt)*) => { emit(&format!("{}\n", format!($($t)*))) };
}

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

#[derive(Parser)]
#[command(name = "kinirl", version = env!("CARGO_PKG_VERSION"), about = "Deep max-ent IRL with kinematics for off-road trajectory forecasting (Zhang et al., CoRL 2018)")]
struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Convert the authors' legacy `.pth` checkpoint to a kinirl safetensors checkpoint.
    ImportTorch {
        /// The `.pth` file (legacy, pre-1.6 `torch.save` format).
        input: PathBuf,
        /// Output `.safetensors` file.
        output: PathBuf,
    },
    /// Predict the future of one sample: reward, value and visitation maps (JSON + PNG, and
    /// `prediction.html`, an interactive viewer), and NLL and Hausdorff distance when the sample
    /// has a future path.
    Predict {
        /// The sample (`.mat` in the authors' layout).
        #[arg(long)]
        sample: PathBuf,
        /// Weights: a kinirl checkpoint or the authors' `.pth`.
        #[arg(long)]
        weights: PathBuf,
        /// The normalisation file (`data_mean_std.mat`).
        #[arg(long)]
        mean_std: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "prediction")]
        out: PathBuf,
        /// Settings as JSON (see `PredictConfig`; unknown keys are errors).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Fill gaps in paths that are not 4-connected instead of refusing them.
        #[arg(long)]
        repair_paths: bool,
    },
    /// Generate the synthetic off-road benchmark.
    Generate {
        /// Output directory (must not exist or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Number of samples (default: the generator's, ≥ 1000).
        #[arg(long)]
        samples: Option<usize>,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Generator settings as JSON (see `GeneratorConfig`; unknown keys are errors).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also write PNG previews (scene overviews and sample crops).
        #[arg(long)]
        preview: bool,
    },
    /// Print the measured properties of a generated dataset.
    DatasetStats {
        /// The dataset directory.
        dir: PathBuf,
    },
    /// Train a method (deep IRL with or without kinematics, or behaviour cloning).
    Train {
        /// `ours` (two-stage IRL), `env_only` (IRL without kinematics) or `bc`.
        #[arg(long, default_value = "ours")]
        method: String,
        /// The dataset directory.
        #[arg(long)]
        data: PathBuf,
        /// Output directory (checkpoints, log); an existing run there is resumed.
        #[arg(long)]
        out: PathBuf,
        /// Run settings as JSON (see `RunConfig`: sections features, mdp, network, train,
        /// augment, evaluate; unknown keys are errors).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Trace every N steps: reward, value, policy, visitation, activations, gradients and
        /// the tape, as JSON and PNG under OUT/trace/, and OUT/trace/index.html to view them.
        #[arg(long)]
        trace_every: Option<u64>,
        /// Trace these steps (comma-separated).
        #[arg(long, value_delimiter = ',')]
        trace_steps: Vec<u64>,
    },
    /// Run an experiment: generate its dataset if missing, train and evaluate every run of its
    /// sweep (skipping finished ones), and write the tables.
    Run {
        /// The experiment file (e.g. `experiments/paper_table.json`).
        experiment: PathBuf,
        /// Count results computed by another code version as done (by default they are
        /// recomputed, since kernels and numerics change between versions).
        #[arg(long)]
        keep_stale: bool,
    },
    /// Plan, shard and collect an experiment's runs (for clusters, e.g. a Slurm job array).
    Sweep {
        #[command(subcommand)]
        action: SweepAction,
    },
    /// Check the autodiff gradients of the real network under the real IRL objective against
    /// central finite differences in f64, per layer; fails when any layer exceeds the tolerance.
    Gradcheck {
        /// The dataset directory (the batch of `--step` is taken from its train split).
        #[arg(long)]
        data: PathBuf,
        /// Weights (a kinirl checkpoint); default: a fresh initialisation.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// `ours` or `env_only` when no checkpoint is given.
        #[arg(long, default_value = "ours")]
        method: String,
        /// Run settings as JSON (see `RunConfig`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The training step whose batch and seed are used.
        #[arg(long, default_value_t = 1)]
        step: u64,
        /// Samples of the batch used.
        #[arg(long, default_value_t = 1)]
        samples: usize,
        /// Elements checked per parameter tensor.
        #[arg(long, default_value_t = 3)]
        per_tensor: usize,
        /// Largest accepted error, |a − n| / max(1, |a|, |n|).
        #[arg(long, default_value_t = 1e-5)]
        tolerance: f64,
        /// Break this op's backward rule on purpose (e.g. conv2d, concat) to see the check fail.
        #[arg(long = "break")]
        break_op: Option<String>,
        /// Factor applied to the broken rule's gradients.
        #[arg(long, default_value_t = 1.01)]
        break_factor: f64,
        /// Seed (weights initialisation and batch order).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Write the paper's figures as PNGs: on an experiment's synthetic data with its trained
    /// checkpoints, and on the authors' real examples with their published weights.
    Figures {
        /// An experiment whose runs are finished (e.g. `experiments/paper_table.json`).
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// The authors' reference folder (default `../shared/reference` when it exists).
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "figures")]
        out: PathBuf,
    },
    /// Judge a dataset's realism with the authors' published model: its NLL on our samples with
    /// the environment channels, with kinematics alone, and with one channel at a time replaced.
    Realism {
        /// The dataset directory (its own `data_mean_std.mat` is used).
        #[arg(long)]
        data: PathBuf,
        /// The authors' weights (default `../shared/reference/upstream-example/example_weights6.34.pth`).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Split to score.
        #[arg(long, default_value = "test")]
        split: String,
    },
    /// Evaluate methods on a split: NLL, Hausdorff distance (1000 sampled paths), ADE/FDE, by
    /// trajectory type and situation; writes results.json, table.md and samples.csv.
    Evaluate {
        /// The dataset directory.
        #[arg(long)]
        data: PathBuf,
        /// Split to evaluate (train, val or test).
        #[arg(long, default_value = "test")]
        split: String,
        /// A method: `random`, `ekf`, or `NAME=CHECKPOINT` (a kinirl checkpoint); repeatable.
        #[arg(long = "method", required = true)]
        methods: Vec<String>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Run settings as JSON (see `RunConfig`; unknown keys are errors).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed of the path sampler.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Subcommand)]
enum SweepAction {
    /// List the resolved runs and whether they are done.
    Plan {
        /// The experiment file.
        experiment: PathBuf,
    },
    /// Run one shard of the plan: runs k with k mod n = i.
    Run {
        /// The experiment file.
        experiment: PathBuf,
        /// `i/n` (0-based): this process runs shard i of n.
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// As for `kinirl run`.
        #[arg(long)]
        keep_stale: bool,
    },
    /// Aggregate finished runs into the tables.
    Collect {
        /// The experiment file.
        experiment: PathBuf,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global().context("setting up threads")?;
    }
    match cli.command {
        Command::ImportTorch { input, output } => import_torch(&input, &output),
        Command::Predict { sample, weights, mean_std, out, config, repair_paths } => {
            let cfg: PredictConfig = match config {
                Some(p) => read_json(&p)?,
                None => PredictConfig::default(),
            };
            predict_cmd(&sample, &weights, &mean_std, &out, &cfg, repair_paths)
        }
        Command::Generate { out, samples, seed, config, preview } => {
            let mut cfg: GeneratorConfig = match config {
                Some(p) => read_json(&p)?,
                None => GeneratorConfig::default(),
            };
            if let Some(n) = samples {
                cfg.samples = n;
            }
            generate_cmd(&out, &cfg, seed, preview)
        }
        Command::DatasetStats { dir } => {
            outln!("{}", synthetic::dataset_stats(&dir)?);
            Ok(())
        }
        Command::Train { method, data, out, config, seed, trace_every, trace_steps } => {
            let cfg = run_config(config.as_deref())?;
            train_cmd(&method, &data, &out, cfg, seed, TraceConfig { every: trace_every, steps: trace_steps })
        }
        Command::Run { experiment, keep_stale } => {
            let (exp, name) = Experiment::read(&experiment)?;
            let t0 = std::time::Instant::now();
            let counts = runner::run_plan(&exp, &name, &experiment, None, reuse(keep_stale))?;
            let (md, missing) = runner::collect(&exp, &name, &experiment)?;
            out!("{md}");
            eprintln!(
                "{name}: {counts}, in {:.0} s; tables in {}",
                t0.elapsed().as_secs_f64(),
                exp.output(&name).display()
            );
            anyhow::ensure!(missing.is_empty(), "{} runs have no result", missing.len());
            Ok(())
        }
        Command::Sweep { action } => match action {
            SweepAction::Plan { experiment } => {
                let (exp, name) = Experiment::read(&experiment)?;
                let out = exp.output(&name);
                for (k, run) in exp.plan(&experiment)?.iter().enumerate() {
                    let status = if runner::is_done(&out, run, runner::Reuse::SameCode) {
                        "done"
                    } else if runner::is_done(&out, run, runner::Reuse::AnyCode) {
                        "stale"
                    } else {
                        "todo"
                    };
                    let point = serde_json::to_string(&run.point)?;
                    outln!("{k:4} {status} {:28} {:24} seed {:3} {point}", run.id, run.method.name, run.seed);
                }
                Ok(())
            }
            SweepAction::Run { experiment, shard, keep_stale } => {
                let (exp, name) = Experiment::read(&experiment)?;
                let shard_of = Some(runner::Shard::parse(&shard)?);
                let counts = runner::run_plan(&exp, &name, &experiment, shard_of, reuse(keep_stale))?;
                eprintln!("{name} shard {shard}: {counts}");
                Ok(())
            }
            SweepAction::Collect { experiment } => {
                let (exp, name) = Experiment::read(&experiment)?;
                let (md, missing) = runner::collect(&exp, &name, &experiment)?;
                out!("{md}");
                if !missing.is_empty() {
                    eprintln!("warning: {} runs have no result yet: {}", missing.len(), missing.join(", "));
                }
                Ok(())
            }
        },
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
            let cfg = run_config(config.as_deref())?;
            let ds = Dataset::load(&data, Grid::square(80), PathPolicy::Error)?;
            let (network, weights) = match &checkpoint {
                Some(c) => {
                    let (net, _) = kinirl::nn::checkpoint::load_model(c)?;
                    (net.config.clone(), Some(net.params))
                }
                None => (method_network(&method, &cfg.network)?, None),
            };
            let scratch = std::env::temp_dir().join(format!("kinirl-gradcheck-{}", std::process::id()));
            let mut trainer = Trainer::new(&ds, network, cfg, seed, &scratch, serde_json::json!({}))?;
            if let Some(w) = weights {
                trainer.net.params = w;
            }
            let gc = GradcheckConfig {
                step,
                samples,
                per_tensor,
                eps: 1e-6,
                tolerance,
                fault: break_op.map(|op| Fault { op, factor: break_factor }),
            };
            let (layers, report) = gradcheck(&mut trainer, &gc)?;
            outln!(
                "{:<28} {:>7} {:>12} {:>12} {:>6}  result",
                "parameter",
                "checked",
                "worst error",
                "max |grad|",
                "kinks"
            );
            for l in &layers {
                outln!(
                    "{:<28} {:>7} {:>12.3e} {:>12.3e} {:>6}  {}",
                    l.name,
                    l.checked,
                    l.worst_error,
                    l.max_abs_grad,
                    l.kinks,
                    if l.passed { "ok" } else { "FAILED" }
                );
            }
            let failed = layers.iter().filter(|l| !l.passed).count();
            outln!(
                "worst error {:.3e} over {} elements (tolerance {:.1e}); {} straddled a ReLU kink at ε = 1e-6 and passed at 1e-8",
                report.worst(),
                report.entries.len(),
                tolerance,
                report.entries.iter().filter(|e| e.kink).count()
            );
            anyhow::ensure!(
                failed == 0 && report.passed(),
                "gradient check FAILED in {failed} of {} parameter tensors",
                layers.len()
            );
            Ok(())
        }
        Command::Realism { data, weights, split } => {
            let weights = weights
                .unwrap_or_else(|| PathBuf::from("../shared/reference/upstream-example/example_weights6.34.pth"));
            let ds = Dataset::load(&data, Grid::square(80), PathPolicy::Error)?;
            let net = load_weights(&weights, &NetworkConfig::default())?;
            let items = ds.split(parse_split(&split)?);
            let r = kinirl::realism::realism(&net, items, &ds.norm, &RunConfig::default())?;
            let f = |m: &kinirl::metrics::MeanCi| m.display(3);
            outln!("The authors' model on {} {split} samples of {}:", r.samples, data.display());
            outln!("  uniform policy               NLL {}", f(&r.uniform_nll));
            outln!("  with every channel           NLL {}", f(&r.full));
            for v in &r.variants {
                outln!("  {:<32} NLL {}   minus full {}", v.name, f(&v.nll), f(&v.minus_full));
            }
            for (label, full, kin) in &r.by_situation {
                outln!("  {label:<12} with every channel {}   kinematics alone {}", f(full), f(kin));
            }
            kinirl::io::write_json_atomic(&data.join("realism.json"), &r)?;
            Ok(())
        }
        Command::Figures { experiment, reference, out } => figures_cmd(experiment.as_deref(), reference, &out),
        Command::Evaluate { data, split, methods, out, config, seed } => {
            let cfg = run_config(config.as_deref())?;
            evaluate_cmd(&data, &split, &methods, &out, &cfg, seed)
        }
    }
}

fn figures_cmd(experiment: Option<&Path>, reference: Option<PathBuf>, out: &Path) -> Result<()> {
    let reference = reference.or_else(|| Some(PathBuf::from("../shared/reference")).filter(|p| p.is_dir()));
    anyhow::ensure!(experiment.is_some() || reference.is_some(), "give --experiment, --reference, or both");
    let mut summary = serde_json::Map::new();
    let mut legend = String::from("# Figures\n\nPanels of each row, left to right:\n\n");
    if let Some(path) = experiment {
        let (exp, name) = Experiment::read(path)?;
        let plan = exp.plan(path)?;
        let results = exp.output(&name);
        let data = Dataset::load(&exp.dataset_dir(&name), Grid::square(80), PathPolicy::Error)?;
        let mut nets: Vec<(String, kinirl::nn::Network)> = Vec::new();
        let mut simple: Vec<(String, Method)> = Vec::new();
        for m in &exp.methods {
            let Some(run) =
                plan.iter().find(|r| r.method == *m && runner::is_done(&results, r, runner::Reuse::AnyCode))
            else {
                anyhow::bail!(
                    "method `{}` has no finished run in {}: run the experiment first",
                    m.name,
                    results.display()
                );
            };
            match m.kind {
                kinirl::experiment::MethodKind::Random => simple.push((m.name.clone(), Method::Random)),
                kinirl::experiment::MethodKind::Ekf => simple.push((m.name.clone(), Method::Ekf)),
                _ => {
                    let ckpt = results.join("runs").join(&run.id).join("train/best.safetensors");
                    nets.push((m.name.clone(), kinirl::nn::checkpoint::load_model(&ckpt)?.0));
                }
            }
        }
        let cfg = plan
            .iter()
            .find(|r| r.method.kind == kinirl::experiment::MethodKind::Ours)
            .map(|r| r.config.clone())
            .unwrap_or_default();
        let ours = nets
            .iter()
            .find(|(n, net)| net.config.kind == NetworkKind::TwoStage && exp.methods.iter().any(|m| &m.name == n))
            .map(|(_, n)| n.clone())
            .context("the experiment has no `ours` method")?;
        let mut methods: Vec<(String, Method)> = Vec::new();
        for m in &exp.methods {
            if let Some((_, net)) = nets.iter().find(|(n, _)| n == &m.name) {
                methods.push((m.name.clone(), Method::Network(net)));
            } else if let Some(i) = simple.iter().position(|(n, _)| n == &m.name) {
                let (n, meth) = simple.remove(i);
                methods.push((n, meth));
            }
        }
        let dir = out.join("synthetic");
        let report = kinirl::figures::synthetic(&dir, &data, &methods, &ours, &cfg)?;
        legend.push_str("## synthetic/\n\n");
        for (f, p) in &report.panels {
            legend.push_str(&format!("- `{f}`: {p}\n"));
        }
        if let Some(e) = &report.speed_effect {
            outln!(
                "Figure 1 (synthetic, {} junction samples): turning share {:.3} ± {:.3} at 3 m/s, {:.3} ± {:.3} at 9 m/s; difference {:.3} ± {:.3} ({})",
                e.samples, e.slow.mean, e.slow.ci95, e.fast.mean, e.fast.ci95, e.difference.mean, e.difference.ci95,
                if e.claim_holds { "slow > fast: the paper's claim holds" } else { "the paper's claim is not supported" }
            );
        }
        summary.insert("synthetic".into(), serde_json::to_value(&report)?);
    }
    if let Some(r) = reference {
        let ex = r.join("upstream-example");
        let grid = Grid::square(80);
        let samples = ["demo_input.mat", "example_input_narrow_trail.mat"]
            .iter()
            .map(|f| Sample::read(&ex.join(f), grid, PathPolicy::Error))
            .collect::<kinirl::Result<Vec<_>>>()?;
        let norm = Normalisation::read(&ex.join("data_mean_std.mat"))?;
        let net = load_weights(&ex.join("example_weights6.34.pth"), &NetworkConfig::default())?;
        let report = kinirl::figures::authors(&out.join("authors"), &samples, &norm, &net, &RunConfig::default())?;
        legend.push_str("\n## authors/ (the authors' two examples, their weights)\n\n");
        for (f, p) in report.panels.iter().filter(|(f, _)| report.files.contains(f)) {
            legend.push_str(&format!("- `{f}`: {p}\n"));
        }
        if let Some(e) = &report.speed_effect {
            outln!(
                "Figure 1 (authors' model, their 2 samples): turning share {:.3} at 3 m/s, {:.3} at 9 m/s",
                e.slow.mean,
                e.fast.mean
            );
        }
        summary.insert("authors".into(), serde_json::to_value(&report)?);
    }
    kinirl::io::write_atomic(&out.join("README.md"), legend.as_bytes())?;
    kinirl::io::write_json_atomic(&out.join("figures.json"), &summary)?;
    outln!("wrote {}", out.display());
    Ok(())
}

/// The run configuration of `--config`, or the defaults.
/// The reuse policy of `--keep-stale`.
fn reuse(keep_stale: bool) -> runner::Reuse {
    if keep_stale {
        runner::Reuse::AnyCode
    } else {
        runner::Reuse::SameCode
    }
}

fn run_config(path: Option<&Path>) -> Result<RunConfig> {
    Ok(match path {
        Some(p) => read_json(p)?,
        None => RunConfig::default(),
    })
}

fn parse_split(name: &str) -> Result<Split> {
    Split::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .with_context(|| format!("unknown split `{name}` (train, val or test)"))
}

fn evaluate_cmd(data: &Path, split: &str, methods: &[String], out: &Path, cfg: &RunConfig, seed: u64) -> Result<()> {
    let ds = Dataset::load(data, Grid::square(80), PathPolicy::Error)?;
    let items = ds.split(parse_split(split)?);
    let mut reports = Vec::new();
    let mut csv = String::from(
        "method,id,trajectory_type,situation,nll,zero_probability_steps,hausdorff,ade,fde,min_ade,min_fde\n",
    );
    let mut progress = Progress::new("evaluate", methods.len() as u64);
    for spec in methods {
        let (name, results) = match spec.split_once('=') {
            Some((name, ckpt)) => {
                let (net, _) = kinirl::nn::checkpoint::load_model(Path::new(ckpt))?;
                (name.to_string(), evaluate(&Method::Network(&net), items, &ds.norm, cfg, seed)?)
            }
            None => match spec.as_str() {
                "random" => ("random".to_string(), evaluate(&Method::Random, items, &ds.norm, cfg, seed)?),
                "ekf" => ("ekf".to_string(), evaluate(&Method::Ekf, items, &ds.norm, cfg, seed)?),
                other => anyhow::bail!("unknown method `{other}`: use random, ekf or NAME=CHECKPOINT"),
            },
        };
        for r in &results {
            csv.push_str(&format!(
                "{name},{},{},{},{},{},{},{},{},{},{}\n",
                r.id,
                r.trajectory_type,
                r.situation.clone().unwrap_or_default(),
                r.nll.value,
                r.nll.zero_probability_steps,
                r.hausdorff,
                r.sampled.ade,
                r.sampled.fde,
                r.sampled.min_ade_k,
                r.sampled.min_fde_k
            ));
        }
        reports.push(MethodReport::new(&name, &results));
        progress.inc(1, &name);
    }
    progress.finish();
    let table = markdown(&reports, &format!("{} split of {}", split, data.display()));
    kinirl::io::write_atomic(&out.join("table.md"), table.as_bytes())?;
    kinirl::io::write_atomic(&out.join("samples.csv"), csv.as_bytes())?;
    let json = serde_json::json!({
        "data": data.display().to_string(), "split": split, "methods": methods, "config": cfg,
        "code_version": kinirl::io::code_version(), "reports": reports,
    });
    kinirl::io::write_json_atomic(&out.join("results.json"), &json)?;
    out!("{table}");
    Ok(())
}

fn generate_cmd(out: &Path, cfg: &GeneratorConfig, seed: u64, preview: bool) -> Result<()> {
    let t0 = std::time::Instant::now();
    let manifest = kinirl::experiment::runner::generate_with_progress(out, cfg, seed)?;
    outln!("wrote {} samples to {} in {:.1} s", manifest.samples.len(), out.display(), t0.elapsed().as_secs_f64());
    if preview {
        for f in synthetic::write_preview(out)? {
            outln!("preview {}", f.display());
        }
    }
    Ok(())
}

/// The network a method trains.
fn method_network(method: &str, base: &NetworkConfig) -> Result<NetworkConfig> {
    let kind = match method {
        "ours" => NetworkKind::TwoStage,
        "env_only" => NetworkKind::EnvOnly,
        "bc" => NetworkKind::BehaviourCloning,
        other => anyhow::bail!("unknown method `{other}` (expected ours, env_only or bc)"),
    };
    Ok(NetworkConfig { kind, ..base.clone() })
}

fn train_cmd(method: &str, data: &Path, out: &Path, cfg: RunConfig, seed: u64, trace: TraceConfig) -> Result<()> {
    let network = method_network(method, &cfg.network)?;
    let ds = Dataset::load(data, Grid::square(80), PathPolicy::Error)?;
    let run = serde_json::json!({ "method": method, "data": data.display().to_string() });
    let mut trainer = Trainer::new(&ds, network, cfg, seed, out, run)?;
    trainer.set_trace(trace);
    if trainer.step() > 0 {
        eprintln!("resuming {} from step {}", out.display(), trainer.step());
    }
    let summary = trainer.run(method)?;
    outln!(
        "trained {} steps ({:.3} s/step); best validation NLL {:.4} at step {} -> {}",
        summary.steps,
        summary.seconds_per_step,
        summary.best_val_nll,
        summary.best_step,
        summary.best_checkpoint.display()
    );
    Ok(())
}

fn import_torch(input: &Path, output: &Path) -> Result<()> {
    let net = load_weights(input, &NetworkConfig::default())?;
    let ckpt = kinirl::nn::torch_import::read_torch_legacy(input)?;
    let meta = kinirl::nn::checkpoint::CheckpointMeta {
        network: net.config.clone(),
        step: ckpt.scalars.get("step").copied().unwrap_or(0.0) as u64,
        seed: 0,
        code_version: kinirl::io::code_version(),
        config: serde_json::json!({ "imported_from": input.display().to_string(), "scalars": ckpt.scalars }),
    };
    kinirl::nn::checkpoint::save_model(output, &net, &meta)?;
    outln!("wrote {} ({} tensors, {} parameters)", output.display(), net.names.len(), net.num_parameters());
    Ok(())
}

fn grid_json(values: &[f64], g: Grid) -> serde_json::Value {
    serde_json::Value::Array(values.chunks(g.cols).map(|row| serde_json::json!(row)).collect())
}

fn predict_cmd(
    sample: &Path,
    weights: &Path,
    mean_std: &Path,
    out: &Path,
    cfg: &PredictConfig,
    repair: bool,
) -> Result<()> {
    let policy = if repair { PathPolicy::Repair } else { PathPolicy::Error };
    let s = Sample::read(sample, Grid::square(80), policy)?;
    let norm = Normalisation::read(mean_std)?;
    let net = load_weights(weights, &NetworkConfig::default())?;
    let p = predict(&net, &s, &norm, cfg)?;
    let g = s.grid();
    let json = serde_json::json!({
        "sample": sample.display().to_string(),
        "weights": weights.display().to_string(),
        "config": cfg,
        "code_version": kinirl::io::code_version(),
        "kinematics": p.kinematics,
        "value_iteration": { "iterations": p.value.iterations, "residual": p.value.residual, "converged": p.value.converged },
        "horizon": p.horizon,
        "nll": p.nll,
        "sampled": p.sampled,
        "reward": grid_json(&p.reward, g),
        "value": grid_json(&p.value.value, g),
        "svf": grid_json(&p.svf, g),
    });
    kinirl::io::write_json_atomic(&out.join("prediction.json"), &json)?;
    let panels = [
        ("reward.png", heatmap(&p.reward, g.rows, g.cols, Scale::Auto)),
        ("value.png", heatmap(&p.value.value, g.rows, g.cols, Scale::Auto)),
        ("svf.png", heatmap(&p.svf, g.rows, g.cols, Scale::Log(1e-3))),
        ("sample.png", sample_rgb(&s.feat, &s.past.cells, &s.future.cells)),
    ];
    for (name, img) in &panels {
        img.upscale(4).save_png(&out.join(name))?;
    }
    let all: Vec<Image> = panels.iter().map(|(_, i)| i.upscale(4)).collect();
    Image::grid(&all, 4, 8).save_png(&out.join("overview.png"))?;
    kinirl::viewer::write_prediction_viewer(&out.join("prediction.html"), &s, &p, cfg)?;
    if !p.value.converged {
        eprintln!(
            "warning: value iteration stopped at {} sweeps with residual {:.3e}",
            p.value.iterations, p.value.residual
        );
    }
    outln!("kappa {:.6}  vx {:.4}  vy {:.4}", p.kinematics.kappa, p.kinematics.vx, p.kinematics.vy);
    outln!("value iteration: {} sweeps, residual {:.2e}", p.value.iterations, p.value.residual);
    if let (Some(nll), Some(h)) = (p.nll, p.sampled) {
        outln!(
            "NLL {:.6} ({} transitions, {} zero-probability steps)",
            nll.value,
            nll.transitions,
            nll.zero_probability_steps
        );
        outln!("Hausdorff {:.4} ± {:.4} over {} sampled paths", h.hausdorff_mean, h.hausdorff_std, h.samples);
    }
    outln!("wrote {}", out.display());
    Ok(())
}
