//! Value iteration on the grid MDP (the paper's Alg. 1, line "value iteration"; Ziebart 2010,
//! Alg. 9.1 for the soft backup).
//!
//! Two backups, chosen by [`Backup`]:
//!
//! * `authors` — `V(s) = r(s) + γ · max_a V(s')`, the hard-max recursion of the authors'
//!   `find_optimal_value`, which the published model was trained with. Its policy (see
//!   [`super::policy`]) then scores actions by `r(s') + γ·V(s')`, which counts `r(s')` a second
//!   time because `V(s')` already contains it. Kept because it is what the authors ran.
//! * `soft` — Ziebart's soft value iteration with state rewards:
//!   `Q(s, a) = r(s) + γ·V(s')`, `V(s) = (1/β) · log Σ_a exp(β·Q(s, a))
//!   = r(s) + (1/β) · log Σ_a exp(β·γ·V(s'))`, with the policy `π(a|s) ∝ exp(β·Q(s, a))`.
//!
//! Two sweep orders, chosen by [`Sweep`]: synchronous (Jacobi: every state from the previous
//! sweep's values) and Gauss–Seidel (in place, row-major, as the authors' loop). Both start from
//! `V = 0` and stop when the largest change of a sweep is `≤ tolerance` or after
//! `max_iterations` sweeps; the result says which.

use super::grid::{repeat_edge_rows, Grid};
use super::simd::{exp, fmax};
use crate::error::{Error, Result};
use crate::simd::simd_dispatch;
use serde::{Deserialize, Serialize};

/// The Bellman backup.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backup {
    /// Hard max, and a policy over `r(s') + γV(s')` (the authors' code).
    Authors,
    /// Log-sum-exp backup with temperature β (Ziebart's soft value iteration).
    Soft,
}

/// Order of state updates within a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sweep {
    /// Every state from the previous sweep's values (Jacobi).
    Synchronous,
    /// In place, row-major (the authors' loop).
    GaussSeidel,
}

/// Value-iteration settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValueIterationConfig {
    /// Discount γ (default 0.9, as the authors' inference and the golden file).
    pub discount: f64,
    /// Stop when the largest change of a sweep is at most this (default 0.01).
    pub tolerance: f64,
    /// Give up after this many sweeps (default 1000); the result is then marked unconverged.
    pub max_iterations: usize,
    /// Sweep order (default `gauss_seidel`, as the authors).
    pub sweep: Sweep,
    /// Backup (default `authors`).
    pub backup: Backup,
}

impl Default for ValueIterationConfig {
    fn default() -> Self {
        ValueIterationConfig {
            discount: 0.9,
            tolerance: 0.01,
            max_iterations: 1000,
            sweep: Sweep::GaussSeidel,
            backup: Backup::Authors,
        }
    }
}

impl ValueIterationConfig {
    /// Checks the parameters' domains.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.discount) {
            return Err(Error::invalid("value iteration discount", format!("{} is not in [0, 1)", self.discount)));
        }
        if self.tolerance.is_nan() || self.tolerance <= 0.0 || self.max_iterations == 0 {
            return Err(Error::invalid(
                "value iteration",
                format!("tolerance {} must be > 0 and max_iterations {} ≥ 1", self.tolerance, self.max_iterations),
            ));
        }
        Ok(())
    }
}

/// What value iteration produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ValueResult {
    /// `V(s)`, row-major.
    pub value: Vec<f64>,
    /// Sweeps performed.
    pub iterations: usize,
    /// Largest change in the last sweep.
    pub residual: f64,
    /// Whether `residual ≤ tolerance` was reached within the cap.
    pub converged: bool,
}

/// The backed-up neighbour term that multiplies γ: `max_a V(s')` for the hard backup, and
/// `(1/(βγ)) · log Σ_a exp(βγ·V(s'))` for the soft one (so that `γ·term` is the soft backup).
#[inline(always)]
fn combine(n: [f64; 4], backup: Backup, beta_gamma: f64) -> f64 {
    let m = fmax(fmax(n[0], n[1]), fmax(n[2], n[3]));
    match backup {
        // With γ = 0 the term is multiplied by zero anyway.
        Backup::Soft if beta_gamma > 0.0 => {
            let s: f64 = n.iter().map(|&v| exp(beta_gamma * (v - m))).sum();
            m + s.ln() / beta_gamma
        }
        _ => m,
    }
}

