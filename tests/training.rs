//! End-to-end training (issue 5) on a small generated benchmark: the validation NLL of the
//! paper's method falls below the uniform policy's, and a seed gives the same parameters
//! whatever the thread count.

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
        generate(&dir, &GeneratorConfig { samples: 200, ..GeneratorConfig::default() }, 5, &|_, _| {}).unwrap();
        let data = Dataset::load(&dir, PathPolicy::Error).unwrap();
        (dir, data)
    })
}

fn config(steps: u64) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.steps = steps;
    cfg.train.batch_size = 8;
    cfg.train.validate_every = (steps / 2).max(1);
    cfg.train.lr = 1e-3;
    cfg
}

#[test]
fn validation_nll_falls_below_the_uniform_policy() {
    let (dir, data) = dataset();
    let out = dir.join("run-e2e");
    let mut trainer = Trainer::new(data, MethodKind::Ours, config(100), 0, &out, serde_json::json!({})).unwrap();
    let before = trainer.evaluate_nll(Split::Val).unwrap();
    let summary = trainer.run("test").unwrap();
    let val = data.split(Split::Val);
    let uniform: f64 =
        val.iter().map(|i| kinirl::evaluate::uniform_nll(i.sample.future.cells.len())).sum::<f64>() / val.len() as f64;
    eprintln!("validation NLL {before:.3} → {:.3}; uniform {uniform:.3}", summary.best_val_nll);
    // 100 steps at batch 8 learn the kinematics and little of the terrain yet: measured
    // 1.502 → 1.310 against the uniform policy's 1.341 on this set.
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
            let mut t = Trainer::new(data, MethodKind::Ours, config(steps), 7, &out, serde_json::json!({})).unwrap();
            t.resume().unwrap();
            t.run("test").unwrap();
            t.net.params.clone()
        })
    };
    let one = train(1, "run-t1", 4);
    let two = train(2, "run-t2", 4);
    assert_eq!(one, two, "parameters differ between 1 and 2 threads");
    // Resuming a 2-step run to 4 steps gives the uninterrupted run's parameters.
    let _ = train(2, "run-resume", 2);
    let resumed = train(2, "run-resume", 4);
    assert_eq!(resumed, one, "a resumed run diverged from an uninterrupted one");
}
