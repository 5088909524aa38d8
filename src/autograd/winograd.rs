//! Winograd's minimal filtering F(m×m, 3×3) for the wide dilated 3×3 convolutions of stage one
//! (Lavin & Gray, "Fast algorithms for convolutional neural networks", CVPR 2016), with tiles of
//! m = 2 ([`WinogradTile::F2x2`]) or m = 4 (the default, [`WinogradTile::F4x4`]) outputs a side.
//!
//! An m×m block of outputs `y[oy + d·a, ox + d·b]` (a, b < m) of a 3×3 convolution with
//! dilation `d` reads the n×n input patch `X[i][j] = pad(x)[oy + d·i, ox + d·j]` (n = m + 2) and
//! equals `Aᵀ [(G w Gᵀ) ⊙ (Bᵀ X B)] A`: n² multiplications per input channel instead of 9m².
//! Summed over input channels, the n² elementwise products become n² GEMMs
//! `M_ξ (Cout × T) = U_ξ (Cout × Cin) · V_ξ (Cin × T)` over `T` tiles, with `U = G w Gᵀ` and
//! `V = Bᵀ X B` — 2.25× (m = 2) or 4× (m = 4) fewer multiply-adds than the direct convolution.
//! The transforms are exact identities; in floating point the result differs from the direct sum
//! by rounding only, as the kernel tests against the direct-loop oracle check. F(4×4, 3×3)'s
//! transforms have larger coefficients (its points are 0, ±1, ±2 and ∞), so its rounding error
//! is larger: on the authors' golden example, in single precision, the reward is off by 6.5e-7
//! against 3.6e-7 with F(2×2, 3×3) (`tests/reference_fidelity.rs`).
//!
//! The backward pass is the exact adjoint of these linear maps: `dM = A dY Aᵀ`,
//! `dU_ξ = Σ_tiles dM_ξ V_ξᵀ`, `dw = Gᵀ dU G`, `dV_ξ = U_ξᵀ dM_ξ`, and `B dV Bᵀ` added into the
//! overlapping input patches.
//!
//! **Layout.** Tile origins are the coordinates in the first `d` of their run of `m·d`
//! (`oy mod m·d < d`). Each axis of the padded input, and of the output, is stored *split* into
//! `m` parts: coordinate `m·d·k + d·s + ρ` (ρ < d, s < m) at `s·part + d·k + ρ`. Then element
//! `(i, j)` of the patches of one row of tiles is one contiguous run, and every transform is a
//! vectorisable loop over such runs. Outputs are rounded up to a multiple of `m·d`, reading zeros
//! past the padded input; the extra outputs are dropped. Tiles are processed a few tile rows at a
//! time, so that the transformed blocks stay in cache.

use super::conv::Geometry;
use super::pad;
use crate::gemm::{gemm, Trans};
use crate::simd::simd_dispatch;
use crate::tensor::{Float, Tensor};
use serde::{Deserialize, Serialize};

/// Which Winograd algorithm the wide 3×3 layers use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WinogradTile {
    /// F(2×2, 3×3): 16 GEMMs, 2.25× fewer multiply-adds than the direct sum (the default
    /// until issue 13).
    F2x2,
    /// F(4×4, 3×3): 36 GEMMs, 4× fewer multiply-adds, a larger rounding error (the default:
    /// the shorter training step in the AMD EPYC's A/B runs, issue 13).
    #[default]
    F4x4,
}

/// Tiles per block of GEMMs (rounded to whole tile rows).
const BLOCK_TILES: usize = 128;

/// `W` values of one transform entry, processed as one vector.
type Lane<T, const W: usize> = [T; W];

/// A 1-d transform of the algorithm, from `COLS` values to `ROWS` values (at most `N`; the
/// unused entries of the arrays are ignored and left zero).
trait Transform<const N: usize> {
    const ROWS: usize;
    const COLS: usize;

    fn one<T: Float, const W: usize>(x: &[Lane<T, W>; N]) -> [Lane<T, W>; N];
}

/// One of the algorithms: `M` outputs a tile side from patches of `N = M + 2`, and its six
/// transforms (each the adjoint of its partner).
trait Scheme<const N: usize> {
    const M: usize;
    type Bt: Transform<N>;
    type B: Transform<N>;
    type G: Transform<N>;
    type Gt: Transform<N>;
    type At: Transform<N>;
    type A: Transform<N>;
}