/// Neighbour values of cell `(x, y)` in action order, staying put at the border.
#[inline(always)]
fn neighbours(v: &[f64], g: Grid, x: usize, y: usize) -> [f64; 4] {
    let s = x * g.cols + y;
    let here = v[s];
    [
        if y + 1 < g.cols { v[s + 1] } else { here },
        if x + 1 < g.rows { v[s + g.cols] } else { here },
        if y > 0 { v[s - 1] } else { here },
        if x > 0 { v[s - g.cols] } else { here },
    ]
}

/// Column of a padded row where the grid's first column lies: one 64-byte line of `f64` in,
/// so that each row's cells start on a line, with the left ghost cell just before them.
const FIRST: usize = 8;

simd_dispatch! {
    /// Synchronous value iteration. Values live in a buffer with a one-cell border of ghost
    /// cells that repeat the edge values — which is exactly "a move off the grid stays put" —
    /// so every cell of a row is the same shifted-buffer update, with no edge cases. Each row
    /// is padded to whole 64-byte lines with its cells starting on one ([`FIRST`]), and a
    /// sweep updates each row's cells only (the 80 cells of the paper's rows are ten vectors
    /// of eight). The largest change is taken in the same loop. Returns the values, the sweeps
    /// done and the last residual.
    #[allow(clippy::too_many_arguments)]
    fn sync_iterate(reward: &[f64], g: Grid, gamma: f64, backup: Backup, bg: f64, tolerance: f64, max_iterations: usize) -> (Vec<f64>, usize, f64) {
        let (rows, c) = (g.rows, g.cols);
        // The left ghost at `FIRST − 1`, the cells, the right ghost, padding to a whole line.
        let w = (FIRST + c + 1).next_multiple_of(8);
        let n = (rows + 2) * w;
        let view = |v: &[f64]| v.as_ptr().align_offset(64).min(8);
        let mut a = vec![0.0; n + 8];
        let mut b = vec![0.0; n + 8];
        let mut r = vec![0.0; n + 8];
        let o = view(&r);
        for x in 0..rows {
            r[o + (x + 1) * w + FIRST..][..c].copy_from_slice(&reward[x * c..(x + 1) * c]);
        }
        let r = &r[o..o + n];
        let (mut iterations, mut residual) = (0, f64::INFINITY);
        while iterations < max_iterations && residual > tolerance {
            iterations += 1;
            let (oa, ob) = (view(&a), view(&b));
            {
                let (a, b) = (&a[oa..oa + n], &mut b[ob..ob + n]);
                // The largest change, as the largest bit pattern of |change|: for non-negative
                // floats the integer order is the numeric one, and an integer maximum
                // vectorises (a float one does not, without reassociation).
                let largest = {
                    let mut largest = 0i64;
                    for x in 1..=rows {
                        let k = x * w + FIRST;
                        let (right, left, up, down) = (&a[k + 1..][..c], &a[k - 1..][..c], &a[k + w..][..c], &a[k - w..][..c]);
                        let (r, old, out) = (&r[k..][..c], &a[k..][..c], &mut b[k..][..c]);
                        let mut change = |i: usize, v: f64| {
                            largest = largest.max((v - old[i]).abs().to_bits() as i64);
                            out[i] = v;
                        };
                        match backup {
                            Backup::Authors => {
                                for i in 0..c {
                                    change(i, r[i] + gamma * fmax(fmax(right[i], up[i]), fmax(left[i], down[i])));
                                }
                            }
                            Backup::Soft => {
                                for i in 0..c {
                                    change(i, r[i] + gamma * combine([right[i], up[i], left[i], down[i]], backup, bg));
                                }
                            }
                        }
                    }
                    largest
                };
                residual = f64::from_bits(largest as u64);
                // Ghost columns and rows repeat the edge cells.
                for x in 1..=rows {
                    let k = x * w + FIRST;
                    b[k - 1] = b[k];
                    b[k + c] = b[k + c - 1];
                }
                repeat_edge_rows(b, rows, w);
            }
            std::mem::swap(&mut a, &mut b);
        }
        let a = &a[view(&a)..];
        let mut value = Vec::with_capacity(rows * c);
        for x in 1..=rows {
            value.extend_from_slice(&a[x * w + FIRST..][..c]);
        }
        (value, iterations, residual)
    }
}

