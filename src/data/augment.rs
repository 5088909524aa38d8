//! Online rotation augmentation (the paper's §4.1: headings in the data are far from uniform).
//!
//! A sample is rotated about the vehicle's cell `(H/2, W/2)`, which therefore stays the
//! future's first cell:
//!
//! * [`Rotation::Rot90`]: an exact rotation by a multiple of 90°. Cells are permuted exactly;
//!   because the grid is even-sized and the vehicle is not at its geometric centre, one row
//!   and one column enter from outside and are filled by reflecting the map at its edge.
//! * [`Rotation::Any`]: an arbitrary angle. The maps are resampled bilinearly (nearest cell for
//!   the ground-truth class and cost maps), with the border reflected as for 90° turns; the
//!   paths are rotated as polylines through the cell centres and re-rasterised into
//!   4-connected cell paths (every cell a segment passes through, splitting diagonal steps
//!   through the cell the segment actually crosses).
//!
//! Either way a future path that leaves the grid is cut at its first cell outside, and the
//! past keeps its part inside that ends next to the vehicle.
//!
//! The default is no rotation, as the authors trained: their `OffroadLoader` imports
//! scikit-image's `rotate` but never calls it, and their `train.py` rotates nothing either.
//! Rotation is this project's option (its effect is in the README's ablations).

use super::sample::{Sample, TimedPath};
use crate::error::{Error, Result};
use crate::mdp::grid::{Cell, Grid};
use crate::tensor::Tensor;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Which rotations augmentation draws from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rotation {
    /// No augmentation (default).
    #[default]
    None,
    /// A uniformly drawn multiple of 90°.
    Rot90,
    /// A uniformly drawn angle in [0°, 360°).
    Any,
}

/// Rotates a sample by `quarter_turns · 90° + degrees` (only one of the two is non-zero).
fn rotate(sample: &Sample, quarter_turns: u32, degrees: f64) -> Result<Sample> {
    let g = sample.grid();
    let (cx, cy) = (g.rows as f64 / 2.0, g.cols as f64 / 2.0);
    let theta = (quarter_turns as f64 * 90.0 + degrees).to_radians();
    let (s, c) = theta.sin_cos();
    // Forward map of a point (x, y) about the centre; cells are (row, column) as everywhere.
    let fwd = |x: f64, y: f64| (cx + c * (x - cx) - s * (y - cy), cy + s * (x - cx) + c * (y - cy));
    let inv = |x: f64, y: f64| (cx + c * (x - cx) + s * (y - cy), cy - s * (x - cx) + c * (y - cy));
    let exact = quarter_turns > 0 && degrees == 0.0;
    let resample = |plane: &[f32], nearest: bool| -> Vec<f32> {
        let at = |x: i64, y: i64| {
            let x = reflect_index(x, g.rows);
            let y = reflect_index(y, g.cols);
            plane[x * g.cols + y]
        };
        let mut out = vec![0.0; g.len()];
        for (i, o) in out.iter_mut().enumerate() {
            let (sx, sy) = inv((i / g.cols) as f64, (i % g.cols) as f64);
            *o = if exact || nearest {
                at(sx.round() as i64, sy.round() as i64)
            } else {
                let (x0, y0) = (sx.floor(), sy.floor());
                let (fx, fy) = ((sx - x0) as f32, (sy - y0) as f32);
                let (xa, ya) = (x0 as i64, y0 as i64);
                (1.0 - fx) * ((1.0 - fy) * at(xa, ya) + fy * at(xa, ya + 1))
                    + fx * ((1.0 - fy) * at(xa + 1, ya) + fy * at(xa + 1, ya + 1))
            };
        }
        out
    };
    let hw = g.len();
    let mut feat = Vec::with_capacity(sample.feat.len());
    for ch in sample.feat.data().chunks(hw) {
        feat.extend(resample(ch, false));
    }
    let map = |m: &Option<Vec<f32>>| m.as_ref().map(|v| resample(v, true));
    // Rotate past + future as one polyline so that the raster stays 4-connected through the
    // vehicle's cell, then split it there again.
    let pts: Vec<((f64, f64), f64)> = sample
        .past
        .cells
        .iter()
        .zip(&sample.past.times)
        .chain(sample.future.cells.iter().zip(&sample.future.times))
        .map(|(&(x, y), &t)| (fwd(x as f64, y as f64), t))
        .collect();
    let (cells, times, owner) = rasterise(&pts);
    let start = sample.past.cells.len();
    // The future starts where the walk towards the future's first point ends.
    let split = owner
        .iter()
        .rposition(|&o| o == start)
        .ok_or_else(|| Error::invalid("rotation", "the future path vanished"))?;
    let centre = (g.rows as i64 / 2, g.cols as i64 / 2);
    if cells[split] != centre {
        return Err(Error::invalid("rotation", format!("the future no longer starts at {centre:?}")));
    }
    let inside = |c: &Cell| g.contains(*c);
    let fut_len = cells[split..].iter().take_while(|c| inside(c)).count();
    let past_start = split - cells[..split].iter().rev().take_while(|c| inside(c)).count();
    Ok(Sample {
        source: sample.source.clone(),
        feat: Tensor::from_vec(sample.feat.shape(), feat)?,
        past: TimedPath { cells: cells[past_start..split].to_vec(), times: times[past_start..split].to_vec() },
        future: TimedPath {
            cells: cells[split..split + fut_len].to_vec(),
            times: times[split..split + fut_len].to_vec(),
        },
        cover: map(&sample.cover),
        cost: map(&sample.cost),
    })
}

