//! End-to-end training (issue 5) on a small generated benchmark: the validation NLL of the
//! paper's method falls below the uniform policy's, a seed gives the same parameters whatever
//! the thread count and with recycled buffers, a run resumes only itself (issue 14), and validation uses evaluation's β.

use kinirl::config::RunConfig;
use kinirl::data::dataset::Dataset;
use kinirl::data::sample::PathPolicy;
use kinirl::data::schema::Split;
use kinirl::data::synthetic::{generate, GeneratorConfig};
use kinirl::method::MethodKind;
use kinirl::train::Trainer;
use std::path::PathBuf;
use std::sync::OnceLock;

fn dataset() -> &'static (PathBuf, Dataset) {
    static DATA: OnceLock<(PathBuf, Dataset)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("kinirl-training-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        generate(&dir, &GeneratorConfig { samples: 400, ..GeneratorConfig::default() }, 5, &|_, _| {}).unwrap();
        let data = Dataset::load(&dir, PathPolicy::Error).unwrap();
        (dir, data)
    })
}

fn config(steps: u64, validate_every: u64) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.steps = steps;
    cfg.train.batch_size = 8;
    cfg.train.validate_every = validate_every;
    cfg.train.lr = 1e-3;
    cfg
}

#[test]
fn validation_nll_falls_below_the_uniform_policy() {
    let (dir, data) = dataset();
    let out = dir.join("run-e2e");
    let mut trainer = Trainer::new(data, MethodKind::Ours, config(100, 50), 0, &out, serde_json::json!({})).unwrap();
    let before = trainer.evaluate_nll(Split::Val).unwrap();
    let summary = trainer.run("test").unwrap();
    let val = data.split(Split::Val);
    let uniform: f64 =
        val.iter().map(|i| kinirl::evaluate::uniform_nll(i.sample.future.cells.len())).sum::<f64>() / val.len() as f64;
    eprintln!("validation NLL {before:.3} → {:.3}; uniform {uniform:.3}", summary.best_val_nll);
    // 100 steps at batch 8 learn the kinematics and little of the terrain yet: measured
    // 1.440 → 1.173 against the uniform policy's 1.312 on this set (1.471 → 0.917 against
    // 1.332 on the benchmark before whole paths and slower drivers, whose longer futures
    // were mostly straight ahead). (With 200 samples the
    // validation split was one or two scenes, and its NLL wandered above 1.5.)
    assert!(summary.best_val_nll < uniform - 0.02, "{} vs uniform {uniform}", summary.best_val_nll);
    assert!(summary.best_val_nll < before - 0.1, "{} vs {before} before training", summary.best_val_nll);
    // The log has one line per step and the checkpoints exist.
    let log = std::fs::read_to_string(out.join("train_log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 100);
    assert!(out.join("best.safetensors").is_file() && out.join("last.optim.safetensors").is_file());
}

#[test]
fn same_seed_same_parameters_whatever_the_thread_count_and_after_resume() {
    let (dir, data) = dataset();
    let train = |threads: usize, name: &str, steps: u64| {
        let out = dir.join(name);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut t = Trainer::new(data, MethodKind::Ours, config(steps, 2), 7, &out, serde_json::json!({})).unwrap();
            t.resume().unwrap();
            t.run("test").unwrap();
            t.net.params.clone()
        })
    };
    // The second run also reuses dropped tensors' buffers (`kinirl::recycle`, which the binaries
    // enable), stale from its earlier steps: that may change no bit either.
    kinirl::recycle::enable(0);
    let one = train(1, "run-t1", 4);
    kinirl::recycle::enable(kinirl::recycle::DEFAULT_BUDGET);
    let two = train(2, "run-t2", 4);
    assert_eq!(one, two, "parameters differ between 1 and 2 threads (and without and with recycled buffers)");
    // Resuming a 2-step run to 4 steps gives the uninterrupted run's parameters.
    let _ = train(2, "run-resume", 2);
    let resumed = train(2, "run-resume", 4);
    assert_eq!(resumed, one, "a resumed run diverged from an uninterrupted one");
}

/// `kinirl train --out DIR` over a run with another seed, method, configuration or dataset, or
/// with fewer steps than it has done, is refused, naming what differs; the same run resumes.
#[test]
fn resuming_refuses_another_run_and_names_what_differs() {
    let (dir, data) = dataset();
    let out = dir.join("run-identity");
    let new = |data, method, cfg: RunConfig, seed| Trainer::new(data, method, cfg, seed, &out, serde_json::json!({}));
    new(data, MethodKind::Ours, config(2, 2), 0).unwrap().run("test").unwrap();
    let refused = |data, method, cfg, seed| {
        let mut t: Trainer = new(data, method, cfg, seed).unwrap();
        t.resume().unwrap_err().to_string()
    };
    let e = refused(data, MethodKind::Ours, config(2, 2), 1);
    assert!(e.contains("seed (0 there, 1 here)") && e.contains("run-identity"), "{e}");
    assert!(refused(data, MethodKind::Bc, config(2, 2), 0).contains("method (\"ours\" there, \"bc\" here)"));
    let mut lr = config(2, 2);
    lr.train.lr = 5e-4;
    assert!(refused(data, MethodKind::Ours, lr, 0).contains("train.lr (0.001 there, 0.0005 here)"));
    assert!(refused(data, MethodKind::Ours, config(1, 2), 0).contains("train.steps (2 done there, 1 here)"));
    let mut other = data.clone();
    other.fingerprint = "0123456789abcdef".into();
    assert!(refused(&other, MethodKind::Ours, config(2, 2), 0).contains("dataset"));
    // The same run, to more steps, resumes.
    let mut t = new(data, MethodKind::Ours, config(3, 2), 0).unwrap();
    assert!(t.resume().unwrap());
    assert_eq!(t.step(), 2);
}

/// Model selection uses the β that evaluation uses (the schedule's final β): the validation
/// NLL of an annealed run at step 0 is that of a run at the final β throughout.
#[test]
fn validation_uses_the_beta_of_evaluation() {
    let (dir, data) = dataset();
    let mut annealed = config(1, 1);
    annealed.mdp.softmax = kinirl::mdp::SoftmaxSchedule {
        start: 1.0,
        end: 20.0,
        steps: 100,
        anneal: kinirl::mdp::policy::Anneal::Geometric,
    };
    let nll = |cfg: RunConfig, name: &str| {
        let t = Trainer::new(data, MethodKind::Ours, cfg, 3, &dir.join(name), serde_json::json!({})).unwrap();
        t.evaluate_nll(Split::Val).unwrap()
    };
    assert_eq!(nll(annealed, "run-annealed"), nll(config(1, 1), "run-constant"));
}