/// Synchronous value iteration with the authors' backup by the lane-strided kernel
/// ([`authors_sweep`]), when the kernels run at the AVX2 or AVX-512 level
/// ([`crate::simd::level`]) and a row is whole vectors of its `W` cells (four or eight; the
/// paper's 80 is both); `None` otherwise, and [`sync_iterate`] does it. Returns what
/// [`sync_iterate`] returns, to the bit (for values that stay finite, as they do for finite
/// rewards and γ < 1 short of overflow).
///
/// Its layout stores each row's cells in lane order: lane `l` of the row's vector `j` (of
/// `m = cols / W`) is cell `l·m + j`, so a cell's left and right neighbours are in the same lane
/// of the vectors before and after its own — no shuffle, except where a lane's run of cells
/// ends (the row's first and last vectors) — and each cell's neighbours come from registers or
/// aligned loads instead of the four shifted loads of [`sync_iterate`]. One ghost row above and
/// below repeats the edge rows, as in [`sync_iterate`]; the rows start on 64-byte lines.
fn authors_iterate_wide(
    reward: &[f64],
    g: Grid,
    gamma: f64,
    tolerance: f64,
    max_iterations: usize,
) -> Option<(Vec<f64>, usize, f64)> {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::simd::Level;
        type SweepFn = unsafe fn(&[f64], &mut [f64], &[f64], usize, usize, f64) -> f64;
        let (w, sweep): (usize, SweepFn) = match crate::simd::level() {
            Level::Avx512 => (8, authors_sweep_avx512),
            Level::Avx2 => (4, authors_sweep_avx2),
            Level::Scalar => return None,
        };
        if !g.cols.is_multiple_of(w) {
            return None;
        }
        let (rows, c, m) = (g.rows, g.cols, g.cols / w);
        let n = (rows + 2) * c;
        let view = |v: &[f64]| v.as_ptr().align_offset(64).min(8);
        let (mut a, mut b, mut r) = (vec![0.0; n + 8], vec![0.0; n + 8], vec![0.0; n + 8]);
        let o = view(&r);
        // Cell (x, l·m + j) at `(x + 1)·c + w·j + l`.
        for (grid_row, row) in reward.chunks_exact(c).zip(r[o + c..].chunks_exact_mut(c)) {
            for (j, vector) in row.chunks_exact_mut(w).enumerate() {
                for (l, v) in vector.iter_mut().enumerate() {
                    *v = grid_row[l * m + j];
                }
            }
        }
        let r = &r[o..o + n];
        let (mut iterations, mut residual) = (0, f64::INFINITY);
        while iterations < max_iterations && residual > tolerance {
            iterations += 1;
            let (oa, ob) = (view(&a), view(&b));
            {
                let (a, b) = (&a[oa..oa + n], &mut b[ob..ob + n]);
                // SAFETY: `level` returns a level only when the CPU has it.
                residual = unsafe { sweep(a, b, r, rows, m, gamma) };
                repeat_edge_rows(b, rows, c);
            }
            std::mem::swap(&mut a, &mut b);
        }
        let a = &a[view(&a)..];
        let mut value = vec![0.0; rows * c];
        for (grid_row, row) in value.chunks_exact_mut(c).zip(a[c..].chunks_exact(c)) {
            for (j, vector) in row.chunks_exact(w).enumerate() {
                for (l, v) in vector.iter().enumerate() {
                    grid_row[l * m + j] = *v;
                }
            }
        }
        Some((value, iterations, residual))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (reward, g, gamma, tolerance, max_iterations);
        None
    }
}

/// [`authors_sweep`] on AVX-512 registers of eight cells.
///
/// # Safety
/// The CPU must have AVX-512 F and DQ.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn authors_sweep_avx512(a: &[f64], b: &mut [f64], r: &[f64], rows: usize, m: usize, gamma: f64) -> f64 {
    authors_sweep::<lanes::Avx512>(a, b, r, rows, m, gamma)
}

/// [`authors_sweep`] on AVX registers of four cells.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn authors_sweep_avx2(a: &[f64], b: &mut [f64], r: &[f64], rows: usize, m: usize, gamma: f64) -> f64 {
    authors_sweep::<lanes::Avx2>(a, b, r, rows, m, gamma)
}