#[inline(always)]
fn lanes<T: Float, const W: usize>(a: Lane<T, W>, b: Lane<T, W>, f: impl Fn(T, T) -> T) -> Lane<T, W> {
    let mut o = a;
    for l in 0..W {
        o[l] = f(a[l], b[l]);
    }
    o
}
#[inline(always)]
fn add<T: Float, const W: usize>(a: Lane<T, W>, b: Lane<T, W>) -> Lane<T, W> {
    lanes(a, b, |x, y| x + y)
}
#[inline(always)]
fn sub<T: Float, const W: usize>(a: Lane<T, W>, b: Lane<T, W>) -> Lane<T, W> {
    lanes(a, b, |x, y| x - y)
}
#[inline(always)]
fn half<T: Float, const W: usize>(a: Lane<T, W>) -> Lane<T, W> {
    scale(a, 0.5)
}
#[inline(always)]
fn scale<T: Float, const W: usize>(a: Lane<T, W>, c: f64) -> Lane<T, W> {
    let c = T::from_f64(c);
    lanes(a, a, |x, _| c * x)
}
#[inline(always)]
fn neg<T: Float, const W: usize>(a: Lane<T, W>) -> Lane<T, W> {
    lanes(a, a, |x, _| -x)
}

/// F(2×2, 3×3).
struct F2;
impl Scheme<4> for F2 {
    const M: usize = 2;
    type Bt = Bt2;
    type B = B2;
    type G = G2;
    type Gt = Gt2;
    type At = At2;
    type A = A2;
}

/// `Bᵀ = [1 0 −1 0; 0 1 1 0; 0 −1 1 0; 0 1 0 −1]`: input patch → transformed patch.
struct Bt2;
impl Transform<4> for Bt2 {
    const ROWS: usize = 4;
    const COLS: usize = 4;
    #[inline(always)]
    fn one<T: Float, const W: usize>(x: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        [sub(x[0], x[2]), add(x[1], x[2]), sub(x[2], x[1]), sub(x[1], x[3])]
    }
}

/// `B`, the adjoint of [`Bt2`]: transformed-patch gradient → input-patch gradient.
struct B2;
impl Transform<4> for B2 {
    const ROWS: usize = 4;
    const COLS: usize = 4;
    #[inline(always)]
    fn one<T: Float, const W: usize>(v: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        [v[0], add(sub(v[1], v[2]), v[3]), add(sub(v[1], v[0]), v[2]), neg(v[3])]
    }
}

/// `G = [1 0 0; ½ ½ ½; ½ −½ ½; 0 0 1]`: 3×3 filter → transformed filter.
struct G2;
impl Transform<4> for G2 {
    const ROWS: usize = 4;
    const COLS: usize = 3;
    #[inline(always)]
    fn one<T: Float, const W: usize>(g: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        let s = add(g[0], g[2]);
        [g[0], half(add(s, g[1])), half(sub(s, g[1])), g[2]]
    }
}

/// `Gᵀ`, the adjoint of [`G2`]: transformed-filter gradient → filter gradient.
struct Gt2;
impl Transform<4> for Gt2 {
    const ROWS: usize = 3;
    const COLS: usize = 4;
    #[inline(always)]
    fn one<T: Float, const W: usize>(u: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        let s = half(add(u[1], u[2]));
        [add(u[0], s), half(sub(u[1], u[2])), add(s, u[3]), [T::ZERO; W]]
    }
}

/// `Aᵀ = [1 1 1 0; 0 1 −1 −1]`: transformed product → 2×2 outputs.
struct At2;
impl Transform<4> for At2 {
    const ROWS: usize = 2;
    const COLS: usize = 4;
    #[inline(always)]
    fn one<T: Float, const W: usize>(m: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        let z = [T::ZERO; W];
        [add(add(m[0], m[1]), m[2]), sub(sub(m[1], m[2]), m[3]), z, z]
    }
}

/// `A`, the adjoint of [`At2`]: output gradient → transformed-product gradient.
struct A2;
impl Transform<4> for A2 {
    const ROWS: usize = 4;
    const COLS: usize = 2;
    #[inline(always)]
    fn one<T: Float, const W: usize>(g: &[Lane<T, W>; 4]) -> [Lane<T, W>; 4] {
        [g[0], add(g[0], g[1]), sub(g[0], g[1]), neg(g[1])]
    }
}

/// F(4×4, 3×3), at the points 0, 1, −1, 2, −2 and ∞ (Lavin & Gray's matrices).
struct F4;
impl Scheme<6> for F4 {
    const M: usize = 4;
    type Bt = Bt4;
    type B = B4;
    type G = G4;
    type Gt = Gt4;
    type At = At4;
    type A = A4;
}

