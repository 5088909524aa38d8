//! State visitation frequencies (the paper's Alg. 1; Ziebart et al. 2008, Alg. 1 forward pass).
//!
//! Expected SVF: `D₀ = δ(start)`, `D_{t+1}(s') = Σ_{s,a: T(s,a) = s'} D_t(s) · π(a|s)`, and
//! `E[SVF] = Σ_{t=0}^{T−1} D_t` over a horizon of `T` time steps (`T − 1` propagations), as the
//! authors' `find_svf` with `T = len(future path)`. Its total mass is exactly `T`. Mass can only
//! spread one cell per step, so each propagation is restricted to the rectangle around the
//! cells that hold mass, grown by one cell; with the paper's β = 20 most probabilities are
//! exactly zero (or their mass is flushed, below), and the mass stays in a narrow band. (A
//! restriction per row, to the columns next to each row's mass, visits fewer cells, but its
//! bookkeeping per row cost more than the cells it saved: issue 13.)
//!
//! The propagation runs in single precision (as the policy's probabilities are stored), and
//! masses below [`FLUSH`] are set to zero after each step: far from the likely paths the mass
//! decays exponentially, and every cell it still reaches widens the rectangle that the next
//! step visits (and, once subnormal, would make the kernel many times slower). The mass so
//! dropped is below `FLUSH · cells · horizon` (3.6e-7 on the paper's grid and horizon 56, out
//! of a total of 56: below single precision's rounding of that total, 56 · 2⁻²⁴ ≈ 3.3e-6).
//! (1e-30 until issue 13: 1e-12 halves the propagation's time on the MDP bench. A final cell
//! that holds less than that has no mass for the final-cell log-likelihood of
//! [`crate::calibration`]; the evaluation leaves such samples out of its mean and counts them.)
//!
//! Demonstrated SVF: one count per point of the path.

/// Visitation mass below which a cell's mass is dropped.
pub const FLUSH: f32 = 1e-12;

use super::grid::{Cell, Grid};
use super::policy::Policy;
use crate::error::{Error, Result};
use crate::simd::simd_dispatch;

/// Expected visitation counts of `policy` from `start` over `horizon` time steps.
pub fn expected_svf(policy: &Policy, start: Cell, horizon: usize) -> Result<Vec<f64>> {
    expected_svf_seq(std::slice::from_ref(policy), start, horizon)
}

/// Expected visitation counts of a time-indexed policy: propagation `t` (from step `t − 1` to
/// `t`) uses `policies[min(t − 1, len − 1)]`.
pub fn expected_svf_seq(policies: &[Policy], start: Cell, horizon: usize) -> Result<Vec<f64>> {
    let g = policies.first().ok_or_else(|| Error::invalid("SVF", "no policy"))?.grid;
    if !g.contains(start) {
        return Err(Error::invalid("SVF start", format!("cell {start:?} is outside the grid")));
    }
    let mut d = vec![0.0f32; g.len()];
    let mut next = vec![0.0f32; g.len()];
    let mut svf = vec![0.0f32; g.len()];
    if horizon == 0 {
        return Ok(vec![0.0; g.len()]);
    }
    d[g.index(start)] = 1.0;
    svf[g.index(start)] = 1.0;
    let (sx, sy) = (start.0 as usize, start.1 as usize);
    // The cells that hold mass in `d`, and those that may in `next` (from two steps ago).
    let (mut held, mut stale) = (Rect { rows: (sx, sx), cols: (sy, sy) }, Rect::EMPTY);
    // Per column, the greatest mass of a propagation's vector path (zero between them).
    let mut col_mass = vec![0.0f32; g.cols];
    for t in 1..horizon {
        if held.is_empty() {
            break;
        }
        // Mass moves one cell per step, so only the cells next to `held` can receive it; the
        // cells of `next` that still hold mass from two steps ago are updated as well (to
        // zero, if nothing reaches them), which keeps `next` zero outside the cells updated.
        let to = held.grown(g).union(stale);
        let policy = &policies[(t - 1).min(policies.len() - 1)];
        stale = std::mem::replace(&mut held, propagate(&d, &mut next, &mut svf, policy, to, &mut col_mass));
        std::mem::swap(&mut d, &mut next);
    }
    Ok(svf.into_iter().map(f64::from).collect())
}

/// A rectangle of cells, rows `rows.0 ..= rows.1` and columns `cols.0 ..= cols.1`; empty when
/// `rows.0 > rows.1`.
#[derive(Clone, Copy, Debug)]
struct Rect {
    rows: (usize, usize),
    cols: (usize, usize),
}

impl Rect {
    const EMPTY: Rect = Rect { rows: (usize::MAX, 0), cols: (usize::MAX, 0) };

