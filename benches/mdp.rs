//! MDP speed (issue 3): value iteration + policy + expected SVF + NLL for one 80 × 80 sample,
//! horizon 56, tolerance 0.01, on one thread. For scale: a vectorised numpy implementation of
//! the same steps takes about 4.4 ms per sample on the reference machine, the authors' Python
//! loops about 190 ms.
//!
//! The reward map is a fixed smooth field with the range and spread of the authors' demo
//! reward (0.08–1.2, mean 0.56, std 0.21), so that value iteration needs a realistic number of
//! sweeps.
//!
//! Run: `cargo bench --bench mdp`.

use criterion::{criterion_group, criterion_main, Criterion};
use kinirl::mdp::{solve, svf, value_iteration, Backup, Grid, Policy, Sweep, ValueIterationConfig};
use kinirl::metrics::nll;
use std::hint::black_box;

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

fn reward(g: Grid) -> Vec<f64> {
    (0..g.len())
        .map(|s| {
            let (x, y) = ((s / g.cols) as f64, (s % g.cols) as f64);
            let trail = (-((y - 40.0 - 0.3 * (x - 40.0)).powi(2)) / 18.0).exp();
            0.45 + 0.6 * trail + 0.08 * (x * 0.37).sin() * (y * 0.23).cos()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let g = Grid::square(80);
    let r = reward(g);
    let path: Vec<(i64, i64)> = (0..56).map(|i| (40 + i / 2 + i % 2, 40 + i / 2)).collect();
    let mut group = c.benchmark_group("mdp");
    for (label, sweep) in [("gauss_seidel", Sweep::GaussSeidel), ("synchronous", Sweep::Synchronous)] {
        for backup in [Backup::Authors, Backup::Soft] {
            let vi = ValueIterationConfig { tolerance: 0.01, sweep, backup, ..Default::default() };
            let name = format!("vi_policy_svf_nll/80x80_h56_tol0.01/{label}/{backup:?}/1thread").to_lowercase();
            group.bench_function(name, |b| {
                // The MDP code is single-threaded: it runs on the bench's own thread.
                b.iter(|| {
                    let (_, policy) = solve(g, black_box(&r), &vi, 20.0).expect("solve");
                    let svf = svf::expected_svf(&policy, path[0], 56).expect("svf");
                    let n = nll(&policy, &path, "bench").expect("nll");
                    black_box((svf[0], n.value))
                })
            });
        }
    }
    group.finish();
    // The parts of the synchronous, authors' pipeline, for the profile (issue 13).
    let vi = ValueIterationConfig { tolerance: 0.01, sweep: Sweep::Synchronous, ..Default::default() };
    let (value, policy) = solve(g, &r, &vi, 20.0).expect("solve");
    let mut parts = c.benchmark_group("mdp_parts");
    parts.bench_function("value_iteration", |b| {
        b.iter(|| black_box(value_iteration(g, black_box(&r), &vi, 20.0).expect("vi").iterations))
    });
    parts.bench_function("policy", |b| {
        b.iter(|| {
            let p = Policy::from_values(g, black_box(&r), &value.value, vi.discount, vi.backup, 20.0);
            black_box(p.expect("policy").prob[0][0])
        })
    });
    parts.bench_function("svf", |b| {
        b.iter(|| black_box(svf::expected_svf(black_box(&policy), path[0], 56).expect("svf")[0]))
    });
    parts.bench_function("nll", |b| b.iter(|| black_box(nll(black_box(&policy), &path, "bench").expect("nll").value)));
    parts.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
