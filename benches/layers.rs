//! Per-layer profile of the paper's network (issue 13): for every conv layer at batch 16 on
//! 80 × 80, one thread, the median time of its forward pass, of its input gradient (dX) and of
//! its weight and bias gradients (dW), with each figure's share of the whole network's
//! forward + backward, and the nominal GFLOP/s (direct-convolution multiply-adds × 2) as a
//! fraction of a large GEMM through the same `gemm` timed in the same run — so that profiles
//! taken on different CPUs can be compared.
//!
//! Run: `cargo bench --bench layers` (about a minute). The first layer's dX is not needed in
//! training (its input is data) and is shown for completeness only.

use kinirl::autograd::conv;
use kinirl::gemm::{gemm, Trans};
use kinirl::nn::{InitScheme, Network, NetworkConfig};
use kinirl::Tensor;
use std::hint::black_box;
use std::time::Instant;

#[global_allocator]
static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;

const BATCH: usize = 16;
const GRID: usize = 80;
const REPS: usize = 7;

/// Median wall time of `REPS` runs of `f`, after one warm-up run, in seconds.
fn median(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..REPS)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[REPS / 2]
}

fn filled(shape: &[usize], salt: usize) -> Tensor<f32> {
    let n: usize = shape.iter().product();
    Tensor::from_vec(shape, (0..n).map(|i| (((i * 31 + salt) % 97) as f32 / 48.5) - 1.0).collect()).expect("tensor")
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    pool.install(|| {
        let n = 2048;
        let (a, b) = (filled(&[n, n], 1), filled(&[n, n], 2));
        let mut c = vec![0.0f32; n * n];
        let t = median(|| gemm(&mut c, a.data(), Trans::No, b.data(), Trans::No, n, n, n, false));
        let peak = 2.0 * (n * n * n) as f64 / t / 1e9;
        println!("reference: gemm {n}³ f32, one thread: {peak:.1} GFLOP/s");

        let net = Network::new(NetworkConfig::default(), InitScheme::Authors, 0).expect("network");
        let layers: Vec<_> = net.stage_one.iter().chain(&net.stage_two).collect();
        let mut rows = Vec::new();
        for (i, layer) in layers.iter().enumerate() {
            let (w, bias) = (&net.params[2 * i], &net.params[2 * i + 1]);
            let x = filled(&[BATCH, layer.cin, GRID, GRID], i);
            let y = conv::forward(&x, w, Some(bias), layer.params).expect("forward");
            let dy = filled(y.shape(), i + 7);
            let fwd = median(|| {
                black_box(conv::forward(&x, w, Some(bias), layer.params).expect("forward"));
            });
            let grad = |need| {
                median(|| {
                    black_box(conv::backward(&x, w, Some(bias), &y, &dy, layer.params, need).expect("backward"));
                })
            };
            let dx = grad([true, false, false]);
            let dw = grad([false, true, true]);
            let macs = (BATCH * GRID * GRID * layer.cin * layer.cout * layer.params.kernel.pow(2)) as f64;
            rows.push((layer.name.clone(), layer.cin, layer.cout, layer.params, fwd, dx, dw, macs));
        }
        // The training step needs every dX but the first layer's.
        let total: f64 = rows.iter().enumerate().map(|(i, r)| r.4 + r.6 + if i > 0 { r.5 } else { 0.0 }).sum();
        // Nominal: the direct sum's multiply-adds, forward once and backward twice (dX and dW).
        let flops: f64 = rows.iter().enumerate().map(|(i, r)| 2.0 * r.7 * if i > 0 { 3.0 } else { 2.0 }).sum();
        println!(
            "network forward + backward (sum of the parts below): {total:.3} s, batch {BATCH}, {GRID}×{GRID}: \
             {:.0} GFLOP/s nominal, {:.2} × the gemm",
            flops / total / 1e9,
            flops / total / 1e9 / peak
        );
        println!(
            "| layer | shape | forward s (share) | dX s (share) | dW s (share) | GFLOP/s nominal (÷ gemm) fwd / dX / dW |"
        );
        println!("| --- | --- | --- | --- | --- | --- |");
        for (i, (name, cin, cout, p, fwd, dx, dw, macs)) in rows.iter().enumerate() {
            let rate = |t: f64| 2.0 * macs / t / 1e9;
            let share = |t: f64| 100.0 * t / total;
            let dx_share = if i > 0 { format!("{:.1}%", share(*dx)) } else { "not needed".into() };
            println!(
                "| {name} | {cin}→{cout} {k}×{k} d{d} | {fwd:.4} ({:.1}%) | {dx:.4} ({dx_share}) | {dw:.4} ({:.1}%) | {:.0} / {:.0} / {:.0} ({:.2} / {:.2} / {:.2}) |",
                share(*fwd),
                share(*dw),
                rate(*fwd),
                rate(*dx),
                rate(*dw),
                rate(*fwd) / peak,
                rate(*dx) / peak,
                rate(*dw) / peak,
                k = p.kernel,
                d = p.dilation,
            );
        }
    });
}
