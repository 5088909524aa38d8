//! Calibration of a forecast distribution: when it says 80%, is it right 80% of the time?
//!
//! A grid-policy forecaster (max-ent IRL, BC, the EKF's per-step policies, random) predicts a
//! distribution over futures; its expected state visitation `E[SVF]` (Alg. 1's forward pass,
//! [`crate::mdp::svf`]) over the future's horizon says where it expects the vehicle. For each
//! nominal level `p` in [`LEVELS`] the **p-region** is the highest-density region holding `p`
//! of that mass: the cells whose mass is at least the largest threshold `t` with
//! `Σ_{v(s) ≥ t} v(s) ≥ p · Σ v` (cells of equal mass enter together, so the region does not
//! depend on cell order). Per sample we record
//!
//! * the share of the demonstrated future's points (after its first, the vehicle's cell, which
//!   every forecast starts from) that lie in the p-region, and whether its final cell does;
//! * the region's area, m² — a forecast can cover everything by spreading, so coverage is read
//!   beside the area it took;
//! * the log-likelihood of the final cell under the visitation normalised to a distribution
//!   (a proper score of where the vehicle ends up; `−∞` where the forecast gave it no mass,
//!   counted rather than averaged).
//!
//! Averaged over samples, observed coverage against `p` is the reliability plot: on the
//! diagonal a forecast is calibrated, below it over-confident, above it too diffuse.

use crate::error::{Error, Result};
use crate::mdp::grid::{Cell, Grid};
use crate::plot::{draw_text, Chart};
use crate::viz::Image;
use serde::{Deserialize, Serialize};

/// The nominal levels scored.
pub const LEVELS: [f64; 4] = [0.5, 0.8, 0.9, 0.95];

/// The index in [`LEVELS`] of p = 0.8, the level the tables show alone.
pub const AT_80: usize = 1;
const _: () = assert!(LEVELS[AT_80] == 0.8);

/// One sample's calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Per level of [`LEVELS`], the share of future points inside the p-region.
    pub coverage: Vec<f64>,
    /// Per level, whether the final cell is inside the p-region.
    pub final_inside: Vec<bool>,
    /// Per level, the p-region's area, m².
    pub area_m2: Vec<f64>,
    /// `ln` of the normalised visitation at the final cell (`−∞`, `null` in JSON, without mass).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub final_log_lik: f64,
}

/// The calibration of `visitation` (expected visitation counts over `grid`, row-major) against
/// the demonstrated `future` path; `cell_m2` is one cell's area. `source` names the sample.
pub fn calibration(visitation: &[f64], future: &[Cell], grid: Grid, cell_m2: f64, source: &str) -> Result<Calibration> {
    if visitation.len() != grid.len() {
        return Err(Error::invalid(source, format!("visitation has {} cells, grid {}", visitation.len(), grid.len())));
    }
    if let Some(k) = visitation.iter().position(|v| !v.is_finite() || *v < 0.0) {
        return Err(Error::invalid(
            source,
            format!("visitation at cell {k} is {} (must be finite, ≥ 0)", visitation[k]),
        ));
    }
    let total: f64 = visitation.iter().sum();
    if total <= 0.0 {
        return Err(Error::invalid(source, "the forecast's visitation has no mass"));
    }
    let (first, rest) = future.split_first().ok_or_else(|| Error::invalid(source, "empty future path"))?;
    let last = *future.last().unwrap_or(first);
    for &c in future {
        if !grid.contains(c) {
            return Err(Error::invalid(source, format!("future cell {c:?} is outside the grid")));
        }
    }
    let mut sorted = visitation.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let points = if rest.is_empty() { future } else { rest };
    let (mut coverage, mut final_inside, mut area_m2) = (Vec::new(), Vec::new(), Vec::new());
    for p in LEVELS {
        // The threshold: the mass of the cell at which the running sum (by decreasing mass)
        // first reaches p of the total; p < 1, so it is positive.
        let mut acc = 0.0;
        let t = sorted.iter().copied().find(|&v| {
            acc += v;
            acc >= p * total
        });
        let t = t.unwrap_or(sorted[sorted.len() - 1]);
        let inside = |c: Cell| visitation[grid.index(c)] >= t;
        coverage.push(points.iter().filter(|&&c| inside(c)).count() as f64 / points.len() as f64);
        final_inside.push(inside(last));
        area_m2.push(visitation.iter().filter(|&&v| v >= t).count() as f64 * cell_m2);
    }
    let final_log_lik = (visitation[grid.index(last)] / total).ln();
    Ok(Calibration { coverage, final_inside, area_m2, final_log_lik })
}

