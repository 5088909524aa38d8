//! Network speed (issue 2): forward, and forward + backward with a seed, of the paper's
//! two-stage network at batch 16 on 80 × 80 inputs, on one thread.
//!
//! Throughput is reported in FLOP: the forward pass is 1.295 GFLOP per sample (counted from
//! the conv shapes, 2 FLOP per multiply-add) and the backward pass is counted as twice that,
//! so criterion's "elem/s" reads as FLOP/s.
//!
//! Run: `cargo bench --bench network`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinirl::autograd::Tape;
use kinirl::nn::{InitScheme, Network, NetworkConfig};
use kinirl::Tensor;
use std::hint::black_box;

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

/// Named shapes: (label, batch, grid).
const SHAPES: [(&str, usize, usize); 1] = [("paper_b16_80x80", 16, 80)];

fn conv_flops(net: &Network, grid: usize) -> u64 {
    net.stage_one
        .iter()
        .chain(&net.stage_two)
        .map(|l| 2 * (grid * grid * l.cin * l.cout * l.params.kernel * l.params.kernel) as u64)
        .sum()
}

fn bench(c: &mut Criterion) {
    kinirl::recycle::enable(kinirl::recycle::DEFAULT_BUDGET);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    let net = Network::new(NetworkConfig::default(), InitScheme::Authors, 0).expect("network");
    for (label, batch, grid) in SHAPES {
        let flops = conv_flops(&net, grid) * batch as u64;
        let n = batch * 10 * grid * grid;
        let input =
            Tensor::from_vec(&[batch, 10, grid, grid], (0..n).map(|i| ((i % 97) as f32 / 48.5) - 1.0).collect())
                .expect("input");
        let seed = Tensor::from_vec(
            &[batch, 1, grid, grid],
            (0..batch * grid * grid).map(|i| ((i % 13) as f32 - 6.0) / 6.0).collect(),
        )
        .expect("seed");
        let mut group = c.benchmark_group("network");
        group.sample_size(10);
        group.throughput(Throughput::Elements(flops));
        group.bench_function(format!("forward/{label}/1thread"), |b| {
            b.iter(|| pool.install(|| black_box(net.predict(&input).expect("forward"))))
        });
        group.throughput(Throughput::Elements(3 * flops));
        group.bench_function(format!("forward_backward/{label}/1thread"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let mut tape = Tape::<f32>::new();
                    let params = net.record_params(&mut tape);
                    let x = tape.input(input.clone());
                    let out = net.forward(&mut tape, x, &params).expect("forward");
                    let grads = tape.param_grads_with_seed(out.output, &seed).expect("backward");
                    black_box(params.iter().map(|&p| grads.get(p).map_or(0.0, |g| g.data()[0])).sum::<f32>())
                })
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
