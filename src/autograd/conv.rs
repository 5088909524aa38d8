//! Dilated 2-d convolution, stride 1, with padding, bias and ReLU fused in.
//!
//! `y = act(pad(x) ⊛ w + b)` for `x: [N, Cin, H, W]`, `w: [Cout, Cin, k, k]`, `b: [Cout]`, where
//! `pad` adds `p` cells per side (zero or reflection, as PyTorch's `padding_mode`) and `act` is
//! the identity or ReLU. The fusion is for speed, not semantics: the padded batch and the
//! pre-activation are never materialised (only one sample's padded input at a time), which
//! removes four full passes over the batch per layer; the unfused primitives (pad, add_channel, relu) exist on the tape as well and are
//! gradient-checked against this kernel.
//!
//! Each sample is turned into GEMMs in one of two ways:
//!
//! * **Winograd F(2×2, 3×3)** (3×3 kernels on wide inputs, `Cin ≥ 16`: the dilated layers of
//!   stage one): 16 GEMMs over transformed tiles, 2.25× fewer multiply-adds than the direct
//!   sum; or, if [`Conv2dParams::winograd`] asks for it, F(4×4, 3×3): 36 GEMMs, 4× fewer; see
//!   [`super::winograd`];
//! * **im2col** (every other kernel, and narrow inputs such as the 5 environment channels),
//!   over tiles sized to stay in cache:
//!   `y_tile = W (Cout × K) · col_tile (K × T)`, `K = Cin·k·k`, with
//!   `col[(ci, ky, kx), (oy, ox)] = pad(x)[ci, oy + d·ky, ox + d·kx]`; backward
//!   `dW += g_tile · col_tileᵀ` and `dcol = Wᵀ · g_tile` scattered back (col2im) into `dx`.
//!   A 1 × 1 kernel without padding needs no lowering: the input plane already is its `col`.
//!
//! Bias and ReLU are applied to each output tile while it is hot; backward masks the output
//! gradient by `y > 0` tile by tile and sums it for `db`.
//! Samples run in parallel (rayon); per-sample weight and bias gradients are summed in sample
//! order, so results do not depend on the thread count. The direct-loop oracle the kernels
//! are tested against is at the end of the module.

use super::pad::{self, PadMode};
use super::winograd::{Plan, WinogradTile};
use crate::error::{Error, Result};
use crate::gemm::{gemm, gemm_strided, Trans};
use crate::recycle;
use crate::simd::simd_dispatch;
use crate::tensor::{Float, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Shape algebra and options of a square-kernel, stride-1 dilated convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Conv2dParams {
    /// Kernel size `k` (the kernel is `k × k`).
    pub kernel: usize,
    /// Dilation `d`: taps are `d` cells apart.
    pub dilation: usize,
    /// Padding `p` on each side.
    pub pad: usize,
    /// How the padding is filled.
    pub pad_mode: PadMode,
    /// Whether a ReLU follows (fused).
    pub relu: bool,
    /// The Winograd algorithm, where the Winograd path applies (see the module documentation);
    /// it changes the rounding only.
    #[serde(default)]
    pub winograd: WinogradTile,
}

impl Conv2dParams {
    /// A plain convolution: no padding, no activation.
    pub fn plain(kernel: usize, dilation: usize) -> Self {
        Conv2dParams {
            kernel,
            dilation,
            pad: 0,
            pad_mode: PadMode::Zero,
            relu: false,
            winograd: WinogradTile::default(),
        }
    }

    /// Extent of the kernel's footprint: `d·(k − 1) + 1`.
    pub fn span(&self) -> usize {
        self.dilation * (self.kernel - 1) + 1
    }

    /// Output extent for an input extent `len`, if the footprint fits.
    pub fn out_len(&self, len: usize) -> Option<usize> {
        (len + 2 * self.pad + 1).checked_sub(self.span()).filter(|&v| v > 0)
    }

    /// Validates shapes and returns the geometry.
    pub fn check<T: Float>(&self, x: &Tensor<T>, w: &Tensor<T>, b: Option<&Tensor<T>>) -> Result<Geometry> {
        let op = "conv2d";
        let [n, cin, h, wd] = x.dims4(op)?;
        let [cout, wcin, kh, kw] = w.dims4(op)?;
        let bad = |detail: String| Error::shape(op, &[x.shape(), w.shape()], detail);
        if self.kernel == 0 || self.dilation == 0 {
            return Err(bad(format!("kernel {} and dilation {} must be ≥ 1", self.kernel, self.dilation)));
        }
        if wcin != cin || kh != self.kernel || kw != self.kernel {
            return Err(bad(format!(
                "weight must be [Cout, {cin}, {k}, {k}] for input channels {cin} and kernel {k}",
                k = self.kernel
            )));
        }
        if let Some(b) = b {
            if b.shape() != [cout] {
                return Err(Error::shape(op, &[w.shape(), b.shape()], format!("bias must be [{cout}]")));
            }
        }
        pad::check(op, x.shape(), h, wd, self.pad, self.pad_mode)?;
        match (self.out_len(h), self.out_len(wd)) {
            (Some(ho), Some(wo)) => Ok(Geometry { n, cin, h, w: wd, cout, ho, wo, p: *self }),
            _ => Err(bad(format!(
                "kernel footprint {} does not fit in a {h}×{wd} input padded by {}",
                self.span(),
                self.pad
            ))),
        }
    }
}

/// Sizes of one convolution.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    pub(super) n: usize,
    pub(super) cin: usize,
    pub(super) h: usize,
    pub(super) w: usize,
    pub(super) cout: usize,
    pub(super) ho: usize,
    pub(super) wo: usize,
    pub(super) p: Conv2dParams,
}