/// One sweep of the authors' backup in [`authors_iterate_wide`]'s layout, from `a` into rows
/// `1 ..= rows` of `b` (`r` laid out alike), two rows at a time ([`authors_rows`]). Returns
/// the largest |change|. Inlined into a caller that enables `V`'s instructions.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn authors_sweep<V: lanes::Lanes>(a: &[f64], b: &mut [f64], r: &[f64], rows: usize, m: usize, gamma: f64) -> f64 {
    let n = (rows + 2) * V::W * m;
    assert!(m > 0 && a.len() >= n && b.len() >= n && r.len() >= n);
    let mut largest = V::splat(0.0);
    let mut x = 1;
    // SAFETY (both calls): the assertion keeps rows 0 … rows + 1 inside `a`, `b` and `r`, and
    // the calls touch rows x … x + R − 1 ≤ rows and the rows next to them.
    while x < rows {
        unsafe { authors_rows::<V, 2>(a, b, r, x, m, gamma, &mut largest) };
        x += 2;
    }
    if x == rows {
        unsafe { authors_rows::<V, 1>(a, b, r, x, m, gamma, &mut largest) };
    }
    largest.reduce_max()
}

/// Rows `x … x + R − 1` of [`authors_sweep`]: per vector of `W` cells, the same operations on
/// each cell in the same order as [`sync_iterate`] (`r + γ·max(max(right, up), max(left,
/// down))`, `vmaxpd` being `a > b ? a : b` as [`fmax`]), and the change's magnitude folded into
/// the row's largest ([`lanes::Lanes::largest_magnitude`]: exact). Of `R` rows together, each
/// row's vector is the one above or below of its neighbour's, so a vector costs `2 + 2/R`
/// loads.
///
/// # Safety
/// Rows `x − 1 … x + R` of `W·m` values must lie inside `a`, `b` and `r`, and the CPU must
/// have `V`'s instructions.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn authors_rows<V: lanes::Lanes, const R: usize>(
    a: &[f64],
    b: &mut [f64],
    r: &[f64],
    x: usize,
    m: usize,
    gamma: f64,
    largest: &mut V,
) {
    let (w, c) = (V::W, V::W * m);
    // SAFETY (every load and store): inside rows x − 1 … x + R, by the caller's promise.
    let load = |v: &[f64], k: usize| unsafe { V::load(v.as_ptr().add(k)) };
    let g = V::splat(gamma);
    let row: [usize; R] = std::array::from_fn(|i| (x + i) * c);
    let first: [V; R] = std::array::from_fn(|i| load(a, row[i]));
    let last: [V; R] = std::array::from_fn(|i| load(a, row[i] + c - w));
    let right_of_last: [V; R] = std::array::from_fn(|i| V::right_of_last(first[i], last[i]));
    let mut left: [V; R] = std::array::from_fn(|i| V::left_of_first(first[i], last[i]));
    let mut here = first;
    // One running maximum per row: a chain per row instead of one for all.
    let mut most = [*largest; R];
    for j in 0..m {
        let right: [V; R] =
            std::array::from_fn(|i| if j + 1 < m { load(a, row[i] + w * j + w) } else { right_of_last[i] });
        let (above, below) = (load(a, row[R - 1] + w * j + c), load(a, row[0] + w * j - c));
        for i in 0..R {
            let k = row[i] + w * j;
            let up = if i + 1 < R { here[i + 1] } else { above };
            let down = if i > 0 { here[i - 1] } else { below };
            let v = load(r, k).add(g.mul(right[i].max(up).max(left[i].max(down))));
            most[i] = V::largest_magnitude(v.sub(here[i]), most[i]);
            unsafe { v.store(b.as_mut_ptr().add(k)) };
        }
        left = here;
        here = right;
    }
    *largest = most.into_iter().fold(*largest, |p, q| p.max(q));
}

/// The vector operations of [`authors_rows`], one implementation per register width. Every
/// method is `#[inline(always)]`, so that it is compiled inside a caller that enables the
/// instructions (`authors_sweep_avx512`, `authors_sweep_avx2`) and nowhere else.
#[cfg(target_arch = "x86_64")]
mod lanes {
    use std::arch::x86_64::*;