/// `Bᵀ = [4 0 −5 0 1 0; 0 −4 −4 1 1 0; 0 4 −4 −1 1 0; 0 −2 −1 2 1 0; 0 2 −1 −2 1 0;
/// 0 4 0 −5 0 1]`: input patch → transformed patch.
struct Bt4;
impl Transform<6> for Bt4 {
    const ROWS: usize = 6;
    const COLS: usize = 6;
    #[inline(always)]
    fn one<T: Float, const W: usize>(x: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let (a, b) = (sub(x[4], scale(x[2], 4.0)), sub(x[3], scale(x[1], 4.0)));
        let (c, e) = (sub(x[4], x[2]), scale(sub(x[3], x[1]), 2.0));
        [
            add(sub(scale(x[0], 4.0), scale(x[2], 5.0)), x[4]),
            add(a, b),
            sub(a, b),
            add(c, e),
            sub(c, e),
            add(sub(scale(x[1], 4.0), scale(x[3], 5.0)), x[5]),
        ]
    }
}

/// `B`, the adjoint of [`Bt4`]: transformed-patch gradient → input-patch gradient.
struct B4;
impl Transform<6> for B4 {
    const ROWS: usize = 6;
    const COLS: usize = 6;
    #[inline(always)]
    fn one<T: Float, const W: usize>(v: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let (p, q) = (add(v[1], v[2]), sub(v[2], v[1]));
        let (r, t) = (add(v[3], v[4]), sub(v[4], v[3]));
        [
            scale(v[0], 4.0),
            add(add(scale(q, 4.0), scale(t, 2.0)), scale(v[5], 4.0)),
            sub(sub(neg(scale(v[0], 5.0)), scale(p, 4.0)), r),
            sub(sub(neg(q), scale(t, 2.0)), scale(v[5], 5.0)),
            add(add(v[0], p), r),
            v[5],
        ]
    }
}

/// `G = [¼ 0 0; −⅙ −⅙ −⅙; −⅙ ⅙ −⅙; 1/24 1/12 ⅙; 1/24 −1/12 ⅙; 0 0 1]`: 3×3 filter →
/// transformed filter.
struct G4;
impl Transform<6> for G4 {
    const ROWS: usize = 6;
    const COLS: usize = 3;
    #[inline(always)]
    fn one<T: Float, const W: usize>(g: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let s = add(g[0], g[2]);
        let w = add(scale(g[0], 0.25), g[2]);
        [
            scale(g[0], 0.25),
            scale(add(s, g[1]), -1.0 / 6.0),
            scale(sub(s, g[1]), -1.0 / 6.0),
            scale(add(w, half(g[1])), 1.0 / 6.0),
            scale(sub(w, half(g[1])), 1.0 / 6.0),
            g[2],
        ]
    }
}

/// `Gᵀ`, the adjoint of [`G4`]: transformed-filter gradient → filter gradient.
struct Gt4;
impl Transform<6> for Gt4 {
    const ROWS: usize = 3;
    const COLS: usize = 6;
    #[inline(always)]
    fn one<T: Float, const W: usize>(u: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let (p, q) = (add(u[1], u[2]), add(u[3], u[4]));
        let z = [T::ZERO; W];
        [
            add(sub(scale(u[0], 0.25), scale(p, 1.0 / 6.0)), scale(q, 1.0 / 24.0)),
            add(scale(sub(u[2], u[1]), 1.0 / 6.0), scale(sub(u[3], u[4]), 1.0 / 12.0)),
            add(scale(sub(q, p), 1.0 / 6.0), u[5]),
            z,
            z,
            z,
        ]
    }
}

/// `Aᵀ = [1 1 1 1 1 0; 0 1 −1 2 −2 0; 0 1 1 4 4 0; 0 1 −1 8 −8 1]`: transformed product →
/// 4×4 outputs.
struct At4;
impl Transform<6> for At4 {
    const ROWS: usize = 4;
    const COLS: usize = 6;
    #[inline(always)]
    fn one<T: Float, const W: usize>(m: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let (p, q) = (add(m[1], m[2]), sub(m[1], m[2]));
        let (r, t) = (add(m[3], m[4]), sub(m[3], m[4]));
        let z = [T::ZERO; W];
        [add(add(m[0], p), r), add(q, scale(t, 2.0)), add(p, scale(r, 4.0)), add(add(q, scale(t, 8.0)), m[5]), z, z]
    }
}

/// `A`, the adjoint of [`At4`]: output gradient → transformed-product gradient.
struct A4;
impl Transform<6> for A4 {
    const ROWS: usize = 6;
    const COLS: usize = 4;
    #[inline(always)]
    fn one<T: Float, const W: usize>(g: &[Lane<T, W>; 6]) -> [Lane<T, W>; 6] {
        let (e, o) = (add(g[0], g[2]), add(g[1], g[3]));
        let (e4, o8) = (add(g[0], scale(g[2], 4.0)), add(scale(g[1], 2.0), scale(g[3], 8.0)));
        [g[0], add(e, o), sub(e, o), add(e4, o8), sub(e4, o8), g[3]]
    }
}

