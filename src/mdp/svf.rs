//! State visitation frequencies (the paper's Alg. 1; Ziebart et al. 2008, Alg. 1 forward pass).
//!
//! Expected SVF: `D₀ = δ(start)`, `D_{t+1}(s') = Σ_{s,a: T(s,a) = s'} D_t(s) · π(a|s)`, and
//! `E[SVF] = Σ_{t=0}^{T−1} D_t` over a horizon of `T` time steps (`T − 1` propagations), as the
//! authors' `find_svf` with `T = len(future path)`. Its total mass is exactly `T`. Mass can only
//! spread one cell per step, so each propagation is restricted, row by row, to the cells next
//! to those that hold mass; with the paper's β = 20 most probabilities are exactly zero (or
//! their mass is flushed, below), and the mass stays in a narrow band.
//!
//! The propagation runs in single precision (as the policy's probabilities are stored), and
//! masses below [`FLUSH`] are set to zero after each step: far from the likely paths the mass
//! decays exponentially, and every cell it still reaches widens the rows' spans that the next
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
    // Per row, the columns `lo ..= hi` that hold mass in `d` and in `next` (none: lo > hi), and
    // the rows `(first, last)` outside which every row's span is empty.
    let (mut held, mut stale) = (vec![NONE; g.rows], vec![NONE; g.rows]);
    held[sx] = (sy, sy);
    let (mut held_rows, mut stale_rows) = ((sx, sx), NONE);
    let mut to = vec![NONE; g.rows];
    for t in 1..horizon {
        if held_rows.0 > held_rows.1 {
            break;
        }
        // Mass moves one cell per step: row x can receive it from rows x − 1 and x + 1 in the
        // same columns, and from its own row one column either way. The cells of `next` that
        // still hold mass from two steps ago are updated as well (to zero, if nothing reaches
        // them), which keeps `next` zero outside the cells updated.
        let active =
            (held_rows.0.saturating_sub(1).min(stale_rows.0), (held_rows.1 + 1).min(g.rows - 1).max(stale_rows.1));
        for x in active.0..=active.1 {
            let (lo, hi) = held[x];
            let mut s = if lo <= hi { (lo.saturating_sub(1), (hi + 1).min(g.cols - 1)) } else { NONE };
            for n in [x.wrapping_sub(1), x + 1] {
                if let Some(&(lo, hi)) = held.get(n) {
                    s = (s.0.min(lo), s.1.max(hi));
                }
            }
            to[x] = (s.0.min(stale[x].0), s.1.max(stale[x].1));
        }
        let policy = &policies[(t - 1).min(policies.len() - 1)];
        propagate(&d, &mut next, &mut svf, policy, &to, active, &mut stale);
        stale_rows = (active.0..=active.1)
            .filter(|&x| stale[x].0 <= stale[x].1)
            .fold(NONE, |(first, last), x| (first.min(x), last.max(x)));
        std::mem::swap(&mut held, &mut stale);
        std::mem::swap(&mut held_rows, &mut stale_rows);
        std::mem::swap(&mut d, &mut next);
    }
    Ok(svf.into_iter().map(f64::from).collect())
}

/// An empty span of columns.
const NONE: (usize, usize) = (usize::MAX, 0);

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
    /// One propagation in "pull" form: every cell of row `x` in columns `to[x]` gets
    /// `next(s') = Σ_{(s, a) → s'} d(s) π(a|s)` — from its four neighbours, plus the moves that
    /// stay put at the border — and `svf += next` there. `to` holds, for the rows
    /// `active.0 ..= active.1`, every cell that can receive mass from `d`; the caller keeps
    /// `next` zero elsewhere. Writes the columns of each of those rows of `next` that hold mass
    /// into `held`.
    fn propagate(d: &[f32], next: &mut [f32], svf: &mut [f32], policy: &Policy, to: &[(usize, usize)], active: (usize, usize), held: &mut [(usize, usize)]) -> () {
        let g = policy.grid;
        let (rows, cols) = (g.rows, g.cols);
        let [right, up, left, down] = &policy.prob;
        for x in active.0..=active.1 {
            let (y0, y1) = to[x];
            if y0 > y1 {
                held[x] = NONE;
                continue;
            }
            let row = x * cols;
            // A border cell: from its on-grid neighbours, plus the moves that stay put.
            let cell = |y: usize| -> f32 { border_cell(d, policy, x, y) };
            // Columns away from the left and right borders, and rows away from the top and
            // bottom, take the vectorised path.
            let (lo, hi) = (y0.max(1), y1.min(cols - 2) + 1);
            if x > 0 && x + 1 < rows && lo < hi && cols >= LANES + 2 {
                // Whole vectors from `lo`; one that would pass the last interior column is
                // moved back, and its lanes that an earlier vector covered (same `next`, so
                // stored again harmlessly) are not added to `svf` twice. Lanes outside `to[x]`
                // pull zero mass, and `next` is zero there already.
                let ld = |v: &[f32], at: usize| -> [f32; LANES] { v[at..at + LANES].try_into().expect("LANES values") };
                for start in (lo..hi).step_by(LANES) {
                    let at = start.min(cols - 1 - LANES);
                    let (skip, i) = (start - at, row + at);
                    let (fr, pr) = (ld(d, i - 1), ld(right, i - 1));
                    let (fl, pl) = (ld(d, i + 1), ld(left, i + 1));
                    let (fu, pu) = (ld(d, i - cols), ld(up, i - cols));
                    let (fd, pd) = (ld(d, i + cols), ld(down, i + cols));
                    let out: &mut [f32; LANES] = (&mut next[i..i + LANES]).try_into().expect("LANES values");
                    let acc: &mut [f32; LANES] = (&mut svf[i..i + LANES]).try_into().expect("LANES values");
                    for l in 0..LANES {
                        let v = fr[l] * pr[l] + fl[l] * pl[l] + fu[l] * pu[l] + fd[l] * pd[l];
                        let v = if v < FLUSH { 0.0 } else { v };
                        out[l] = v;
                        acc[l] += if l < skip { 0.0 } else { v };
                    }
                }
                for y in (y0..lo).chain(hi..=y1) {
                    let v = cell(y);
                    next[row + y] = v;
                    svf[row + y] += v;
                }
            } else {
                for y in y0..=y1 {
                    let v = cell(y);
                    next[row + y] = v;
                    svf[row + y] += v;
                }
            }
            let seg = &next[row + y0..=row + y1];
            held[x] = match (seg.iter().position(|&v| v != 0.0), seg.iter().rposition(|&v| v != 0.0)) {
                (Some(a), Some(b)) => (y0 + a, y0 + b),
                _ => NONE,
            };
        }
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

    #[test]
    fn demo_svf_counts_points() {
        let g = Grid::square(4);
        let svf = demo_svf(g, &[(1, 1), (1, 2), (1, 1)]).unwrap();
        assert_eq!(svf[g.index((1, 1))], 2.0);
        assert_eq!(svf.iter().sum::<f64>(), 3.0);
        assert!(demo_svf(g, &[(4, 0)]).unwrap_err().to_string().contains("index 0"));
    }
}