    /// A vector of `W` cells' values.
    pub(super) trait Lanes: Copy {
        /// Cells per vector.
        const W: usize;
        /// # Safety
        /// `W` values from `p` must be readable.
        unsafe fn load(p: *const f64) -> Self;
        /// # Safety
        /// `W` values from `p` must be writable.
        unsafe fn store(self, p: *mut f64);
        fn splat(v: f64) -> Self;
        fn add(self, o: Self) -> Self;
        fn sub(self, o: Self) -> Self;
        fn mul(self, o: Self) -> Self;
        /// Per lane `self > o ? self : o` (`vmaxpd`, as [`super::fmax`]).
        fn max(self, o: Self) -> Self;
        /// Per lane the larger of `|change|` and `most` (`most` ≥ 0), sign cleared.
        fn largest_magnitude(change: Self, most: Self) -> Self;
        /// The right neighbours of a row's last vector: lane `l`'s run of cells goes on in lane
        /// `l + 1` of the first vector; the last lane's move right, off the row, stays put.
        fn right_of_last(first: Self, last: Self) -> Self;
        /// The left neighbours of a row's first vector: lane `l − 1` of the last vector; the
        /// first lane's move left, off the row, stays put.
        fn left_of_first(first: Self, last: Self) -> Self;
        /// The largest lane.
        fn reduce_max(self) -> f64;
    }

    /// Eight cells in an AVX-512 register.
    #[derive(Clone, Copy)]
    pub(super) struct Avx512(__m512d);