/// The 2-d transform `M X Mᵀ` of a `COLS × COLS` block into a `ROWS × ROWS` block, on `W` values
/// from offset `c` of each run: reads `x[xoff[i][j] + c..]`, writes (or, if `ADD`, adds to)
/// `out[ooff[a][b] + c..]`. Rows are transformed as they are loaded and columns stored as they
/// are transformed, so only one block of intermediate values is held. Stores go in order, so
/// runs of `out` may overlap.
#[inline(always)]
fn chunk<Tr: Transform<N>, T: Float, const ADD: bool, const W: usize, const N: usize>(
    x: &[T],
    xoff: &[[usize; N]; N],
    out: &mut [T],
    ooff: &[[usize; N]; N],
    c: usize,
) {
    let zero = [T::ZERO; W];
    let mut rows = [[zero; N]; N];
    for i in 0..Tr::COLS {
        let mut xin = [zero; N];
        for j in 0..Tr::COLS {
            let at = xoff[i][j] + c;
            xin[j] = x[at..at + W].try_into().expect("W values");
        }
        rows[i] = Tr::one(&xin);
    }
    for b in 0..Tr::ROWS {
        let col = Tr::one(&std::array::from_fn(|i| rows[i][b]));
        for a in 0..Tr::ROWS {
            let at = ooff[a][b] + c;
            let o: &mut Lane<T, W> = (&mut out[at..at + W]).try_into().expect("W values");
            if ADD {
                for l in 0..W {
                    o[l] += col[a][l];
                }
            } else {
                *o = col[a];
            }
        }
    }
}

simd_dispatch! {
    /// The 2-d transform (see [`chunk`]) elementwise over `runs` groups of runs of `n` values (see [`chunk`]),
    /// 16 (for n ≤ 4), 8, 4 or 1 at a time; group `k` reads at `xoff(k)` and writes at `ooff(k)`.
    fn transform[
        Tr: Transform<N>,
        T: Float,
        const ADD: bool,
        const N: usize,
        X: Fn(usize) -> [[usize; N]; N],
        O: Fn(usize) -> [[usize; N]; N]
    ][Tr, T, ADD, N, X, O](x: &[T], xoff: X, out: &mut [T], ooff: O, runs: usize, n: usize) -> () {
        for k in 0..runs {
            let (xo, oo) = (xoff(k), ooff(k));
            let mut c = 0;
            // 16 values at a time only for the small patches: n² vectors of 16 would not stay
            // near the registers.
            while N <= 4 && n - c >= 16 {
                chunk::<Tr, T, ADD, 16, N>(x, &xo, out, &oo, c);
                c += 16;
            }
            while n - c >= 8 {
                chunk::<Tr, T, ADD, 8, N>(x, &xo, out, &oo, c);
                c += 8;
            }
            if n - c >= 4 {
                chunk::<Tr, T, ADD, 4, N>(x, &xo, out, &oo, c);
                c += 4;
            }
            for c in c..n {
                chunk::<Tr, T, ADD, 1, N>(x, &xo, out, &oo, c);
            }
        }
    }
}

/// The offsets `f(i, j)` for `i, j < N`.
#[inline(always)]
fn offsets<const N: usize>(f: impl Fn(usize, usize) -> usize) -> [[usize; N]; N] {
    std::array::from_fn(|i| std::array::from_fn(|j| f(i, j)))
}

/// One axis (rows or columns) of the tiling.
#[derive(Clone, Copy, Debug)]
struct Axis {
    d: usize,
    /// Outputs per tile side.
    m: usize,
    /// Tiles along the axis (`d` per run of `m·d` outputs).
    tiles: usize,
    /// The length of each of the `m` parts of the split padded input axis.
    part: usize,
}

/// Position of `p = m·d·k + d·s + ρ` (ρ < d, s < m) on an axis split into `m` parts of length
/// `part`.
#[inline(always)]
fn split(p: usize, d: usize, m: usize, part: usize) -> usize {
    let (k, r) = (p / (m * d), p % (m * d));
    (r / d) * part + k * d + r % d
}