/// Okabe–Ito colours (distinguishable with colour-blindness), one per method in turn.
const PALETTE: [[u8; 3]; 7] =
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233], [0, 0, 0]];

/// The reliability plot: per method (name, mean coverage per level of [`LEVELS`]) the observed
/// coverage against the nominal level, over the grey diagonal of perfect calibration, with a
/// legend beneath.
pub fn reliability_figure(methods: &[(String, Vec<f64>)]) -> Image {
    let diagonal = vec![(0.0, 0.0), (1.0, 1.0)];
    let mut chart = Chart::new("observed coverage vs nominal level p", "p").line(diagonal, [170, 170, 170]);
    for (i, (_, coverage)) in methods.iter().enumerate() {
        let points = LEVELS.iter().copied().zip(coverage.iter().copied()).collect();
        chart = chart.line(points, PALETTE[i % PALETTE.len()]);
    }
    let (width, plot_height, line) = (420, 320, 10);
    let mut img = Image::new(width, plot_height + line * methods.len() + 6, [255, 255, 255]);
    img.blit(&chart.render(width, plot_height), 0, 0);
    for (i, (name, _)) in methods.iter().enumerate() {
        draw_text(&mut img, plot_height + 3 + i * line, 8, &format!("- {name}"), PALETTE[i % PALETTE.len()]);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snake(g: Grid) -> Vec<Cell> {
        (0..g.rows as i64)
            .flat_map(|x| {
                let ys: Vec<i64> =
                    if x % 2 == 0 { (0..g.cols as i64).collect() } else { (0..g.cols as i64).rev().collect() };
                ys.into_iter().map(move |y| (x, y))
            })
            .collect()
    }

    #[test]
    fn mass_spread_evenly_on_the_demonstration_covers_it_at_every_level_with_its_area() {
        let g = Grid::square(6);
        let future = [(2, 2), (2, 3), (3, 3), (3, 4)];
        let mut v = vec![0.0; g.len()];
        for &c in &future {
            v[g.index(c)] += 1.0;
        }
        let c = calibration(&v, &future, g, 1.0, "t").unwrap();
        assert_eq!(c.coverage, vec![1.0; 4]);
        assert_eq!(c.final_inside, vec![true; 4]);
        assert_eq!(c.area_m2, vec![4.0; 4]);
        assert!((c.final_log_lik - 0.25f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn a_uniform_forecasts_coverage_equals_its_area_share() {
        let g = Grid::square(10);
        let future = snake(g);
        let everywhere = calibration(&vec![1.0; g.len()], &future, g, 2.0, "t").unwrap();
        assert_eq!((everywhere.coverage, everywhere.area_m2), (vec![1.0; 4], vec![200.0; 4]));
        // Uniform over the rows x < 5: half the area, and half of a path that fills the grid
        // (its first point, in that half, is not scored).
        let half: Vec<f64> = (0..g.len()).map(|k| if g.cell(k).0 < 5 { 1.0 } else { 0.0 }).collect();
        let c = calibration(&half, &future, g, 1.0, "t").unwrap();
        assert_eq!(c.area_m2, vec![50.0; 4]);
        assert!(c.coverage.iter().all(|&x| (x - 49.0 / 99.0).abs() < 1e-12), "{:?}", c.coverage);
        assert_eq!(c.final_inside, vec![false; 4]);
        assert_eq!(c.final_log_lik, f64::NEG_INFINITY);
        assert!((everywhere.final_log_lik + (g.len() as f64).ln()).abs() < 1e-12);
    }

    #[test]
    fn a_confident_miss_covers_nothing_and_its_final_cell_has_no_likelihood() {
        let g = Grid::square(6);
        let mut v = vec![0.0; g.len()];
        v[g.index((0, 0))] = 5.0;
        let c = calibration(&v, &[(3, 3), (3, 4), (4, 4)], g, 1.0, "t").unwrap();
        assert_eq!(c.coverage, vec![0.0; 4]);
        assert_eq!(c.area_m2, vec![1.0; 4]);
        assert_eq!(c.final_log_lik, f64::NEG_INFINITY);
    }

    #[test]
    fn bad_input_is_named() {
        let g = Grid::square(3);
        let mut v = vec![1.0; 9];
        v[4] = f64::NAN;
        let e = calibration(&v, &[(1, 1)], g, 1.0, "s.mat").unwrap_err().to_string();
        assert!(e.contains("s.mat") && e.contains("cell 4"), "{e}");
        let e = calibration(&[1.0; 9], &[(1, 1), (5, 5)], g, 1.0, "s.mat").unwrap_err().to_string();
        assert!(e.contains("outside"), "{e}");
    }
}
