//! The network input, computed as the authors' loader computes it (`OffroadLoader.__getitem__`
//! and `demo.py`; the paper's §3.2 "kinematic features").
//!
//! Ten channels on the `H × W` grid:
//!
//! | ch | content |
//! | --- | --- |
//! | 0 | max height, normalised by the sample's own mean and population standard deviation |
//! | 1–4 | height variance, mean red, green, blue, normalised with a [`Normalisation`] (the training set's mean/std, `data_mean_std.mat`) |
//! | 5 | curvature `κ = 10 · sign / r` of a least-squares circle fit to the past path (constant map) |
//! | 6, 7 | `vx, vy = (last − first past cell) / (H/2)` in `x` and `y` (constant maps) |
//! | 8, 9 | `(x − H/2) / (H/2)` and `(y − W/2) / (W/2)`: the position layers |
//!
//! The circle fit minimises `Σᵢ (rᵢ(c) − mean r(c))²` over the centre `c`, the objective of the
//! authors' `leastsq_circle` (`scipy.optimize.leastsq`), by Levenberg–Marquardt with the
//! analytic Jacobian. **Deviation:** scipy starts at the centroid, which for a straight or
//! symmetric path is a saddle point where it stays, reporting `r` = the mean distance to the
//! centroid — a large spurious κ for a straight path. We start at the algebraic (Kåsa) circle
//! instead, which lies in the same basin for curved paths and does not exist for collinear
//! ones. The sign is `sign(θ_first − θ_last)` with `θ = atan2(y − y_c, x − x_c)` (the authors'
//! `calc_sign`). A (nearly) straight past path has no finite best circle: κ is then 0 (never
//! NaN), as for a past path with fewer than three distinct cells. A flat height map (zero
//! spread) normalises to 0.
//!
//! Two documented options go beyond the authors' rule: [`CurvatureSign::Turn`] takes the sign
//! from the turning direction of the path (cross product of the first and last chords), which
//! does not flip when the arc crosses `atan2`'s branch cut at ±π as `calc_sign` does; and
//! [`FeatureConfig::drop`] zeroes groups of kinematic channels for ablations.

use super::mat::{write_mat, MatFile, MatVar};
use super::sample::{Sample, ENV_CHANNELS};
use crate::error::{Error, Result};
use crate::mdp::grid::Cell;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Channels of the network input.
pub const INPUT_CHANNELS: usize = 10;

/// What each input channel holds, in order.
pub const INPUT_CHANNEL_NAMES: [&str; INPUT_CHANNELS] = [
    "max height",
    "height variance",
    "mean red",
    "mean green",
    "mean blue",
    "curvature κ",
    "velocity vx",
    "velocity vy",
    "row position",
    "column position",
];

/// Global mean and standard deviation of the variance and colour channels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// `(mean, std)` of height variance.
    pub variance: (f64, f64),
    /// `(mean, std)` of mean red.
    pub red: (f64, f64),
    /// `(mean, std)` of mean green.
    pub green: (f64, f64),
    /// `(mean, std)` of mean blue.
    pub blue: (f64, f64),
}

const STAT_NAMES: [&str; 4] = ["variance", "red", "green", "blue"];

impl Normalisation {
    fn pairs(&self) -> [(f64, f64); 4] {
        [self.variance, self.red, self.green, self.blue]
    }

    /// Reads a `data_mean_std.mat` file (float32 1×1 `<channel>_mean` / `<channel>_std`).
    pub fn read(path: &Path) -> Result<Self> {
        Normalisation::from_mat(&MatFile::read(path)?)
    }