/// Lowered-tile budget in elements (~1 MiB of f32), which keeps a tile in L2.
const TILE_ELEMS: usize = 1 << 16;

/// Narrowest input that takes the Winograd path (its GEMMs have inner dimension `Cin`).
const WINOGRAD_MIN_CIN: usize = 16;

simd_dispatch! {
    /// Bias and activation on a tile of outputs.
    pub(super) fn epilogue[T: Float][T](v: &mut [T], bias: T, relu: bool) -> () {
        if relu {
            v.iter_mut().for_each(|x| *x = if *x + bias <= T::ZERO { T::ZERO } else { *x + bias });
        } else {
            v.iter_mut().for_each(|x| *x += bias);
        }
    }
}

simd_dispatch! {
    /// `acc += v`, elementwise.
    pub(super) fn add[T: Float][T](acc: &mut [T], v: &[T]) -> () {
        for (a, &b) in acc.iter_mut().zip(v) {
            *a += b;
        }
    }
}

simd_dispatch! {
    /// The output gradient `g` masked by the activation's derivative at the output `y` (zero
    /// where `y ≤ 0`, if `relu`) into `dst`.
    pub(super) fn mask[T: Float][T](dst: &mut [T], g: &[T], y: &[T], relu: bool) -> () {
        if relu {
            for ((d, &gv), &yv) in dst.iter_mut().zip(g).zip(y) {
                *d = if yv <= T::ZERO { T::ZERO } else { gv };
            }
        } else {
            dst.copy_from_slice(g);
        }
    }
}

impl Geometry {
    fn k(&self) -> usize {
        self.cin * self.p.kernel * self.p.kernel
    }

    /// Whether the input plane can serve as its own im2col matrix.
    fn direct(&self) -> bool {
        self.p.kernel == 1 && self.p.pad == 0
    }

    /// Whether the Winograd path applies (see the module documentation).
    fn winograd(&self) -> bool {
        self.p.kernel == 3 && self.cin >= WINOGRAD_MIN_CIN
    }

    /// Output rows per tile.
    fn tile_rows(&self) -> usize {
        (TILE_ELEMS / (self.k() * self.wo).max(1)).clamp(1, self.ho)
    }

    /// Source column of output column `ox` for kernel column `kx` (None: zero padding).
    #[inline]
    fn src_x(&self, ox: usize, kx: usize) -> Option<usize> {
        pad::source(ox + kx * self.p.dilation, self.p.pad, self.w, self.p.pad_mode)
    }

