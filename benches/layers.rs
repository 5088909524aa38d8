//! Per-layer profile of the paper's network (issue 13): for every conv layer at batch 16 on
//! 80 × 80, one thread, the median time of its forward pass, of its input gradient (dX) and of
//! its weight and bias gradients (dW), with each figure's share of the whole network's
//! forward + backward, and the nominal GFLOP/s (direct-convolution multiply-adds × 2) as a
//! fraction of a large GEMM through the same `gemm` timed in the same run — so that profiles
//! taken on different CPUs can be compared.
//!
//! Run: `cargo bench --bench layers` (about a minute; `-- f2x2` for Winograd F(2×2, 3×3), the
//! default until issue 13, in the wide layers). The first layer's dX is not needed in
//! training (its input is data) and is shown for completeness only.

use kinirl::autograd::{conv, WinogradTile};
use kinirl::gemm::{gemm, Trans};
use kinirl::nn::network::ConvLayer;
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
    kinirl::recycle::enable(kinirl::recycle::DEFAULT_BUDGET);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    pool.install(|| {
        let n = 2048;
        let (a, b) = (filled(&[n, n], 1), filled(&[n, n], 2));
        let mut c = vec![0.0f32; n * n];
        let t = median(|| gemm(&mut c, a.data(), Trans::No, b.data(), Trans::No, n, n, n, false));
        let peak = 2.0 * (n * n * n) as f64 / t / 1e9;
        println!("reference: gemm {n}³ f32, one thread: {peak:.1} GFLOP/s");

        let winograd = if std::env::args().any(|a| a == "f2x2") { WinogradTile::F2x2 } else { WinogradTile::default() };
        println!("Winograd {winograd:?} in the wide 3×3 layers");
        let config = NetworkConfig { winograd, ..NetworkConfig::default() };
        let net = Network::new(config, InitScheme::Authors, 0).expect("network");
        let layers: Vec<&ConvLayer> = net.stage_one.iter().chain(&net.stage_two).collect();
        // Per layer: forward, dX and dW seconds.
        let mut times = Vec::new();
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
            times.push([fwd, grad([true, false, false]), grad([false, true, true])]);
        }
        // The training step needs every pass but the first layer's dX (its input is data).
        let needed = |i: usize| [true, i > 0, true];
        let total: f64 = times.iter().enumerate().map(|(i, t)| (0..3).filter(|&p| needed(i)[p]).map(|p| t[p]).sum::<f64>()).sum();
        // Nominal: the direct sum's multiply-adds, twice for FLOP, once per needed pass.
        let flops = |l: &ConvLayer| 2.0 * (BATCH * GRID * GRID * l.cin * l.cout * l.params.kernel.pow(2)) as f64;
        let step_flops: f64 =
            layers.iter().enumerate().map(|(i, l)| flops(l) * needed(i).iter().filter(|&&n| n).count() as f64).sum();
        println!(
            "network forward + backward (sum of the parts below): {total:.3} s, batch {BATCH}, {GRID}×{GRID}: \
             {:.0} GFLOP/s nominal, {:.2} × the gemm",
            step_flops / total / 1e9,
            step_flops / total / 1e9 / peak
        );
        println!(
            "| layer | shape | forward s (share) | dX s (share) | dW s (share) | GFLOP/s nominal (÷ gemm) fwd / dX / dW |"
        );
        println!("| --- | --- | --- | --- | --- | --- |");
        for (i, (layer, t)) in layers.iter().zip(&times).enumerate() {
            let rate = |t: f64| flops(layer) / t / 1e9;
            let share = |p: usize| {
                if needed(i)[p] {
                    format!("{:.1}%", 100.0 * t[p] / total)
                } else {
                    "not needed".into()
                }
            };
            println!(
                "| {} | {}→{} {k}×{k} d{} | {:.4} ({}) | {:.4} ({}) | {:.4} ({}) | {:.0} / {:.0} / {:.0} ({:.2} / {:.2} / {:.2}) |",
                layer.name,
                layer.cin,
                layer.cout,
                layer.params.dilation,
                t[0],
                share(0),
                t[1],
                share(1),
                t[2],
                share(2),
                rate(t[0]),
                rate(t[1]),
                rate(t[2]),
                rate(t[0]) / peak,
                rate(t[1]) / peak,
                rate(t[2]) / peak,
                k = layer.params.kernel,
            );
        }
    });
}