/// Copies a row between its natural order and its split order into `m` parts of length `part`
/// (`split[split(p)] = row[p]` for every `p < row.len()` if `TO_SPLIT`, the reverse otherwise):
/// with `m` and `d` constants for the tiles and dilations the network uses, so that every part
/// is filled from constant strides and no position needs a division (one value at a time,
/// with divisions, otherwise).
fn resplit<T: Copy, const TO_SPLIT: bool>(row: &mut [T], d: usize, m: usize, part: usize, split_row: &mut [T]) {
    match (m, d) {
        (2, 1) => resplit_md::<T, TO_SPLIT, 2, 1>(row, part, split_row),
        (2, 2) => resplit_md::<T, TO_SPLIT, 2, 2>(row, part, split_row),
        (2, 5) => resplit_md::<T, TO_SPLIT, 2, 5>(row, part, split_row),
        (4, 1) => resplit_md::<T, TO_SPLIT, 4, 1>(row, part, split_row),
        (4, 2) => resplit_md::<T, TO_SPLIT, 4, 2>(row, part, split_row),
        (4, 5) => resplit_md::<T, TO_SPLIT, 4, 5>(row, part, split_row),
        _ => (0..row.len()).for_each(|p| resplit_one::<T, TO_SPLIT>(row, p, d, m, part, split_row)),
    }
}

/// [`resplit`] of the value at `p`.
#[inline(always)]
fn resplit_one<T: Copy, const TO_SPLIT: bool>(row: &mut [T], p: usize, d: usize, m: usize, part: usize, sr: &mut [T]) {
    if TO_SPLIT {
        sr[split(p, d, m, part)] = row[p];
    } else {
        row[p] = sr[split(p, d, m, part)];
    }
}

simd_dispatch! {
    /// [`resplit`] with `m = M` and `d = D`: each part in turn, from every `M·D`-th run of `D`.
    fn resplit_md[T: Copy, const TO_SPLIT: bool, const M: usize, const D: usize][T, TO_SPLIT, M, D](
        row: &mut [T],
        part: usize,
        sr: &mut [T]
    ) -> () {
        let full = row.len() / (M * D);
        for s in 0..M {
            for (k, at) in sr[s * part..][..full * D].chunks_exact_mut(D).enumerate() {
                let r = &mut row[k * M * D + s * D..][..D];
                if TO_SPLIT {
                    at.copy_from_slice(r);
                } else {
                    r.copy_from_slice(at);
                }
            }
        }
        for p in M * D * full..row.len() {
            resplit_one::<T, TO_SPLIT>(row, p, D, M, part, sr);
        }
    }
}

impl Axis {
    fn new(out_len: usize, d: usize, m: usize) -> Self {
        let runs = out_len.div_ceil(m * d);
        Axis { d, m, tiles: runs * d, part: (runs + 1) * d }
    }

    /// Offset of patch element `i` of tile `t` on the split padded input axis, for patches of
    /// `N = m + 2` (a constant, so that the divisions below are shifts or multiplications).
    #[inline(always)]
    fn patch<const N: usize>(&self, t: usize, i: usize) -> usize {
        let m = N - 2;
        (i % m) * self.part + (i / m) * self.d + t
    }

    /// Offset of output element `a` of tile `t` on the split output axis.
    fn out(&self, t: usize, a: usize) -> usize {
        a * self.tiles + t
    }
}

/// The tiling of one convolution and its transformed weights `U` (`[n²][Cout][Cin]`).
pub(super) struct Plan<T> {
    g: Geometry,
    y: Axis,
    x: Axis,
    u: Vec<T>,
    /// `(split row, source row, first)` of every padded input row that has a source; `first`
    /// marks the first padded row of each source row.
    in_rows: Vec<(usize, usize, bool)>,
    /// `(padded column, source column)` of the padding columns that have a source (the
    /// interior column `p` has source `p − pad`).
    edge_cols: Vec<(usize, usize)>,
    /// Split row of every output row.
    out_rows: Vec<usize>,
}

/// One worker's buffers, reused from sample to sample. Every buffer is either overwritten
/// before it is read or, where stated, cleared for each sample.
pub(super) struct Scratch<T> {
    /// The split padded input; its cells past the padded input stay zero.
    q: Vec<T>,
    /// The split output, or the split masked output gradient (zero on the dropped outputs).
    o: Vec<T>,
    /// `V` or `dV` of one block.
    v: Vec<T>,
    /// `M` or `dM` of one block.
    m: Vec<T>,
    /// `dU` and the split input gradient, cleared for each sample.
    du: Vec<T>,
    dq: Vec<T>,
    /// One padded input row or output row in natural order.
    row: Vec<T>,
}

impl<T: Float> Plan<T> {
    /// The plan for `g` (a 3×3 kernel) with weights `w: [Cout, Cin, 3, 3]`, tiled as `g.p.winograd`.
    pub(super) fn new(g: &Geometry, w: &Tensor<T>) -> Self {
        match g.p.winograd {
            WinogradTile::F2x2 => Self::new_with::<F2, 4>(g, w),
            WinogradTile::F4x4 => Self::new_with::<F4, 6>(g, w),
        }
    }