    /// The range of output columns whose source for kernel column `kx` is the contiguous
    /// interior run `ox + kx·d − p`.
    fn interior(&self, kx: usize) -> (usize, usize) {
        let off = kx * self.p.dilation;
        let lo = self.p.pad.saturating_sub(off).min(self.wo);
        let hi = (self.w + self.p.pad).saturating_sub(off).min(self.wo).max(lo);
        (lo, hi)
    }

    /// Writes the lowered tile for output rows `oy0 .. oy0 + rows` of one sample.
    fn im2col<T: Float>(&self, x: &[T], col: &mut [T], oy0: usize, rows: usize) {
        let (k, d, t) = (self.p.kernel, self.p.dilation, rows * self.wo);
        for ci in 0..self.cin {
            let plane = &x[ci * self.h * self.w..(ci + 1) * self.h * self.w];
            for ky in 0..k {
                for kx in 0..k {
                    let dst = &mut col[((ci * k + ky) * k + kx) * t..][..t];
                    let (lo, hi) = self.interior(kx);
                    for r in 0..rows {
                        let out = &mut dst[r * self.wo..(r + 1) * self.wo];
                        let Some(sy) = pad::source(oy0 + r + ky * d, self.p.pad, self.h, self.p.pad_mode) else {
                            out.iter_mut().for_each(|v| *v = T::ZERO);
                            continue;
                        };
                        let src = &plane[sy * self.w..(sy + 1) * self.w];
                        let start = lo + kx * d - self.p.pad;
                        out[lo..hi].copy_from_slice(&src[start..start + (hi - lo)]);
                        for ox in (0..lo).chain(hi..self.wo) {
                            out[ox] = self.src_x(ox, kx).map_or(T::ZERO, |sx| src[sx]);
                        }
                    }
                }
            }
        }
    }

    /// Adds a lowered gradient tile back into one sample's input gradient.
    fn col2im<T: Float>(&self, col: &[T], dx: &mut [T], oy0: usize, rows: usize) {
        let (k, d, t) = (self.p.kernel, self.p.dilation, rows * self.wo);
        for ci in 0..self.cin {
            let plane = &mut dx[ci * self.h * self.w..(ci + 1) * self.h * self.w];
            for ky in 0..k {
                for kx in 0..k {
                    let src = &col[((ci * k + ky) * k + kx) * t..][..t];
                    let (lo, hi) = self.interior(kx);
                    for r in 0..rows {
                        let Some(sy) = pad::source(oy0 + r + ky * d, self.p.pad, self.h, self.p.pad_mode) else {
                            continue;
                        };
                        let g = &src[r * self.wo..(r + 1) * self.wo];
                        let row = &mut plane[sy * self.w..(sy + 1) * self.w];
                        let start = lo + kx * d - self.p.pad;
                        add(&mut row[start..start + (hi - lo)], &g[lo..hi]);
                        for ox in (0..lo).chain(hi..self.wo) {
                            if let Some(sx) = self.src_x(ox, kx) {
                                row[sx] += g[ox];
                            }
                        }
                    }
                }
            }
        }
    }
}

simd_dispatch! {
    /// Sum with eight independent accumulators, so that it vectorises (a fixed order: the
    /// result does not depend on the thread count or the CPU).
    pub(super) fn lane_sum[T: Float][T](v: &[T]) -> T {
        let mut acc = [T::ZERO; 8];
        let chunks = v.chunks_exact(8);
        let rest = chunks.remainder();
        for c in chunks {
            for (a, &x) in acc.iter_mut().zip(c) {
                *a += x;
            }
        }
        acc.iter().copied().sum::<T>() + rest.iter().copied().sum::<T>()
    }
}

