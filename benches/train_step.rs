//! One full training step (issue 5): batch 16 on the paper's 80 × 80 grid — feature
//! preparation, network forward + backward with the max-ent seed, 16 × (value iteration +
//! policy + expected SVF + NLL), and Adam — on one thread. For scale: about 1.05 s on one
//! thread of the reference machine with PyTorch 2.15 for the network and numpy for the MDP.
//!
//! The data is a small synthetic set generated into a temporary directory first.
//!
//! Run: `cargo bench --bench train_step` (`-- ours/` for ours alone, `ours_f2x2` for ours with
//! Winograd F(2×2, 3×3), the default until issue 13, in the wide layers).

use criterion::{criterion_group, criterion_main, Criterion};
use kinirl::autograd::WinogradTile;
use kinirl::config::RunConfig;
use kinirl::data::dataset::Dataset;
use kinirl::data::sample::PathPolicy;
use kinirl::data::synthetic::{generate, GeneratorConfig};
use kinirl::method::MethodKind;
use kinirl::train::Trainer;

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

fn bench(c: &mut Criterion) {
    kinirl::recycle::enable(kinirl::recycle::DEFAULT_BUDGET);
    let dir = std::env::temp_dir().join(format!("kinirl-bench-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let gen = GeneratorConfig { samples: 100, ..GeneratorConfig::default() };
    generate(&dir, &gen, 0, &|_, _| {}).expect("generate");
    let data = Dataset::load(&dir, PathPolicy::Error).expect("dataset");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    // `ours_f2x2`: ours with Winograd F(2×2, 3×3) in the wide layers (`network.winograd`).
    for (method, winograd, label) in [
        (MethodKind::Ours, WinogradTile::default(), MethodKind::Ours.name().to_string()),
        (MethodKind::Ours, WinogradTile::F2x2, format!("{}_f2x2", MethodKind::Ours.name())),
        (MethodKind::Bc, WinogradTile::default(), MethodKind::Bc.name().to_string()),
    ] {
        let out = dir.join(format!("run-{label}"));
        let mut config = RunConfig::default();
        config.network.winograd = winograd;
        let mut trainer = Trainer::new(&data, method, config, 0, &out, serde_json::json!({})).expect("trainer");
        group.bench_function(format!("{label}/batch16_80x80/1thread"), |b| {
            b.iter(|| pool.install(|| trainer.train_step().expect("step")))
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