    // SAFETY (every intrinsic): these methods are inlined only into callers that enable
    // AVX-512 F and DQ (`authors_sweep_avx512`).
    impl Lanes for Avx512 {
        const W: usize = 8;
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            Avx512(unsafe { _mm512_loadu_pd(p) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            unsafe { _mm512_storeu_pd(p, self.0) }
        }
        #[inline(always)]
        fn splat(v: f64) -> Self {
            Avx512(unsafe { _mm512_set1_pd(v) })
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            Avx512(unsafe { _mm512_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Avx512(unsafe { _mm512_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Avx512(unsafe { _mm512_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            Avx512(unsafe { _mm512_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn largest_magnitude(change: Self, most: Self) -> Self {
            // `vrangepd`: the maximum of the absolute values, sign cleared.
            Avx512(unsafe { _mm512_range_pd::<0b1011>(change.0, most.0) })
        }
        #[inline(always)]
        fn right_of_last(first: Self, last: Self) -> Self {
            let v = unsafe { _mm512_castpd_si512(first.0) };
            let next = unsafe { _mm512_castsi512_pd(_mm512_alignr_epi64::<1>(v, v)) };
            Avx512(unsafe { _mm512_mask_mov_pd(next, 0x80, last.0) })
        }
        #[inline(always)]
        fn left_of_first(first: Self, last: Self) -> Self {
            let v = unsafe { _mm512_castpd_si512(last.0) };
            let previous = unsafe { _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(v, v)) };
            Avx512(unsafe { _mm512_mask_mov_pd(previous, 0x01, first.0) })
        }
        #[inline(always)]
        fn reduce_max(self) -> f64 {
            unsafe { _mm512_reduce_max_pd(self.0) }
        }
    }

    /// Four cells in an AVX register.
    #[derive(Clone, Copy)]
    pub(super) struct Avx2(__m256d);

    // SAFETY (every intrinsic): these methods are inlined only into callers that enable AVX2
    // (`authors_sweep_avx2`).
    impl Lanes for Avx2 {
        const W: usize = 4;
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            Avx2(unsafe { _mm256_loadu_pd(p) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            unsafe { _mm256_storeu_pd(p, self.0) }
        }
        #[inline(always)]
        fn splat(v: f64) -> Self {
            Avx2(unsafe { _mm256_set1_pd(v) })
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn largest_magnitude(change: Self, most: Self) -> Self {
            // Sign cleared, then `vmaxpd`: for values ≥ 0 the same as `vrangepd`'s.
            let magnitude = unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), change.0) };
            Avx2(unsafe { _mm256_max_pd(magnitude, most.0) })
        }
        #[inline(always)]
        fn right_of_last(first: Self, last: Self) -> Self {
            // Lanes (1, 2, 3, 0) of `first`, then the last lane from `last`.
            let next = unsafe { _mm256_permute4x64_pd::<0b00_11_10_01>(first.0) };
            Avx2(unsafe { _mm256_blend_pd::<0b1000>(next, last.0) })
        }
        #[inline(always)]
        fn left_of_first(first: Self, last: Self) -> Self {
            // Lanes (3, 0, 1, 2) of `last`, then the first lane from `first`.
            let previous = unsafe { _mm256_permute4x64_pd::<0b10_01_00_11>(last.0) };
            Avx2(unsafe { _mm256_blend_pd::<0b0001>(previous, first.0) })
        }
        #[inline(always)]
        fn reduce_max(self) -> f64 {
            let halves = unsafe { _mm256_max_pd(self.0, _mm256_permute2f128_pd::<1>(self.0, self.0)) };
            let pair = unsafe { _mm256_max_pd(halves, _mm256_permute_pd::<0b0101>(halves)) };
            unsafe { _mm256_cvtsd_f64(pair) }
        }
    }
}

/// Runs value iteration for `reward` (row-major, one value per cell) on `grid`. For the soft
/// backup, `beta` is the softmax temperature β (ignored by the hard backup).
pub fn value_iteration(grid: Grid, reward: &[f64], cfg: &ValueIterationConfig, beta: f64) -> Result<ValueResult> {
    cfg.validate()?;
    if reward.len() != grid.len() {
        return Err(Error::shape(
            "value_iteration",
            &[&[reward.len()], &[grid.rows, grid.cols]],
            "one reward per cell",
        ));
    }
    // A branch-free scan first (it vectorises); the position only when something is wrong.
    if reward.iter().fold(false, |bad, r| bad | !r.is_finite()) {
        let i = reward.iter().position(|r| !r.is_finite()).expect("found above");
        return Err(Error::invalid("reward map", format!("non-finite value at cell {:?}", grid.cell(i))));
    }
    if cfg.backup == Backup::Soft && !(beta > 0.0 && beta.is_finite()) {
        return Err(Error::invalid("softmax temperature", format!("β = {beta} must be positive")));
    }
    let gamma = cfg.discount;
    let bg = beta * gamma;
    if cfg.sweep == Sweep::Synchronous {
        let wide = if cfg.backup == Backup::Authors {
            authors_iterate_wide(reward, grid, gamma, cfg.tolerance, cfg.max_iterations)
        } else {
            None
        };
        let (value, iterations, residual) = wide
            .unwrap_or_else(|| sync_iterate(reward, grid, gamma, cfg.backup, bg, cfg.tolerance, cfg.max_iterations));
        return Ok(ValueResult { value, iterations, residual, converged: residual <= cfg.tolerance });
    }
    // Gauss–Seidel: in place, row-major, as the authors' loop.
    let mut v = vec![0.0; grid.len()];
    let mut residual = f64::INFINITY;
    let mut iterations = 0;
    while iterations < cfg.max_iterations && residual > cfg.tolerance {
        iterations += 1;
        residual = 0.0;
        for x in 0..grid.rows {
            for y in 0..grid.cols {
                let s = x * grid.cols + y;
                let new = reward[s] + gamma * combine(neighbours(&v, grid, x, y), cfg.backup, bg);
                residual = fmax(residual, (new - v[s]).abs());
                v[s] = new;
            }
        }
    }
    Ok(ValueResult { value: v, iterations, residual, converged: residual <= cfg.tolerance })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reward(g: Grid) -> Vec<f64> {
        (0..g.len()).map(|s| -1.0 + 0.9 * ((s * 7919) % 17) as f64 / 17.0).collect()
    }

    #[test]
    fn residual_is_below_tolerance_and_fixed_point_holds() {
        let g = Grid { rows: 9, cols: 13 };
        let r = reward(g);
        for backup in [Backup::Authors, Backup::Soft] {
            for sweep in [Sweep::Synchronous, Sweep::GaussSeidel] {
                let cfg = ValueIterationConfig { tolerance: 1e-9, sweep, backup, ..Default::default() };
                let res = value_iteration(g, &r, &cfg, 2.0).unwrap();
                assert!(res.converged && res.residual <= 1e-9, "{backup:?} {sweep:?}");
                // V is (nearly) a fixed point of the backup.
                for x in 0..g.rows {
                    for y in 0..g.cols {
                        let s = x * g.cols + y;
                        let n = neighbours(&res.value, g, x, y);
                        let want = r[s] + 0.9 * combine(n, backup, 2.0 * 0.9);
                        assert!((res.value[s] - want).abs() < 1e-7);
                    }
                }
            }
        }
    }

    /// Synchronous sweeps over all cells, as the definition reads.
    fn jacobi(g: Grid, r: &[f64], cfg: &ValueIterationConfig, bg: f64) -> (Vec<f64>, usize, f64) {
        let (mut v, mut iterations, mut residual) = (vec![0.0; g.len()], 0, f64::INFINITY);
        while iterations < cfg.max_iterations && residual > cfg.tolerance {
            iterations += 1;
            let new: Vec<f64> = (0..g.len())
                .map(|s| r[s] + cfg.discount * combine(neighbours(&v, g, s / g.cols, s % g.cols), cfg.backup, bg))
                .collect();
            residual = new.iter().zip(&v).map(|(a, b)| (a - b).abs()).fold(0.0, fmax);
            v = new;
        }
        (v, iterations, residual)
    }

    /// Both synchronous kernels — the padded buffer, and on AVX2 and AVX-512 the lane-strided
    /// one for rows of whole vectors — give the definition's bits: values, sweep count and
    /// residual, on grids with and without padding columns, odd row counts and one row, at
    /// every kernel level this CPU has.
    #[test]
    fn synchronous_iteration_equals_the_definition_bit_for_bit() {
        for g in [
            Grid { rows: 9, cols: 13 },
            Grid { rows: 1, cols: 5 },
            Grid { rows: 16, cols: 8 },
            Grid { rows: 23, cols: 37 },
            Grid { rows: 7, cols: 24 },
            Grid { rows: 1, cols: 16 },
            Grid { rows: 5, cols: 4 },
            Grid { rows: 6, cols: 12 },
            Grid::square(80),
        ] {
            let r = reward(g);
            for backup in [Backup::Authors, Backup::Soft] {
                for (tolerance, max_iterations) in [(0.1, 1000), (0.01, 1000), (1e-9, 1), (1e-9, 4)] {
                    let cfg = ValueIterationConfig {
                        tolerance,
                        max_iterations,
                        sweep: Sweep::Synchronous,
                        backup,
                        ..Default::default()
                    };
                    let (value, iterations, residual) = jacobi(g, &r, &cfg, 2.0 * 0.9);
                    for level in crate::simd::available() {
                        let got =
                            crate::simd::with_level(level, || value_iteration(g, &r, &cfg, 2.0)).unwrap().unwrap();
                        assert_eq!(got.iterations, iterations, "{level:?} {g:?} {backup:?} {tolerance}");
                        assert_eq!(got.residual.to_bits(), residual.to_bits(), "{level:?} {g:?} {backup:?}");
                        assert!(
                            got.value.iter().zip(&value).all(|(a, b)| a.to_bits() == b.to_bits()),
                            "{level:?} {g:?} {backup:?} {tolerance}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn gauss_seidel_and_synchronous_reach_the_same_values() {
        let g = Grid::square(20);
        let r = reward(g);
        for backup in [Backup::Authors, Backup::Soft] {
            let run = |sweep| {
                let cfg = ValueIterationConfig { tolerance: 1e-10, sweep, backup, ..Default::default() };
                value_iteration(g, &r, &cfg, 5.0).unwrap()
            };
            let (a, b) = (run(Sweep::Synchronous), run(Sweep::GaussSeidel));
            let diff = a.value.iter().zip(&b.value).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-8, "{backup:?}: {diff}");
            assert!(b.iterations < a.iterations, "Gauss–Seidel should need fewer sweeps");
        }
    }

    #[test]
    fn hard_backup_knows_the_closed_form_of_a_constant_reward() {
        // With r ≡ c, V ≡ c / (1 − γ).
        let g = Grid::square(5);
        let cfg = ValueIterationConfig { tolerance: 1e-12, ..Default::default() };
        let res = value_iteration(g, &[-0.5; 25], &cfg, 1.0).unwrap();
        assert!(res.value.iter().all(|v| (v + 5.0).abs() < 1e-10));
    }

    #[test]
    fn non_convergence_is_reported_and_bad_input_rejected() {
        let g = Grid::square(6);
        let cfg = ValueIterationConfig { tolerance: 1e-12, max_iterations: 3, ..Default::default() };
        let res = value_iteration(g, &reward(g), &cfg, 1.0).unwrap();
        assert!(!res.converged && res.iterations == 3 && res.residual > 1e-12);
        let mut r = reward(g);
        r[7] = f64::NAN;
        let e = value_iteration(g, &r, &ValueIterationConfig::default(), 1.0).unwrap_err().to_string();
        assert!(e.contains("(1, 1)"), "{e}");
        assert!(value_iteration(g, &r[..5], &ValueIterationConfig::default(), 1.0).is_err());
        let bad = ValueIterationConfig { discount: 1.0, ..Default::default() };
        assert!(value_iteration(g, &reward(g), &bad, 1.0).is_err());
    }
}