/// Forward pass. `b` is the optional bias.
pub fn forward<T: Float>(x: &Tensor<T>, w: &Tensor<T>, b: Option<&Tensor<T>>, p: Conv2dParams) -> Result<Tensor<T>> {
    let g = p.check(x, w, b)?;
    let (in_len, hw_out) = (g.cin * g.h * g.w, g.ho * g.wo);
    // Every path below writes each output element before anything reads it.
    let mut out = recycle::take_overwritten(g.n * g.cout * hw_out);
    let tile = g.tile_rows();
    let plan = g.winograd().then(|| Plan::new(&g, w));
    let samples = out.par_chunks_mut(g.cout * hw_out).zip(x.data().par_chunks(in_len));
    samples.for_each_init(
        || plan.as_ref().map(Plan::scratch),
        |scratch, (y, xs)| {
            if let (Some(plan), Some(scratch)) = (&plan, scratch) {
                plan.forward(scratch, xs, b, y);
                return;
            }
            let mut col = if g.direct() { Vec::new() } else { vec![T::ZERO; g.k() * tile * g.wo] };
            let mut oy0 = 0;
            while oy0 < g.ho {
                let rows = tile.min(g.ho - oy0);
                let t = rows * g.wo;
                let y_tile = &mut y[oy0 * g.wo..];
                // The input plane is its own lowered matrix for a plain 1 × 1 kernel.
                let (lowered, ld): (&[T], usize) = if g.direct() {
                    (&xs[oy0 * g.wo..], hw_out)
                } else {
                    g.im2col(xs, &mut col, oy0, rows);
                    (&col, t)
                };
                gemm_strided(
                    y_tile,
                    hw_out,
                    w.data(),
                    g.k(),
                    Trans::No,
                    lowered,
                    ld,
                    Trans::No,
                    [g.cout, g.k(), t],
                    false,
                );
                for co in 0..g.cout {
                    let bias = b.map_or(T::ZERO, |b| b.data()[co]);
                    epilogue(&mut y[co * hw_out + oy0 * g.wo..][..t], bias, p.relu);
                }
                oy0 += rows;
            }
        },
    );
    Tensor::from_vec(&[g.n, g.cout, g.ho, g.wo], out)
}