    fn is_empty(self) -> bool {
        self.rows.0 > self.rows.1
    }

    /// The smallest rectangle holding both.
    fn union(self, other: Rect) -> Rect {
        let span = |a: (usize, usize), b: (usize, usize)| (a.0.min(b.0), a.1.max(b.1));
        match (self.is_empty(), other.is_empty()) {
            (true, _) => other,
            (_, true) => self,
            _ => Rect { rows: span(self.rows, other.rows), cols: span(self.cols, other.cols) },
        }
    }

    /// Grown by one cell each way, within the grid.
    fn grown(self, g: Grid) -> Rect {
        let grow = |(a, b): (usize, usize), n: usize| (a.saturating_sub(1), (b + 1).min(n - 1));
        if self.is_empty() {
            self
        } else {
            Rect { rows: grow(self.rows, g.rows), cols: grow(self.cols, g.cols) }
        }
    }
}

/// Lanes of the propagation kernel (one AVX-512 register of f32).
const LANES: usize = 16;

/// `next(s)` of a cell next to the grid's border (see [`propagate`]).
#[inline(always)]
fn border_cell(d: &[f32], policy: &Policy, x: usize, y: usize) -> f32 {
    let g = policy.grid;
    let (rows, cols) = (g.rows, g.cols);
    let [right, up, left, down] = &policy.prob;
    let s = x * cols + y;
    let mut v = 0.0;
    if y > 0 {
        v += d[s - 1] * right[s - 1];
    }
    if y + 1 < cols {
        v += d[s + 1] * left[s + 1];
    }
    if x > 0 {
        v += d[s - cols] * up[s - cols];
    }
    if x + 1 < rows {
        v += d[s + cols] * down[s + cols];
    }
    // Moves off the grid stay put.
    if y + 1 == cols {
        v += d[s] * right[s];
    }
    if y == 0 {
        v += d[s] * left[s];
    }
    if x + 1 == rows {
        v += d[s] * up[s];
    }
    if x == 0 {
        v += d[s] * down[s];
    }
    if v < FLUSH {
        0.0
    } else {
        v
    }
}

simd_dispatch! {
    /// One propagation in "pull" form: every cell `s'` of `to` gets
    /// `next(s') = Σ_{(s, a) → s'} d(s) π(a|s)` — from its four neighbours, plus the moves that
    /// stay put at the border — and `svf += next` there. `to` holds every cell that can receive
    /// mass from `d`; the caller keeps `next` zero elsewhere. Returns the smallest rectangle
    /// holding the cells of `next` that hold mass, found from running maxima (per row, and
    /// per column in `col_mass`, zero on entry and on return) without a branch per cell. (A
    /// cell of `to` that nothing reaches sums exact zeros, so it is set to zero and `svf` keeps
    /// its bits: the rectangle costs no exactness against updating only the cells next to the
    /// mass.)
    fn propagate(d: &[f32], next: &mut [f32], svf: &mut [f32], policy: &Policy, to: Rect, col_mass: &mut [f32]) -> Rect {
        let g = policy.grid;
        let (rows, cols) = (g.rows, g.cols);
        let [right, up, left, down] = &policy.prob;
        let (y0, y1) = to.cols;
        // Columns away from the left and right borders take the vectorised path.
        let (lo, hi) = (y0.max(1), y1.min(cols - 2) + 1);
        // Where `next` holds mass: the border cells' rectangle, widened by the vector path's
        // rows (from each row's greatest mass) and columns (from `col_mass`) at the end.
        let (mut held, mut vector_rows) = (Rect::EMPTY, Rect::EMPTY.rows);
        for x in to.rows.0..=to.rows.1 {
            let row = x * cols;
            let mut border = |y: usize| {
                let v = border_cell(d, policy, x, y);
                next[row + y] = v;
                svf[row + y] += v;
                if v != 0.0 {
                    held = held.union(Rect { rows: (x, x), cols: (y, y) });
                }
            };
            if x > 0 && x + 1 < rows && lo < hi && cols >= LANES + 2 {
                (y0..lo).for_each(&mut border);
                (hi..=y1).for_each(&mut border);
                // Whole vectors from `lo`; one that would pass the last interior column is
                // moved back, and its lanes that an earlier vector covered (same `next`, so
                // stored again harmlessly) are not added to `svf` twice.
                let ld = |v: &[f32], at: usize| -> [f32; LANES] { v[at..at + LANES].try_into().expect("LANES values") };
                let mut row_mass = [0.0f32; LANES];
                for start in (lo..hi).step_by(LANES) {
                    let at = start.min(cols - 1 - LANES);
                    let (skip, i) = (start - at, row + at);
                    let (fr, pr) = (ld(d, i - 1), ld(right, i - 1));
                    let (fl, pl) = (ld(d, i + 1), ld(left, i + 1));
                    let (fu, pu) = (ld(d, i - cols), ld(up, i - cols));
                    let (fd, pd) = (ld(d, i + cols), ld(down, i + cols));
                    let out: &mut [f32; LANES] = (&mut next[i..i + LANES]).try_into().expect("LANES values");
                    let acc: &mut [f32; LANES] = (&mut svf[i..i + LANES]).try_into().expect("LANES values");
                    let most: &mut [f32; LANES] = (&mut col_mass[at..at + LANES]).try_into().expect("LANES values");
                    // Stored whole (a store per lane under a condition is a masked store, which
                    // AVX2 CPUs run slowly).
                    let mut m = *most;
                    for l in 0..LANES {
                        let v = fr[l] * pr[l] + fl[l] * pl[l] + fu[l] * pu[l] + fd[l] * pd[l];
                        let v = if v < FLUSH { 0.0 } else { v };
                        out[l] = v;
                        acc[l] += if l < skip { 0.0 } else { v };
                        // Masses are never negative (nor NaN): a maximum is zero iff none held.
                        m[l] = if v > m[l] { v } else { m[l] };
                        row_mass[l] = if v > row_mass[l] { v } else { row_mass[l] };
                    }
                    *most = m;
                }
                if row_mass.iter().any(|&m| m != 0.0) {
                    vector_rows = (vector_rows.0.min(x), vector_rows.1.max(x));
                }
            } else {
                (y0..=y1).for_each(border);
            }
        }
        // Mass in the vector path (only there is `col_mass` non-zero, and only in `lo..hi`:
        // the lanes outside `to` sum exact zeros).
        if vector_rows.0 > vector_rows.1 {
            return held;
        }
        let span = &mut col_mass[lo..hi];
        let first = span.iter().position(|&m| m != 0.0).unwrap_or(0);
        let last = span.iter().rposition(|&m| m != 0.0).unwrap_or(span.len() - 1);
        span.fill(0.0);
        held.union(Rect { rows: vector_rows, cols: (lo + first, lo + last) })
    }
}