/// Mirror index into `0..n` (reflection without repeating the edge).
fn reflect_index(i: i64, n: usize) -> usize {
    let n = n as i64;
    let period = 2 * (n - 1).max(1);
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - m }) as usize
}

/// Cells a polyline passes through, 4-connected, with the time and the index of the polyline
/// point each cell belongs to (a cell belongs to the segment's end point).
fn rasterise(pts: &[((f64, f64), f64)]) -> (Vec<Cell>, Vec<f64>, Vec<usize>) {
    let round = |p: (f64, f64)| (p.0.round() as i64, p.1.round() as i64);
    let mut cells = vec![round(pts[0].0)];
    let mut times = vec![pts[0].1];
    let mut owner = vec![0];
    for (k, w) in pts.windows(2).enumerate() {
        let ((a, _), (b, tb)) = (w[0], w[1]);
        let target = round(b);
        // Walk cell by cell along the segment: step along the axis whose cell boundary the
        // segment crosses first (a 4-connected supercover).
        let mut cur = *cells.last().expect("non-empty");
        let mut guard = 0;
        while cur != target && guard < 1000 {
            guard += 1;
            let (dx, dy) = (target.0 - cur.0, target.1 - cur.1);
            let step_x = if dx == 0 {
                false
            } else if dy == 0 {
                true
            } else {
                // Parameter along the segment at which it leaves the current cell in x and in y.
                let dir = (b.0 - a.0, b.1 - a.1);
                let tx = ((cur.0 as f64 + 0.5 * dx.signum() as f64) - a.0) / dir.0;
                let ty = ((cur.1 as f64 + 0.5 * dy.signum() as f64) - a.1) / dir.1;
                tx <= ty
            };
            cur = if step_x { (cur.0 + dx.signum(), cur.1) } else { (cur.0, cur.1 + dy.signum()) };
            cells.push(cur);
            times.push(tb);
            owner.push(k + 1);
        }
    }
    (cells, times, owner)
}

/// Draws a rotation from `rotation` and applies it.
pub fn augment<R: Rng>(sample: &Sample, rotation: Rotation, rng: &mut R) -> Result<Sample> {
    match rotation {
        Rotation::None => Ok(sample.clone()),
        Rotation::Rot90 => match rng.random_range(0..4u32) {
            0 => Ok(sample.clone()),
            q => rotate(sample, q, 0.0),
        },
        Rotation::Any => rotate(sample, 0, rng.random_range(0.0..360.0)),
    }
}