/// Gradients of [`forward`] given its output `y` (for the ReLU mask) and the output gradient
/// `dy`: `(dx, dw, db)`, each computed only when asked for.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn backward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    b: Option<&Tensor<T>>,
    y: &Tensor<T>,
    dy: &Tensor<T>,
    p: Conv2dParams,
    need: [bool; 3],
) -> Result<(Option<Tensor<T>>, Option<Tensor<T>>, Option<Tensor<T>>)> {
    let g = p.check(x, w, b)?;
    let out_shape = [g.n, g.cout, g.ho, g.wo];
    y.expect_shape("conv2d backward", &out_shape)?;
    dy.expect_shape("conv2d backward", &out_shape)?;
    let [need_dx, need_dw, need_db] = need;
    let (in_len, hw_out, k) = (g.cin * g.h * g.w, g.ho * g.wo, g.k());
    let tile = g.tile_rows();
    let dx_len = if need_dx { g.n * in_len } else { 0 };
    // The Winograd path clears each input-gradient row where it first adds into it and the
    // plain 1 × 1 path overwrites its tiles; col2im accumulates into zeros.
    let mut dx = if g.winograd() || g.direct() { recycle::take_overwritten(dx_len) } else { vec![T::ZERO; dx_len] };
    // Per sample: the weight gradient followed by the bias gradient.
    let part = g.cout * k + g.cout;
    let mut partial = vec![T::ZERO; g.n * part];
    let dx_chunks: Vec<&mut [T]> = if need_dx { dx.chunks_mut(in_len).collect() } else { Vec::new() };
    let mut dx_iter = dx_chunks.into_iter();
    let plan = g.winograd().then(|| Plan::new(&g, w));
    let jobs: Vec<(usize, Option<&mut [T]>, &mut [T])> =
        partial.chunks_mut(part).enumerate().map(|(s, pw)| (s, dx_iter.next(), pw)).collect();
    jobs.into_par_iter().for_each_init(
        || plan.as_ref().map(Plan::scratch),
        |scratch, (s, mut dxs, pw)| {
            let xs = &x.data()[s * in_len..(s + 1) * in_len];
            let ys = &y.data()[s * g.cout * hw_out..(s + 1) * g.cout * hw_out];
            let gs = &dy.data()[s * g.cout * hw_out..(s + 1) * g.cout * hw_out];
            let (dws, dbs) = pw.split_at_mut(g.cout * k);
            if let (Some(plan), Some(scratch)) = (&plan, scratch) {
                plan.backward(scratch, xs, ys, gs, dws, dbs, dxs, need_dw);
                return;
            }
            let mut gm = vec![T::ZERO; g.cout * tile * g.wo];
            let mut col = vec![T::ZERO; if g.direct() { 0 } else { k * tile * g.wo }];
            let mut first = true;
            let mut oy0 = 0;
            while oy0 < g.ho {
                let rows = tile.min(g.ho - oy0);
                let t = rows * g.wo;
                // The masked output gradient of this tile, contiguous.
                for co in 0..g.cout {
                    let (src, out) = (&gs[co * hw_out + oy0 * g.wo..][..t], &ys[co * hw_out + oy0 * g.wo..][..t]);
                    let dst = &mut gm[co * t..(co + 1) * t];
                    mask(dst, src, out, p.relu);
                    dbs[co] += lane_sum(dst);
                }
                let gm = &gm[..g.cout * t];
                if g.direct() {
                    if need_dw {
                        gemm_strided(
                            dws,
                            k,
                            gm,
                            t,
                            Trans::No,
                            &xs[oy0 * g.wo..],
                            hw_out,
                            Trans::Yes,
                            [g.cout, t, k],
                            !first,
                        );
                    }
                    if let Some(dxs) = dxs.as_deref_mut() {
                        gemm_strided(
                            &mut dxs[oy0 * g.wo..],
                            hw_out,
                            w.data(),
                            k,
                            Trans::Yes,
                            gm,
                            t,
                            Trans::No,
                            [k, g.cout, t],
                            false,
                        );
                    }
                } else {
                    let col = &mut col[..k * t];
                    if need_dw {
                        g.im2col(xs, col, oy0, rows);
                        gemm(dws, gm, Trans::No, col, Trans::Yes, g.cout, t, k, !first);
                    }
                    if let Some(dxs) = dxs.as_deref_mut() {
                        gemm(col, w.data(), Trans::Yes, gm, Trans::No, k, g.cout, t, false);
                        g.col2im(col, dxs, oy0, rows);
                    }
                }
                first = false;
                oy0 += rows;
            }
        },
    );
    let mut dw = vec![T::ZERO; g.cout * k];
    let mut db = vec![T::ZERO; g.cout];
    for pw in partial.chunks(part) {
        dw.iter_mut().zip(&pw[..g.cout * k]).for_each(|(a, &v)| *a += v);
        db.iter_mut().zip(&pw[g.cout * k..]).for_each(|(a, &v)| *a += v);
    }
    Ok((
        need_dx.then(|| Tensor::from_vec(x.shape(), dx)).transpose()?,
        need_dw.then(|| Tensor::from_vec(w.shape(), dw)).transpose()?,
        (need_db && b.is_some()).then(|| Tensor::from_vec(&[g.cout], db)).transpose()?,
    ))
}

/// Direct loops, padding included: the oracle for [`forward`].
pub fn naive_forward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    b: Option<&Tensor<T>>,
    p: Conv2dParams,
) -> Result<Tensor<T>> {
    let g = p.check(x, w, b)?;
    let k = p.kernel;
    let mut y = Tensor::zeros(&[g.n, g.cout, g.ho, g.wo]);
    for s in 0..g.n {
        for co in 0..g.cout {
            for oy in 0..g.ho {
                for ox in 0..g.wo {
                    let mut acc = b.map_or(T::ZERO, |b| b.data()[co]);
                    for ci in 0..g.cin {
                        for ky in 0..k {
                            for kx in 0..k {
                                let sy = pad::source(oy + p.dilation * ky, p.pad, g.h, p.pad_mode);
                                let sx = pad::source(ox + p.dilation * kx, p.pad, g.w, p.pad_mode);
                                if let (Some(sy), Some(sx)) = (sy, sx) {
                                    acc += x.data()[((s * g.cin + ci) * g.h + sy) * g.w + sx]
                                        * w.data()[((co * g.cin + ci) * k + ky) * k + kx];
                                }
                            }
                        }
                    }
                    if p.relu && acc <= T::ZERO {
                        acc = T::ZERO;
                    }
                    y.data_mut()[((s * g.cout + co) * g.ho + oy) * g.wo + ox] = acc;
                }
            }
        }
    }
    Ok(y)
}