/// Visitation counts of a demonstrated path: one per point.
pub fn demo_svf(grid: Grid, path: &[Cell]) -> Result<Vec<f64>> {
    let mut svf = vec![0.0; grid.len()];
    for (i, &c) in path.iter().enumerate() {
        if !grid.contains(c) {
            return Err(Error::invalid(format!("path index {i}"), format!("cell {c:?} is outside the grid")));
        }
        svf[grid.index(c)] += 1.0;
    }
    Ok(svf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Logits `scale · ((s · (a + 3)) mod 5)`: a spread-out policy at scale 0.7; at 150 most
    /// probabilities are exactly zero, so the mass runs in narrow bands with empty rows
    /// between (the restriction of each propagation to the cells next to the mass).
    fn skewed_policy(g: Grid, scale: f64) -> Policy {
        let logit = std::array::from_fn(|a| (0..g.len()).map(|s| ((s * (a + 3)) % 5) as f64 * scale).collect());
        Policy::from_logits(g, logit).unwrap()
    }

    /// Direct propagation over all states, without the bounding box.
    fn naive(p: &Policy, start: Cell, horizon: usize) -> Vec<f64> {
        let g = p.grid;
        let mut d = vec![0.0; g.len()];
        d[g.index(start)] = 1.0;
        let mut svf = d.clone();
        for _ in 1..horizon {
            let mut n = vec![0.0; g.len()];
            for s in 0..g.len() {
                for a in 0..4 {
                    n[g.index(g.step(g.cell(s), a))] += d[s] * p.prob[a][s] as f64;
                }
            }
            d = n;
            svf.iter_mut().zip(&d).for_each(|(a, b)| *a += b);
        }
        svf
    }

    /// On a grid narrower than a vector (scalar path) and on wider ones (vector path, spans
    /// near both borders, moved-back vectors), starts in corners and inside.
    #[test]
    fn mass_equals_the_horizon_and_matches_direct_propagation() {
        let cases = [
            (Grid { rows: 11, cols: 8 }, vec![((5, 4), 1), ((0, 0), 7), ((10, 7), 30), ((3, 2), 2)]),
            (Grid { rows: 23, cols: 37 }, vec![((11, 18), 40), ((0, 36), 25), ((22, 1), 9), ((5, 30), 60)]),
            (Grid { rows: 20, cols: 19 }, vec![((10, 9), 30), ((19, 18), 12)]),
        ];
        for (g, starts) in cases {
            for scale in [0.7, 150.0] {
                mass_and_direct(g, &starts, scale);
            }
        }
    }

    fn mass_and_direct(g: Grid, starts: &[(Cell, usize)], scale: f64) {
        let p = skewed_policy(g, scale);
        for &(start, horizon) in starts {
            let svf = expected_svf(&p, start, horizon).unwrap();
            let mass: f64 = svf.iter().sum();
            assert!((mass - horizon as f64).abs() < 1e-5 * horizon as f64, "mass {mass} for horizon {horizon}");
            let want = naive(&p, start, horizon);
            let diff = svf.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-5, "{diff} on {g:?} from {start:?}");
        }
        assert!(expected_svf(&p, (g.rows as i64, 0), 3).is_err());
    }

    /// The definition in single precision over every cell of the grid, with no restriction to
    /// the cells near the mass: `next(s')` sums `d(s) π(a|s)` from the cell to the left (its
    /// move right), to the right, above and below, then the moves that stay put at the border
    /// (right, left, up, down), and drops a total below [`FLUSH`].
    fn dense(p: &Policy, (sx, sy): Cell, horizon: usize) -> Vec<f32> {
        let (rows, cols) = (p.grid.rows, p.grid.cols);
        let [right, up, left, down] = &p.prob;
        let mut d = vec![0.0f32; rows * cols];
        d[sx as usize * cols + sy as usize] = 1.0;
        let mut svf = d.clone();
        for _ in 1..horizon {
            let mut n = vec![0.0f32; rows * cols];
            for (s, out) in n.iter_mut().enumerate() {
                let (x, y) = (s / cols, s % cols);
                let terms = [
                    (y > 0).then(|| d[s - 1] * right[s - 1]),
                    (y + 1 < cols).then(|| d[s + 1] * left[s + 1]),
                    (x > 0).then(|| d[s - cols] * up[s - cols]),
                    (x + 1 < rows).then(|| d[s + cols] * down[s + cols]),
                    (y + 1 == cols).then(|| d[s] * right[s]),
                    (y == 0).then(|| d[s] * left[s]),
                    (x + 1 == rows).then(|| d[s] * up[s]),
                    (x == 0).then(|| d[s] * down[s]),
                ];
                let v = terms.into_iter().flatten().fold(0.0, |v, t| v + t);
                *out = if v < FLUSH { 0.0 } else { v };
            }
            d = n;
            svf.iter_mut().zip(&d).for_each(|(a, b)| *a += b);
        }
        svf
    }

    /// Bit for bit the dense definition: narrow, wide and odd grids, starts at the borders and
    /// corners and inside, a spread-out policy (mass everywhere), a peaked one (narrow bands
    /// that move and split) and an MDP's (the mass in one band, flushed far from it), on every
    /// kernel variant this CPU has.
    #[test]
    fn matches_the_dense_definition_bit_for_bit() {
        let mdp = |g: Grid| {
            let r: Vec<f64> = (0..g.len()).map(|s| 0.3 + 0.2 * ((s * 7919) % 13) as f64 / 13.0).collect();
            let cfg = crate::mdp::ValueIterationConfig { tolerance: 1e-6, ..Default::default() };
            let v = crate::mdp::value_iteration(g, &r, &cfg, 20.0).unwrap();
            Policy::from_values(g, &r, &v.value, 0.9, cfg.backup, 20.0).unwrap()
        };
        let grids =
            [Grid { rows: 11, cols: 8 }, Grid { rows: 23, cols: 37 }, Grid::square(80), Grid { rows: 1, cols: 40 }];
        let mut compared = 0;
        for level in crate::simd::available() {
            for g in grids {
                for p in [skewed_policy(g, 0.7), skewed_policy(g, 150.0), mdp(g)] {
                    let (r, c) = (g.rows as i64 - 1, g.cols as i64 - 1);
                    for start in [(0, 0), (r, c), (r / 2, c / 2), (0, c / 2), (r / 2, 0), (r, c / 3)] {
                        for horizon in [1, 2, 57] {
                            let got =
                                crate::simd::with_level(level, || expected_svf(&p, start, horizon)).unwrap().unwrap();
                            let want = dense(&p, start, horizon);
                            let same = got.iter().zip(&want).all(|(a, &b)| a.to_bits() == f64::from(b).to_bits());
                            assert!(same, "{level:?}, {g:?}, start {start:?}, horizon {horizon}");
                            compared += 1;
                        }
                    }
                }
            }
        }
        assert!(compared >= 4 * 3 * 6 * 3, "compared {compared} cases");
    }

    #[test]
    fn demo_svf_counts_points() {
        let g = Grid::square(4);
        let svf = demo_svf(g, &[(1, 1), (1, 2), (1, 1)]).unwrap();
        assert_eq!(svf[g.index((1, 1))], 2.0);
        assert_eq!(svf.iter().sum::<f64>(), 3.0);
        assert!(demo_svf(g, &[(4, 0)]).unwrap_err().to_string().contains("index 0"));
    }
}