    fn new_with<S: Scheme<N>, const N: usize>(g: &Geometry, w: &Tensor<T>) -> Self {
        let d = g.p.dilation;
        let (cin, cout) = (g.cin, g.cout);
        let (y, x) = (Axis::new(g.ho, d, S::M), Axis::new(g.wo, d, S::M));
        let mut u = vec![T::ZERO; N * N * cout * cin];
        transform::<S::G, T, false, N, _, _>(
            w.data(),
            |k| offsets(|i, j| k * 9 + i * 3 + j),
            &mut u,
            |k| offsets(|a, b| (a * N + b) * cout * cin + k),
            cout * cin,
            1,
        );
        let mut seen = vec![false; g.h];
        let in_rows = (0..g.h + 2 * g.p.pad)
            .filter_map(|p| pad::source(p, g.p.pad, g.h, g.p.pad_mode).map(|s| (split(p, d, S::M, y.part), s)))
            .map(|(ry, sy)| (ry, sy, !std::mem::replace(&mut seen[sy], true)))
            .collect();
        Plan {
            g: *g,
            y,
            x,
            u,
            in_rows,
            edge_cols: (0..g.w + 2 * g.p.pad)
                .filter(|p| !(g.p.pad..g.p.pad + g.w).contains(p))
                .filter_map(|p| pad::source(p, g.p.pad, g.w, g.p.pad_mode).map(|s| (p, s)))
                .collect(),
            out_rows: (0..g.ho).map(|o| split(o, d, S::M, y.tiles)).collect(),
        }
    }

    /// Patch side n.
    fn n(&self) -> usize {
        self.y.m + 2
    }

    /// Split padded input plane sizes `(rows, columns)`.
    fn input_dims(&self) -> (usize, usize) {
        (self.y.m * self.y.part, self.x.m * self.x.part)
    }

    /// Split output plane sizes `(rows, columns)`.
    fn output_dims(&self) -> (usize, usize) {
        (self.y.m * self.y.tiles, self.x.m * self.x.tiles)
    }

    /// Tile rows per block.
    fn block_rows(&self) -> usize {
        (BLOCK_TILES / self.x.tiles).clamp(1, self.y.tiles)
    }

    /// Fresh buffers for one worker.
    pub(super) fn scratch(&self) -> Scratch<T> {
        let (g, nt, nn) = (&self.g, self.block_rows() * self.x.tiles, self.n() * self.n());
        let ((ir, ic), (or, oc)) = (self.input_dims(), self.output_dims());
        Scratch {
            q: vec![T::ZERO; g.cin * ir * ic],
            o: vec![T::ZERO; g.cout * or * oc],
            v: vec![T::ZERO; nn * g.cin * nt],
            m: vec![T::ZERO; nn * g.cout * nt],
            du: Vec::new(),
            dq: Vec::new(),
            row: vec![T::ZERO; (g.w + 2 * g.p.pad).max(g.wo)],
        }
    }

    /// Splits one sample's padded input into `q`; `padded` holds one padded row.
    fn split_input(&self, xs: &[T], q: &mut [T], padded: &mut [T]) {
        let g = &self.g;
        let (rows, cols) = self.input_dims();
        let (pad, padded) = (g.p.pad, &mut padded[..g.w + 2 * g.p.pad]);
        // Padding columns without a source stay zero: only the others are written below.
        padded.fill(T::ZERO);
        for ci in 0..g.cin {
            let src = &xs[ci * g.h * g.w..(ci + 1) * g.h * g.w];
            for &(ry, sy, _) in &self.in_rows {
                let row = &src[sy * g.w..(sy + 1) * g.w];
                padded[pad..pad + g.w].copy_from_slice(row);
                self.edge_cols.iter().for_each(|&(p, sx)| padded[p] = row[sx]);
                let dst = &mut q[(ci * rows + ry) * cols..][..cols];
                resplit::<T, true>(padded, self.x.d, self.x.m, self.x.part, dst);
            }
        }
    }