/// Direct loops: the oracle for [`backward`] (`dx`, `dw`, `db`).
pub fn naive_backward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    y: &Tensor<T>,
    dy: &Tensor<T>,
    p: Conv2dParams,
) -> Result<[Tensor<T>; 3]> {
    let g = p.check(x, w, None)?;
    let k = p.kernel;
    let mut dx = Tensor::zeros(x.shape());
    let mut dw = Tensor::zeros(w.shape());
    let mut db = Tensor::zeros(&[g.cout]);
    for s in 0..g.n {
        for co in 0..g.cout {
            for oy in 0..g.ho {
                for ox in 0..g.wo {
                    let o = ((s * g.cout + co) * g.ho + oy) * g.wo + ox;
                    let gv = if p.relu && y.data()[o] <= T::ZERO { T::ZERO } else { dy.data()[o] };
                    db.data_mut()[co] += gv;
                    for ci in 0..g.cin {
                        for ky in 0..k {
                            for kx in 0..k {
                                let sy = pad::source(oy + p.dilation * ky, p.pad, g.h, p.pad_mode);
                                let sx = pad::source(ox + p.dilation * kx, p.pad, g.w, p.pad_mode);
                                if let (Some(sy), Some(sx)) = (sy, sx) {
                                    let xi = ((s * g.cin + ci) * g.h + sy) * g.w + sx;
                                    let wi = ((co * g.cin + ci) * k + ky) * k + kx;
                                    dx.data_mut()[xi] += gv * w.data()[wi];
                                    dw.data_mut()[wi] += gv * x.data()[xi];
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok([dx, dw, db])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    fn random(shape: &[usize], seed: u64) -> Tensor<f64> {
        let mut rng = crate::rng::stream(seed, "conv-test", 0);
        let n = shape.iter().product();
        Tensor::from_vec(shape, (0..n).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect()).unwrap()
    }

    /// The fast forward and both gradients (for an output gradient drawn with `seed`) agree
    /// with the direct-loop oracle within `tol`.
    fn assert_matches_oracle(x: &Tensor<f64>, wt: &Tensor<f64>, b: &Tensor<f64>, p: Conv2dParams, seed: u64, tol: f64) {
        let y = forward(x, wt, Some(b), p).unwrap();
        let y0 = naive_forward(x, wt, Some(b), p).unwrap();
        assert!(y.max_abs_diff(&y0).unwrap() < tol, "forward {p:?} {:?}", x.shape());
        let dy = random(y.shape(), seed);
        let (dx, dw, db) = backward(x, wt, Some(b), &y, &dy, p, [true, true, true]).unwrap();
        let [dx0, dw0, db0] = naive_backward(x, wt, &y, &dy, p).unwrap();
        for (name, got, want) in [("dx", dx, dx0), ("dw", dw, dw0), ("db", db, db0)] {
            assert!(got.unwrap().max_abs_diff(&want).unwrap() < tol, "{name} {p:?} {:?}", x.shape());
        }
    }

    /// The fast kernels against the oracle across dilation {1, 2, 5}, kernel {1, 3}, odd and
    /// non-square sizes, batch 1 and > 1, with and without padding (zero and reflection) and
    /// ReLU: forward, input, weight and bias gradients.
    #[test]
    fn fast_kernels_match_the_direct_loop_oracle() {
        let mut tested = 0;
        for &kernel in &[1usize, 3] {
            for &dilation in &[1usize, 2, 3, 5] {
                for &(h, w) in &[(11usize, 11usize), (13, 17), (12, 15)] {
                    for &(n, cin, cout) in &[(1usize, 1usize, 1usize), (3, 4, 5)] {
                        for (pad, pad_mode, relu) in
                            [(0, PadMode::Zero, false), (dilation, PadMode::Reflect, true), (1, PadMode::Zero, true)]
                        {
                            let p = Conv2dParams { pad, pad_mode, relu, ..Conv2dParams::plain(kernel, dilation) };
                            if p.out_len(h).is_none() || p.out_len(w).is_none() {
                                continue;
                            }
                            let seed = (kernel * 1000 + dilation * 100 + h + w + n + pad) as u64;
                            let x = random(&[n, cin, h, w], seed);
                            let wt = random(&[cout, cin, kernel, kernel], seed + 1);
                            let b = random(&[cout], seed + 3);
                            assert_matches_oracle(&x, &wt, &b, p, seed + 2, 1e-12);
                            tested += 1;
                        }
                    }
                }
            }
        }
        assert!(tested >= 90, "the sweep resulted in only {tested} configurations");
    }

    /// The Winograd path (3×3 on wide inputs) against the oracle: output sizes that are and
    /// are not multiples of `m·d`, inputs spanning several blocks of tile rows, both algorithms,
    /// the network's dilations and one (3) whose layout copies take the general path; and a wide
    /// 5×5 kernel, which takes im2col.
    #[test]
    fn winograd_path_matches_the_oracle() {
        let mut tested = 0;
        for (winograd, tol) in [(WinogradTile::F2x2, 1e-11), (WinogradTile::F4x4, 1e-10)] {
            for &dilation in &[1usize, 2, 3, 5] {
                for &(h, w, n) in &[(11usize, 13usize, 2usize), (37, 30, 1)] {
                    for (pad, pad_mode, relu) in
                        [(0, PadMode::Zero, false), (dilation, PadMode::Reflect, true), (1, PadMode::Zero, true)]
                    {
                        let p = Conv2dParams { kernel: 3, dilation, pad, pad_mode, relu, winograd };
                        if p.out_len(h).is_none() || p.out_len(w).is_none() {
                            continue;
                        }
                        let (cin, cout) = (WINOGRAD_MIN_CIN + 1, 5);
                        let seed = (dilation * 100 + h + pad) as u64;
                        let x = random(&[n, cin, h, w], seed);
                        let wt = random(&[cout, cin, 3, 3], seed + 1);
                        let b = random(&[cout], seed + 3);
                        assert!(p.check(&x, &wt, Some(&b)).unwrap().winograd());
                        assert_matches_oracle(&x, &wt, &b, p, seed + 2, tol);
                        tested += 1;
                    }
                }
            }
        }
        assert!(tested >= 30, "only {tested} configurations");
        let p = Conv2dParams { pad: 4, pad_mode: PadMode::Reflect, relu: true, ..Conv2dParams::plain(5, 2) };
        let (x, wt, b) = (random(&[2, 17, 12, 9], 1), random(&[3, 17, 5, 5], 2), random(&[3], 3));
        assert!(!p.check(&x, &wt, Some(&b)).unwrap().winograd());
        assert_matches_oracle(&x, &wt, &b, p, 4, 1e-11);
    }

    /// Outputs and input gradients come from recycled buffers ([`crate::recycle`]): with the
    /// pool holding NaN buffers of exactly their lengths, every path gives the bits it gives
    /// with fresh zeros, and the paths that take a recycled buffer do take the poisoned one.
    #[test]
    fn recycled_buffers_never_reach_the_results() {
        let conv3 = |dilation, pad, pad_mode, winograd| Conv2dParams {
            kernel: 3,
            dilation,
            pad,
            pad_mode,
            relu: true,
            winograd,
        };
        let cases = [
            (conv3(2, 2, PadMode::Reflect, WinogradTile::F4x4), WINOGRAD_MIN_CIN + 1, true),
            (conv3(5, 5, PadMode::Reflect, WinogradTile::F4x4), WINOGRAD_MIN_CIN, true),
            (conv3(1, 1, PadMode::Zero, WinogradTile::F2x2), WINOGRAD_MIN_CIN, true),
            (Conv2dParams { relu: true, ..Conv2dParams::plain(1, 1) }, 12, true),
            (conv3(1, 1, PadMode::Reflect, WinogradTile::F4x4), 5, false),
        ];
        for (p, cin, recycled_dx) in cases {
            let x = random(&[2, cin, 41, 40], cin as u64).cast::<f32>();
            let (w, b) = (random(&[9, cin, p.kernel, p.kernel], 2).cast::<f32>(), random(&[9], 3).cast::<f32>());
            let dy = random(&[2, 9, 41, 40], 4).cast::<f32>();
            let run = || {
                let y = forward(&x, &w, Some(&b), p).unwrap();
                let (dx, dw, db) = backward(&x, &w, Some(&b), &y, &dy, p, [true, true, true]).unwrap();
                [y, dx.unwrap(), dw.unwrap(), db.unwrap()]
            };
            let bits = |t: &[Tensor<f32>; 4]| {
                t.iter().map(|t| t.data().iter().map(|v| v.to_bits()).collect()).collect::<Vec<Vec<u32>>>()
            };
            let fresh = bits(&run());
            crate::recycle::tests::with_pool(1 << 30, || {
                let at = crate::recycle::tests::poison(&[dy.len(), x.len()]);
                let got = run();
                assert!(bits(&got) == fresh, "{p:?}: a recycled value reached the results");
                assert_eq!(got[0].data().as_ptr(), at[0], "the output took the poisoned buffer {p:?}");
                assert_eq!(got[1].data().as_ptr() == at[1], recycled_dx, "{p:?}");
            });
        }
    }

    #[test]
    fn the_paper_layers_take_the_intended_paths() {
        let p = |d: usize| Conv2dParams { pad: d, pad_mode: PadMode::Reflect, relu: true, ..Conv2dParams::plain(3, d) };
        // The 5-channel first layer: im2col, over several row tiles of an 80 × 80 sample.
        let (x, w) = (Tensor::<f32>::zeros(&[1, 5, 80, 80]), Tensor::<f32>::zeros(&[64, 5, 3, 3]));
        let g = p(1).check(&x, &w, None).unwrap();
        assert!(!g.winograd() && g.tile_rows() < 80 && g.tile_rows() >= 4, "{}", g.tile_rows());
        // The 64-channel dilated layers: Winograd.
        let (x, w) = (Tensor::<f32>::zeros(&[1, 64, 80, 80]), Tensor::<f32>::zeros(&[64, 64, 3, 3]));
        for d in [1, 2, 5] {
            let g = p(d).check(&x, &w, None).unwrap();
            assert!(g.winograd() && (g.ho, g.wo) == (80, 80));
        }
    }

    #[test]
    fn single_precision_matches_double() {
        let p = Conv2dParams { pad: 2, pad_mode: PadMode::Reflect, relu: true, ..Conv2dParams::plain(3, 2) };
        let x = random(&[2, 3, 9, 10], 5);
        let w = random(&[4, 3, 3, 3], 6);
        let y64 = forward(&x, &w, None, p).unwrap();
        let y32 = forward(&x.cast::<f32>(), &w.cast::<f32>(), None, p).unwrap();
        assert!(y32.cast::<f64>().max_abs_diff(&y64).unwrap() < 1e-5);
    }

    #[test]
    fn shape_errors_name_the_op_and_shapes() {
        let x = Tensor::<f32>::zeros(&[1, 2, 8, 8]);
        let w = Tensor::<f32>::zeros(&[4, 2, 3, 3]);
        let err = forward(&x, &w, None, Conv2dParams::plain(3, 5)).unwrap_err().to_string();
        assert!(err.contains("conv2d") && err.contains("[1, 2, 8, 8]"), "{err}");
        let w_bad = Tensor::<f32>::zeros(&[4, 3, 3, 3]);
        assert!(forward(&x, &w_bad, None, Conv2dParams::plain(3, 1))
            .unwrap_err()
            .to_string()
            .contains("weight must be"));
        let reflect = Conv2dParams { pad: 8, pad_mode: PadMode::Reflect, ..Conv2dParams::plain(3, 1) };
        assert!(forward(&x, &w, None, reflect).unwrap_err().to_string().contains("reflection padding"));
        let b = Tensor::<f32>::zeros(&[3]);
        assert!(forward(&x, &w, Some(&b), Conv2dParams::plain(3, 1)).unwrap_err().to_string().contains("bias"));
    }
}