    /// The normalisation a parsed `data_mean_std.mat` holds (its `path` names it in errors).
    pub fn from_mat(mat: &MatFile) -> Result<Self> {
        let path = mat.path.as_path();
        let mut vals = [(0.0, 0.0); 4];
        for (slot, name) in vals.iter_mut().zip(STAT_NAMES) {
            let get = |suffix: &str| -> Result<f64> {
                let var_name = format!("{name}_{suffix}");
                let v = mat.get_shaped(&var_name, &[1, 1])?.to_f64_vec()[0];
                if !v.is_finite() || (suffix == "std" && v <= 0.0) {
                    return Err(Error::format(path, var_name, format!("{v} is not a usable value")));
                }
                Ok(v)
            };
            *slot = (get("mean")?, get("std")?);
        }
        Ok(Normalisation { variance: vals[0], red: vals[1], green: vals[2], blue: vals[3] })
    }

    /// Writes the same layout as the authors' file, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let vars: Vec<MatVar> = STAT_NAMES
            .iter()
            .zip(self.pairs())
            .flat_map(|(n, (m, s))| {
                [
                    MatVar::f32(format!("{n}_mean"), &[1, 1], vec![m as f32]),
                    MatVar::f32(format!("{n}_std"), &[1, 1], vec![s as f32]),
                ]
            })
            .collect();
        write_mat(path, &vars)
    }
}

/// What to do with NaN cells (LiDAR gaps) in the environment channels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NanPolicy {
    /// Refuse the sample, naming the file, channel and cell (default).
    #[default]
    Error,
    /// Replace each NaN by the mean of the finite cells of its channel in that sample.
    FillMean,
}

/// How the sign of κ is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurvatureSign {
    /// `sign(θ_first − θ_last)` around the fitted centre (the authors' `calc_sign`).
    #[default]
    Authors,
    /// The turning direction of the path, matching the authors' sign where theirs is right.
    Turn,
}

/// A group of kinematic channels, for ablations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KinematicGroup {
    /// Channel 5.
    Curvature,
    /// Channels 6 and 7.
    Velocity,
    /// Channels 8 and 9.
    Position,
}

/// Feature-pipeline settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeatureConfig {
    /// NaN handling (default `error`).
    pub nan: NanPolicy,
    /// Sign rule for κ (default `authors`).
    pub curvature_sign: CurvatureSign,
    /// Kinematic channel groups set to zero (default none).
    pub drop: Vec<KinematicGroup>,
}

/// The kinematic summary of a past path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Kinematics {
    /// Signed, scaled curvature `10 · sign / r`.
    pub kappa: f64,
    /// `(last − first).x / (H/2)`.
    pub vx: f64,
    /// `(last − first).y / (W/2)`.
    pub vy: f64,
}

/// The algebraic (Kåsa) circle: least squares of `x² + y² + Dx + Ey + F = 0`, in coordinates
/// centred on the centroid and scaled to unit spread. `None` for (nearly) collinear points.
fn algebraic_circle(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = pts.len() as f64;
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let scale = (pts.iter().map(|p| (p.0 - mx).powi(2) + (p.1 - my).powi(2)).sum::<f64>() / n).sqrt();
    if scale <= 0.0 {
        return None;
    }
    // Normal equations AᵀA·[D, E, F] = Aᵀb with rows [u, v, 1] and b = −(u² + v²).
    let mut m = [[0.0f64; 4]; 3];
    for p in pts {
        let (u, v) = ((p.0 - mx) / scale, (p.1 - my) / scale);
        let row = [u, v, 1.0];
        let b = -(u * u + v * v);
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            m[i][3] += row[i] * b;
        }
    }
    // Gaussian elimination with partial pivoting; a tiny pivot means collinear points.
    for col in 0..3 {
        let piv = (col..3).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        m.swap(col, piv);
        if m[col][col].abs() < 1e-9 * n {
            return None;
        }
        let pivot_row = m[col];
        for (r, row) in m.iter_mut().enumerate() {
            if r != col {
                let f = row[col] / pivot_row[col];
                row.iter_mut().zip(&pivot_row).skip(col).for_each(|(v, &p)| *v -= f * p);
            }
        }
    }
    let (d, e) = (m[0][3] / m[0][0], m[1][3] / m[1][1]);
    Some((mx - d / 2.0 * scale, my - e / 2.0 * scale))
}