/// Rotates by an exact multiple of 90° (`quarter_turns` counter-clockwise in (x, y)).
pub fn rotate90(sample: &Sample, quarter_turns: u32) -> Result<Sample> {
    if quarter_turns.is_multiple_of(4) {
        return Ok(sample.clone());
    }
    rotate(sample, quarter_turns % 4, 0.0)
}

/// Rotates by an arbitrary angle in degrees.
pub fn rotate_degrees(sample: &Sample, degrees: f64) -> Result<Sample> {
    rotate(sample, 0, degrees)
}

/// Checks the invariants every augmented sample must keep.
pub fn check(sample: &Sample) -> Result<()> {
    let g: Grid = sample.grid();
    let src = sample.source.display().to_string();
    g.check_path(&sample.future.cells, &src)?;
    let centre = (g.rows as i64 / 2, g.cols as i64 / 2);
    if sample.future.cells[0] != centre {
        return Err(Error::invalid(format!("augmented {src}"), "the future does not start at the centre"));
    }
    if let Some(&last) = sample.past.cells.last() {
        if Grid::action_between(last, centre).is_none() {
            return Err(Error::invalid(format!("augmented {src}"), "the past does not end next to the centre"));
        }
        g.check_path(&sample.past.cells, &src)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A sample whose past comes from the top along a row, and whose future curves right.
    fn sample(g: usize) -> Sample {
        let n = g * g;
        let feat: Vec<f32> = (0..5 * n).map(|i| ((i * 37) % 101) as f32).collect();
        let c = g as i64 / 2;
        let past: Vec<Cell> = (1..=10).rev().map(|k| (c - k, c)).collect();
        let mut future: Vec<Cell> = (0..8).map(|k| (c + k, c)).collect();
        future.extend((1..6).map(|k| (c + 7, c + k)));
        let times = |p: &[Cell]| (0..p.len()).map(|i| i as f64 * 0.1).collect();
        Sample {
            source: PathBuf::from("test.mat"),
            feat: Tensor::from_vec(&[5, g, g], feat).unwrap(),
            past: TimedPath { times: times(&past), cells: past },
            future: TimedPath { times: times(&future), cells: future },
            cover: Some((0..n).map(|i| (i % 7) as f32).collect()),
            cost: None,
        }
    }

    #[test]
    fn quarter_turns_permute_cells_and_turn_headings() {
        let s = sample(20);
        let r = rotate90(&s, 1).unwrap();
        check(&r).unwrap();
        // A step of +x becomes a step of +y.
        assert_eq!(r.future.cells[1], (10, 11));
        assert_eq!(r.future.cells.len(), s.future.cells.len());
        // Turning back restores every cell except the row and column that entered by reflection.
        let back = rotate90(&r, 3).unwrap();
        assert_eq!(back.future.cells, s.future.cells);
        assert_eq!(back.past.cells, s.past.cells);
        for ch in 0..5 {
            for x in 1..20 {
                for y in 1..20 {
                    let i = (ch * 20 + x) * 20 + y;
                    assert_eq!(back.feat.data()[i], s.feat.data()[i], "channel {ch} cell ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn any_angle_keeps_the_start_and_4_connectivity() {
        let s = sample(40);
        let mut rng = crate::rng::stream(3, "augment-test", 0);
        let mut turned = 0;
        for _ in 0..200 {
            let r = augment(&s, Rotation::Any, &mut rng).unwrap();
            check(&r).unwrap();
            assert!(r.future.cells.len() >= s.future.cells.len() - 2);
            turned += usize::from(r.future.cells != s.future.cells);
            // Values are interpolated between existing ones: the range cannot grow.
            let (lo, hi) = (0.0, 100.0);
            assert!(r.feat.data().iter().all(|&v| (lo..=hi).contains(&v)));
        }
        assert!(turned > 150);
        let same = rotate_degrees(&s, 0.0).unwrap();
        assert_eq!(same.feat, s.feat);
        assert_eq!(same.future.cells, s.future.cells);
    }

    #[test]
    fn reflection_indices_mirror_without_repeating_the_edge() {
        assert_eq!(reflect_index(-1, 5), 1);
        assert_eq!(reflect_index(5, 5), 3);
        assert_eq!(reflect_index(2, 5), 2);
    }
}