    /// Sums the gradient of the split padded input into one sample's input gradient `dx`, each
    /// cell's terms in the order of their padded rows and columns; `padded` holds one padded
    /// row. `dx` may hold anything: each row is cleared before its first term.
    fn fold_input(&self, dq: &mut [T], dx: &mut [T], padded: &mut [T]) {
        let g = &self.g;
        let (rows, cols) = self.input_dims();
        let (pad, padded) = (g.p.pad, &mut padded[..g.w + 2 * g.p.pad]);
        let (left, right) = self.edge_cols.split_at(self.edge_cols.partition_point(|&(p, _)| p < pad));
        for ci in 0..g.cin {
            let plane = &mut dx[ci * g.h * g.w..(ci + 1) * g.h * g.w];
            for &(ry, sy, first) in &self.in_rows {
                let src = &mut dq[(ci * rows + ry) * cols..][..cols];
                resplit::<T, false>(padded, self.x.d, self.x.m, self.x.part, src);
                let row = &mut plane[sy * g.w..(sy + 1) * g.w];
                if first {
                    row.fill(T::ZERO);
                }
                left.iter().for_each(|&(p, sx)| row[sx] += padded[p]);
                super::conv::add(row, &padded[pad..pad + g.w]);
                right.iter().for_each(|&(p, sx)| row[sx] += padded[p]);
            }
        }
    }

    /// Offsets of patch element `(i, j)` of tile `(r, 0)` in channel `c` of a split input.
    fn patch_at<const N: usize>(&self, c: usize, r: usize) -> [[usize; N]; N] {
        let (rows, cols) = self.input_dims();
        offsets(|i, j| (c * rows + self.y.patch::<N>(r, i)) * cols + self.x.patch::<N>(0, j))
    }

    /// Offsets of output element `(a, b)` of tile `(r, 0)` in channel `c` of a split output.
    fn out_at<const N: usize>(&self, c: usize, r: usize) -> [[usize; N]; N] {
        let (rows, cols) = self.output_dims();
        offsets(|a, b| (c * rows + self.y.out(r, a)) * cols + self.x.out(0, b))
    }

    /// Offsets of entry `ξ = (a, b)` of tile `(r, 0)` in channel `c` of a block of `nt` tiles
    /// laid out `[n²][channels][nt]`.
    fn block_at<const N: usize>(&self, channels: usize, c: usize, r: usize, nt: usize) -> [[usize; N]; N] {
        offsets(|a, b| ((a * N + b) * channels + c) * nt + r * self.x.tiles)
    }

    /// `V = Bᵀ X B` for tile rows `r0 .. r0 + nr` into `v` (`[n²][Cin][nr · tiles_x]`).
    fn transform_input<S: Scheme<N>, const N: usize>(&self, q: &[T], r0: usize, nr: usize, v: &mut [T]) {
        let (cin, nt) = (self.g.cin, nr * self.x.tiles);
        let xoff = |k: usize| self.patch_at(k / nr, r0 + k % nr);
        let ooff = |k: usize| self.block_at(cin, k / nr, k % nr, nt);
        transform::<S::Bt, T, false, N, _, _>(q, xoff, v, ooff, cin * nr, self.x.tiles);
    }

    /// One sample's forward pass: `y = act(conv(x) + b)`.
    pub(super) fn forward(&self, s: &mut Scratch<T>, xs: &[T], bias: Option<&Tensor<T>>, y: &mut [T]) {
        match self.g.p.winograd {
            WinogradTile::F2x2 => self.forward_with::<F2, 4>(s, xs, bias, y),
            WinogradTile::F4x4 => self.forward_with::<F4, 6>(s, xs, bias, y),
        }
    }

    fn forward_with<S: Scheme<N>, const N: usize>(
        &self,
        s: &mut Scratch<T>,
        xs: &[T],
        bias: Option<&Tensor<T>>,
        y: &mut [T],
    ) {
        let g = &self.g;
        let (cin, cout, tx, ty) = (g.cin, g.cout, self.x.tiles, self.y.tiles);
        self.split_input(xs, &mut s.q, &mut s.row);
        let rows = self.block_rows();
        for r0 in (0..ty).step_by(rows) {
            let nr = rows.min(ty - r0);
            let nt = nr * tx;
            self.transform_input::<S, N>(&s.q, r0, nr, &mut s.v);
            for xi in 0..N * N {
                let mx = &mut s.m[xi * cout * nt..][..cout * nt];
                gemm(mx, &self.u[xi * cout * cin..], Trans::No, &s.v[xi * cin * nt..], Trans::No, cout, cin, nt, false);
            }
            let xoff = |k: usize| self.block_at(cout, k / nr, k % nr, nt);
            let ooff = |k: usize| self.out_at(k / nr, r0 + k % nr);
            transform::<S::At, T, false, N, _, _>(&s.m, xoff, &mut s.o, ooff, cout * nr, tx);
        }
        let (orows, ocols) = self.output_dims();
        for co in 0..cout {
            let bias = bias.map_or(T::ZERO, |b| b.data()[co]);
            for (oy, &ry) in self.out_rows.iter().enumerate() {
                let dst = &mut y[(co * g.ho + oy) * g.wo..][..g.wo];
                let src = &mut s.o[(co * orows + ry) * ocols..][..ocols];
                resplit::<T, false>(dst, self.x.d, self.x.m, self.x.tiles, src);
                super::conv::epilogue(dst, bias, g.p.relu);
            }
        }
    }