/// Fit of a circle to points minimising the spread of the radii (the authors' objective),
/// started at the algebraic circle. Returns the centre and the mean radius, or `None` when
/// there is no finite circle.
pub fn fit_circle(pts: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    let n = pts.len() as f64;
    let cost_and_parts = |c: (f64, f64)| {
        let r: Vec<f64> = pts.iter().map(|p| ((p.0 - c.0).powi(2) + (p.1 - c.1).powi(2)).sqrt()).collect();
        let mean = r.iter().sum::<f64>() / n;
        let cost: f64 = r.iter().map(|ri| (ri - mean).powi(2)).sum();
        (cost, r, mean)
    };
    let mut c = algebraic_circle(pts)?;
    let (mut cost, mut r, mut mean) = cost_and_parts(c);
    let mut lambda = 1e-3;
    for _ in 0..500 {
        // Residual fᵢ = rᵢ − r̄; Jacobian rows uᵢ − ū with uᵢ = (c − pᵢ) / rᵢ.
        let u: Vec<(f64, f64)> = pts
            .iter()
            .zip(&r)
            .map(|(p, &ri)| if ri > 1e-12 { ((c.0 - p.0) / ri, (c.1 - p.1) / ri) } else { (0.0, 0.0) })
            .collect();
        let ub = (u.iter().map(|v| v.0).sum::<f64>() / n, u.iter().map(|v| v.1).sum::<f64>() / n);
        let (mut a11, mut a12, mut a22, mut g1, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (v, &ri) in u.iter().zip(&r) {
            let (j1, j2, f) = (v.0 - ub.0, v.1 - ub.1, ri - mean);
            a11 += j1 * j1;
            a12 += j1 * j2;
            a22 += j2 * j2;
            g1 += j1 * f;
            g2 += j2 * f;
        }
        let mut improved = false;
        while lambda < 1e12 {
            let (b11, b22) = (a11 * (1.0 + lambda), a22 * (1.0 + lambda));
            let det = b11 * b22 - a12 * a12;
            if det.abs() < 1e-300 {
                lambda *= 10.0;
                continue;
            }
            let d = ((-g1 * b22 + g2 * a12) / det, (-b11 * g2 + a12 * g1) / det);
            let trial = (c.0 + d.0, c.1 + d.1);
            let (tc, tr, tm) = cost_and_parts(trial);
            if tc < cost {
                let converged =
                    (cost - tc) <= 1e-15 * cost.max(1e-300) || d.0.hypot(d.1) <= 1e-12 * (1.0 + c.0.hypot(c.1));
                c = trial;
                (cost, r, mean) = (tc, tr, tm);
                lambda = (lambda / 10.0).max(1e-12);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (mean.is_finite() && mean > 0.0 && c.0.is_finite() && c.1.is_finite()).then_some((c.0, c.1, mean))
}

/// Largest radius (in cells) still treated as a circle; beyond it κ is 0.
const MAX_RADIUS: f64 = 1e6;

/// The kinematic summary of a past path on an `rows × cols` grid.
pub fn kinematics(past: &[Cell], rows: usize, cols: usize, sign_rule: CurvatureSign) -> Kinematics {
    let first = past.first().copied().unwrap_or((0, 0));
    let last = past.last().copied().unwrap_or((0, 0));
    let (hx, hy) = (rows as f64 / 2.0, cols as f64 / 2.0);
    let vx = (last.0 - first.0) as f64 / hx;
    let vy = (last.1 - first.1) as f64 / hy;
    let pts: Vec<(f64, f64)> = past.iter().map(|&(x, y)| (x as f64, y as f64)).collect();
    let mut distinct = past.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    let kappa = match (distinct.len() >= 3).then(|| fit_circle(&pts)).flatten() {
        Some((xc, yc, r)) if r < MAX_RADIUS => {
            let sign = match sign_rule {
                CurvatureSign::Authors => {
                    let t1 = (pts[0].1 - yc).atan2(pts[0].0 - xc);
                    let t2 = (pts[pts.len() - 1].1 - yc).atan2(pts[pts.len() - 1].0 - xc);
                    signum0(t1 - t2)
                }
                CurvatureSign::Turn => {
                    // θ decreases (authors' positive sign) when the path turns clockwise in
                    // (x, y): the cross product of radius and direction is then negative.
                    let (p0, p1) = (pts[0], pts[pts.len() - 1]);
                    let cross = (p0.0 - xc) * (p1.1 - yc) - (p0.1 - yc) * (p1.0 - xc);
                    -signum0(cross)
                }
            };
            10.0 * sign / r
        }
        _ => 0.0,
    };
    Kinematics { kappa, vx, vy }
}

/// `np.sign`: −1, 0 or +1.
fn signum0(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The ten input channels of one sample.
pub fn input_channels(sample: &Sample, norm: &Normalisation, cfg: &FeatureConfig) -> Result<(Tensor<f32>, Kinematics)> {
    let g = sample.grid();
    let (rows, cols) = (g.rows, g.cols);
    let hw = rows * cols;
    let mut env: Vec<f64> = sample.feat.data().iter().map(|&v| v as f64).collect();
    for c in 0..ENV_CHANNELS {
        let plane = &mut env[c * hw..(c + 1) * hw];
        if let Some(i) = plane.iter().position(|v| v.is_nan()) {
            match cfg.nan {
                NanPolicy::Error => {
                    return Err(Error::invalid(
                        format!("feature map in {}", sample.source.display()),
                        format!(
                            "channel {c} has NaN at cell ({}, {}) (use the fill option for LiDAR gaps)",
                            i / cols,
                            i % cols
                        ),
                    ))
                }
                NanPolicy::FillMean => {
                    let finite: Vec<f64> = plane.iter().copied().filter(|v| v.is_finite()).collect();
                    if finite.is_empty() {
                        return Err(Error::invalid(
                            format!("feature map in {}", sample.source.display()),
                            format!("channel {c} has no finite cell"),
                        ));
                    }
                    let m = finite.iter().sum::<f64>() / finite.len() as f64;
                    plane.iter_mut().filter(|v| v.is_nan()).for_each(|v| *v = m);
                }
            }
        }
        if let Some(i) = plane.iter().position(|v| v.is_infinite()) {
            return Err(Error::invalid(
                format!("feature map in {}", sample.source.display()),
                format!("channel {c} is infinite at cell ({}, {})", i / cols, i % cols),
            ));
        }
    }
    let mut out = vec![0.0f32; INPUT_CHANNELS * hw];
    // Channel 0: per-sample standardisation of max height (population std).
    let h = &env[..hw];
    let mean = h.iter().sum::<f64>() / hw as f64;
    let std = (h.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / hw as f64).sqrt();
    for (o, &v) in out[..hw].iter_mut().zip(h) {
        *o = if std > 0.0 { ((v - mean) / std) as f32 } else { 0.0 };
    }
    for (k, (m, s)) in norm.pairs().into_iter().enumerate() {
        let c = k + 1;
        for (o, &v) in out[c * hw..(c + 1) * hw].iter_mut().zip(&env[c * hw..(c + 1) * hw]) {
            *o = ((v - m) / s) as f32;
        }
    }
    let kin = kinematics(&sample.past.cells, rows, cols, cfg.curvature_sign);
    let (hx, hy) = (rows as f64 / 2.0, cols as f64 / 2.0);
    for (c, v) in [(5, kin.kappa), (6, kin.vx), (7, kin.vy)] {
        out[c * hw..(c + 1) * hw].iter_mut().for_each(|o| *o = v as f32);
    }
    for i in 0..hw {
        out[8 * hw + i] = ((i / cols) as f64 - hx) as f32 / hx as f32;
        out[9 * hw + i] = ((i % cols) as f64 - hy) as f32 / hy as f32;
    }
    for group in &cfg.drop {
        let chans: &[usize] = match group {
            KinematicGroup::Curvature => &[5],
            KinematicGroup::Velocity => &[6, 7],
            KinematicGroup::Position => &[8, 9],
        };
        for &c in chans {
            out[c * hw..(c + 1) * hw].iter_mut().for_each(|o| *o = 0.0);
        }
    }
    Ok((Tensor::from_vec(&[INPUT_CHANNELS, rows, cols], out)?, kin))
}

/// The authors' "kinematics only" input (`more_kinematic` augmentation and the paper's
/// Fig. 7): environment channels 0–4 replaced by the normalised values of a flat, open area.
pub const KINEMATICS_ONLY_ENV: [f32; ENV_CHANNELS] = [-0.5, -0.5, 2.4697, 2.3534, 2.7742];

/// Replaces channels 0–4 of a `[10, H, W]` input by [`KINEMATICS_ONLY_ENV`].
pub fn kinematics_only(input: &mut Tensor<f32>) {
    let hw = input.shape()[1] * input.shape()[2];
    for (c, &v) in KINEMATICS_ONLY_ENV.iter().enumerate() {
        input.data_mut()[c * hw..(c + 1) * hw].iter_mut().for_each(|o| *o = v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(radius: f64, clockwise: bool, n: usize) -> Vec<Cell> {
        let mut cells: Vec<Cell> = Vec::new();
        for i in 0..=n * 10 {
            let t = i as f64 / (n * 10) as f64 * 1.2;
            let t = if clockwise { -t } else { t };
            let c = ((40.0 + radius * t.cos() - radius).round() as i64, (40.0 + radius * t.sin()).round() as i64);
            if cells.last() != Some(&c) {
                cells.push(c);
            }
        }
        cells
    }

    #[test]
    fn circle_fit_recovers_a_radius_and_the_sign_flips_with_direction() {
        let ccw = arc(20.0, false, 5);
        let k = kinematics(&ccw, 80, 80, CurvatureSign::Authors);
        assert!((k.kappa.abs() - 0.5).abs() < 0.03, "κ = {}", k.kappa);
        let cw = arc(20.0, true, 5);
        let k2 = kinematics(&cw, 80, 80, CurvatureSign::Authors);
        assert!(k.kappa * k2.kappa < 0.0);
        for path in [&ccw, &cw] {
            let a = kinematics(path, 80, 80, CurvatureSign::Authors).kappa;
            let t = kinematics(path, 80, 80, CurvatureSign::Turn).kappa;
            assert_eq!(a, t, "the turn rule agrees with the authors' away from the branch cut");
        }
    }

    #[test]
    fn straight_and_degenerate_paths_give_zero_not_nan() {
        let straight: Vec<Cell> = (0..30).map(|i| (10 + i, 40)).collect();
        let k = kinematics(&straight, 80, 80, CurvatureSign::Authors);
        assert!(k.kappa.abs() < 1e-3 && k.kappa.is_finite(), "κ = {}", k.kappa);
        assert!((k.vx - 29.0 / 40.0).abs() < 1e-12 && k.vy == 0.0);
        let nearly: Vec<Cell> = (0..30).map(|i| (10 + i, 40 + i64::from(i == 15))).collect();
        assert!(kinematics(&nearly, 80, 80, CurvatureSign::Authors).kappa.is_finite());
        for short in [vec![(40, 40)], vec![(40, 40), (40, 41)], vec![(40, 40), (40, 41), (40, 40)]] {
            assert_eq!(kinematics(&short, 80, 80, CurvatureSign::Authors).kappa, 0.0);
        }
    }
}