    /// One sample's backward pass: writes `dW` (standard layout) into `dws` when `need_dw`,
    /// adds `db` into `dbs`, and writes `dx` into `dxs` when asked.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn backward(
        &self,
        s: &mut Scratch<T>,
        xs: &[T],
        ys: &[T],
        gs: &[T],
        dws: &mut [T],
        dbs: &mut [T],
        dxs: Option<&mut [T]>,
        need_dw: bool,
    ) {
        match self.g.p.winograd {
            WinogradTile::F2x2 => self.backward_with::<F2, 4>(s, xs, ys, gs, dws, dbs, dxs, need_dw),
            WinogradTile::F4x4 => self.backward_with::<F4, 6>(s, xs, ys, gs, dws, dbs, dxs, need_dw),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn backward_with<S: Scheme<N>, const N: usize>(
        &self,
        s: &mut Scratch<T>,
        xs: &[T],
        ys: &[T],
        gs: &[T],
        dws: &mut [T],
        dbs: &mut [T],
        dxs: Option<&mut [T]>,
        need_dw: bool,
    ) {
        let g = &self.g;
        let (cin, cout, tx, ty) = (g.cin, g.cout, self.x.tiles, self.y.tiles);
        // The masked output gradient, split, in `o`.
        let (orows, ocols) = self.output_dims();
        let row = &mut s.row[..g.wo];
        for (co, db) in dbs.iter_mut().enumerate().take(cout) {
            for (oy, &ry) in self.out_rows.iter().enumerate() {
                let at = (co * g.ho + oy) * g.wo;
                super::conv::mask(row, &gs[at..][..g.wo], &ys[at..][..g.wo], g.p.relu);
                let dst = &mut s.o[(co * orows + ry) * ocols..][..ocols];
                resplit::<T, true>(row, self.x.d, self.x.m, self.x.tiles, dst);
            }
            *db += super::conv::lane_sum(&s.o[co * orows * ocols..][..orows * ocols]);
        }
        if need_dw {
            self.split_input(xs, &mut s.q, &mut s.row);
            s.du.clear();
            s.du.resize(N * N * cout * cin, T::ZERO);
        }
        if dxs.is_some() {
            let (ir, ic) = self.input_dims();
            s.dq.clear();
            s.dq.resize(cin * ir * ic, T::ZERO);
        }
        let rows = self.block_rows();
        for r0 in (0..ty).step_by(rows) {
            let nr = rows.min(ty - r0);
            let nt = nr * tx;
            let xoff = |k: usize| self.out_at(k / nr, r0 + k % nr);
            let ooff = |k: usize| self.block_at(cout, k / nr, k % nr, nt);
            transform::<S::A, T, false, N, _, _>(&s.o, xoff, &mut s.m, ooff, cout * nr, tx);
            if need_dw {
                self.transform_input::<S, N>(&s.q, r0, nr, &mut s.v);
                for xi in 0..N * N {
                    let dux = &mut s.du[xi * cout * cin..][..cout * cin];
                    gemm(
                        dux,
                        &s.m[xi * cout * nt..],
                        Trans::No,
                        &s.v[xi * cin * nt..],
                        Trans::Yes,
                        cout,
                        nt,
                        cin,
                        true,
                    );
                }
            }
            if dxs.is_some() {
                for xi in 0..N * N {
                    let dvx = &mut s.v[xi * cin * nt..][..cin * nt];
                    gemm(
                        dvx,
                        &self.u[xi * cout * cin..],
                        Trans::Yes,
                        &s.m[xi * cout * nt..],
                        Trans::No,
                        cin,
                        cout,
                        nt,
                        false,
                    );
                }
                let xoff = |k: usize| self.block_at(cin, k / nr, k % nr, nt);
                let ooff = |k: usize| self.patch_at(k / nr, r0 + k % nr);
                transform::<S::B, T, true, N, _, _>(&s.v, xoff, &mut s.dq, ooff, cin * nr, tx);
            }
        }
        if need_dw {
            transform::<S::Gt, T, false, N, _, _>(
                &s.du,
                |k| offsets(|a, b| (a * N + b) * cout * cin + k),
                dws,
                |k| offsets(|i, j| k * 9 + i * 3 + j),
                cout * cin,
                1,
            );
        }
        if let Some(dx) = dxs {
            self.fold_input(&mut s.dq, dx, &mut s.row);
        }
    }
}
