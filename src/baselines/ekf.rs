//! The EKF baseline (the paper's Table 1 "EKF"): an extended Kalman filter with a kinematic
//! bicycle model, run over the past positions, then extrapolated with speed and steering held.
//!
//! State `s = (x, y, θ, v, δ)` in metres and radians, with `x` the row and `y` the column of
//! the grid (cell centres at integer coordinates), `θ = atan2(ẏ, ẋ)` and wheelbase `L`:
//! `ẋ = v cos θ`, `ẏ = v sin θ`, `θ̇ = v tan δ / L`, `v̇ = 0`, `δ̇ = 0`. Process noise enters as
//! random accelerations and steering rates; measurements are the cells of the past path (and
//! the vehicle's current cell, `future[0]`, which every method is given) at their time stamps.
//!
//! The forecast is the mean path over the demonstration's future time span, rasterised into a
//! 4-connected cell path from the current cell: the paper scores it with the Hausdorff
//! distance. Going beyond the paper, which reports no NLL for the EKF, the Gaussian prediction
//! is mapped to a time-indexed grid policy. Let `aᵢ < bᵢ` be the prediction times at which the
//! mean path enters its cells `i` and `i + 1`. The linearised filter gives the joint Gaussian of
//! the positions at `aᵢ` and `bᵢ` (cross-covariance `[Φ(bᵢ, aᵢ) P(aᵢ)]_pos`), hence the
//! position at `bᵢ` given the position `c(s)` at `aᵢ`: `N(m(s), C)`. From any cell `s`, step `i`
//! moves to the neighbour `s'` with probability `∝ N(c(s'); m(s), C + σ²_cell I)`. That policy
//! gives the EKF an NLL and sampled paths like every other method.
//!
//! The EKF's free parameters — the spread `σ_cell` and the process noise (`accel_std`,
//! `steer_rate_std`) — are fitted on the **validation** split, as the trained methods select
//! their checkpoints there ([`fit`]): a coordinate search from the configured values, trying
//! each parameter times ¼, ½, 2 and 4 in turn and keeping the setting of lowest mean
//! validation NLL, twice over the three (so up to 16× from the start). Every setting tried is
//! recorded in the run's result.

use crate::data::sample::Sample;
use crate::error::{Error, Result};
use crate::mdp::grid::{Cell, Grid, N_ACTIONS};
use crate::mdp::Policy;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// EKF settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfConfig {
    /// Wheelbase L in metres (default 2.7).
    pub wheelbase: f64,
    /// Position measurement noise σ in metres (default 0.5: cell quantisation and jitter).
    pub measurement_std: f64,
    /// Random-acceleration density, m/s² (default 1.0).
    pub accel_std: f64,
    /// Random steering-rate density, rad/s (default 0.2).
    pub steer_rate_std: f64,
    /// Largest steering angle in radians (default 0.6).
    pub max_steer: f64,
    /// Integration step of the prediction, seconds (default 0.1).
    pub dt: f64,
    /// Extra spread σ_cell of the grid policy's Gaussian, in cells (default 0.5).
    pub cell_std: f64,
    /// Horizon in seconds when the sample has no future time stamps (default 6).
    pub default_horizon_s: f64,
    /// Fit `cell_std`, `accel_std` and `steer_rate_std` on the validation split, starting from
    /// the values above (default true; see [`fit`]).
    pub fit: bool,
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig {
            wheelbase: 2.7,
            measurement_std: 0.5,
            accel_std: 1.0,
            steer_rate_std: 0.2,
            max_steer: 0.6,
            dt: 0.1,
            cell_std: 0.5,
            default_horizon_s: 6.0,
            fit: true,
        }
    }
}

type Vec5 = [f64; 5];
type Mat5 = [[f64; 5]; 5];

fn mat_mul(a: &Mat5, b: &Mat5) -> Mat5 {
    let mut c = [[0.0; 5]; 5];
    for i in 0..5 {
        for j in 0..5 {
            c[i][j] = (0..5).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn transpose(a: &Mat5) -> Mat5 {
    std::array::from_fn(|i| std::array::from_fn(|j| a[j][i]))
}

fn identity() -> Mat5 {
    std::array::from_fn(|i| std::array::from_fn(|j| f64::from(u8::from(i == j))))
}

type Mat2 = [[f64; 2]; 2];

fn inv2(m: Mat2) -> Mat2 {
    let det = (m[0][0] * m[1][1] - m[0][1] * m[1][0]).max(1e-300);
    [[m[1][1] / det, -m[0][1] / det], [-m[1][0] / det, m[0][0] / det]]
}

fn mul2(a: Mat2, b: Mat2) -> Mat2 {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j]))
}

fn pos_block(m: &Mat5) -> Mat2 {
    [[m[0][0], m[0][1]], [m[1][0], m[1][1]]]
}

/// The grid policy of one step: the position at time `b` given the position at time `a`.
fn step_policy(g: Grid, a: &Filter, b: &Filter, phi: &Mat5, var_cell: f64) -> Result<Policy> {
    let saa = pos_block(&a.p);
    let sbb = pos_block(&b.p);
    let sba = pos_block(&mat_mul(phi, &a.p));
    let gain = mul2(sba, inv2(saa));
    let sab = [[sba[0][0], sba[1][0]], [sba[0][1], sba[1][1]]];
    let reduce = mul2(gain, sab);
    let c = [
        [sbb[0][0] - reduce[0][0] + var_cell, sbb[0][1] - reduce[0][1]],
        [sbb[1][0] - reduce[1][0], sbb[1][1] - reduce[1][1] + var_cell],
    ];
    let ci = inv2(c);
    let logit: [Vec<f64>; N_ACTIONS] = std::array::from_fn(|act| {
        (0..g.len())
            .map(|s| {
                let here = g.cell(s);
                let (ux, uy) = (here.0 as f64 - a.s[0], here.1 as f64 - a.s[1]);
                let mx = b.s[0] + gain[0][0] * ux + gain[0][1] * uy;
                let my = b.s[1] + gain[1][0] * ux + gain[1][1] * uy;
                let n = g.step(here, act);
                let (ex, ey) = (n.0 as f64 - mx, n.1 as f64 - my);
                -0.5 * (ci[0][0] * ex * ex + (ci[0][1] + ci[1][0]) * ex * ey + ci[1][1] * ey * ey)
            })
            .collect()
    });
    Policy::from_logits(g, logit)
}

/// The filter's state and covariance.
#[derive(Clone, Debug)]
struct Filter {
    s: Vec5,
    p: Mat5,
}

impl Filter {
    /// Propagates by `dt` with the bicycle model (Euler step); returns the step's Jacobian.
    fn predict(&mut self, dt: f64, cfg: &EkfConfig) -> Mat5 {
        let [x, y, th, v, d] = self.s;
        let (c, s) = (th.cos(), th.sin());
        let t = d.tan();
        self.s = [x + v * c * dt, y + v * s * dt, th + v * t / cfg.wheelbase * dt, v, d];
        let sec2 = 1.0 + t * t;
        let mut f = [[0.0; 5]; 5];
        for (i, row) in f.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        f[0][2] = -v * s * dt;
        f[0][3] = c * dt;
        f[1][2] = v * c * dt;
        f[1][3] = s * dt;
        f[2][3] = t / cfg.wheelbase * dt;
        f[2][4] = v * sec2 / cfg.wheelbase * dt;
        let mut p = mat_mul(&mat_mul(&f, &self.p), &transpose(&f));
        // Random acceleration and steering rate, integrated over dt (white-noise densities).
        let (qa, qd) = (cfg.accel_std.powi(2) * dt, cfg.steer_rate_std.powi(2) * dt);
        p[3][3] += qa;
        p[4][4] += qd;
        p[0][0] += qa * dt * dt / 4.0;
        p[1][1] += qa * dt * dt / 4.0;
        self.p = p;
        f
    }

    /// Updates with a position measurement.
    fn update(&mut self, z: (f64, f64), cfg: &EkfConfig) {
        let r = cfg.measurement_std.powi(2);
        // Innovation covariance S = H P Hᵀ + R with H selecting (x, y).
        let s = [[self.p[0][0] + r, self.p[0][1]], [self.p[1][0], self.p[1][1] + r]];
        let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
        if det.abs() < 1e-300 {
            return;
        }
        let si = [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]];
        // Gain K = P Hᵀ S⁻¹ (5 × 2).
        let k: [[f64; 2]; 5] =
            std::array::from_fn(|i| std::array::from_fn(|j| self.p[i][0] * si[0][j] + self.p[i][1] * si[1][j]));
        let innov = [z.0 - self.s[0], z.1 - self.s[1]];
        for (si, ki) in self.s.iter_mut().zip(&k) {
            *si += ki[0] * innov[0] + ki[1] * innov[1];
        }
        let (p0, p1) = (self.p[0], self.p[1]);
        for (row, ki) in self.p.iter_mut().zip(&k) {
            for (j, v) in row.iter_mut().enumerate() {
                *v -= ki[0] * p0[j] + ki[1] * p1[j];
            }
        }
        // Keep the covariance symmetric against round-off.
        for i in 0..5 {
            for j in 0..i {
                let m = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = m;
                self.p[j][i] = m;
            }
        }
    }

    fn clamp_steer(&mut self, cfg: &EkfConfig) {
        self.s[4] = self.s[4].clamp(-cfg.max_steer, cfg.max_steer);
    }
}

/// The EKF's forecast for one sample.
#[derive(Clone, Debug)]
pub struct EkfForecast {
    /// The rasterised mean path from the current cell (4-connected, inside the grid).
    pub mean_path: Vec<Cell>,
    /// The time-indexed grid policy (one per step of the mean path).
    pub policies: Vec<Policy>,
    /// Estimated speed (m/s) and steering (rad) at the current time.
    pub speed_mps: f64,
    /// Estimated steering angle at the current time (rad).
    pub steer: f64,
}

/// Runs the filter over the past and forecasts the future of `sample`.
pub fn forecast(sample: &Sample, cfg: &EkfConfig) -> Result<EkfForecast> {
    let g: Grid = sample.grid();
    let src = sample.source.display().to_string();
    let (&current, &t0) = match (sample.future.cells.first(), sample.future.times.first()) {
        (Some(c), Some(t)) => (c, t),
        _ => return Err(Error::invalid(format!("EKF input {src}"), "the sample has no current cell")),
    };
    let t_end = *sample.future.times.last().expect("non-empty");
    let mut meas: Vec<(f64, Cell)> = sample.past.times.iter().copied().zip(sample.past.cells.iter().copied()).collect();
    meas.push((t0, current));
    if meas.iter().any(|m| !m.0.is_finite()) || meas.windows(2).any(|w| w[1].0 < w[0].0) {
        return Err(Error::invalid(format!("time stamps in {src}"), "they must be finite and non-decreasing"));
    }
    // Initial state from the first measurements: position, heading and speed over ~1 s (a
    // standing start when there is no past).
    let first = meas[0];
    let k = meas.iter().position(|m| m.0 - first.0 >= 1.0).unwrap_or(meas.len() - 1);
    let (dx, dy) = ((meas[k].1 .0 - first.1 .0) as f64, (meas[k].1 .1 - first.1 .1) as f64);
    let dt0 = (meas[k].0 - first.0).max(1e-3);
    let mut f =
        Filter { s: [first.1 .0 as f64, first.1 .1 as f64, dy.atan2(dx), dx.hypot(dy) / dt0, 0.0], p: [[0.0; 5]; 5] };
    for (i, v) in [1.0, 1.0, 0.5, 4.0, 0.1].iter().enumerate() {
        f.p[i][i] = *v;
    }
    let mut t = first.0;
    for &(tm, c) in &meas[1..] {
        while t + 1e-9 < tm {
            let step = cfg.dt.min(tm - t);
            f.predict(step, cfg);
            f.clamp_steer(cfg);
            t += step;
        }
        f.update((c.0 as f64, c.1 as f64), cfg);
        f.clamp_steer(cfg);
    }
    let horizon = if t_end > t0 { t_end - t0 } else { cfg.default_horizon_s };
    let (speed_mps, steer) = (f.s[3], f.s[4]);
    // The prediction from the current time on, in steps short enough that the mean moves at
    // most half a cell per step; with each step's Jacobian for the cross-covariances.
    let dt = cfg.dt.min(0.5 / speed_mps.abs().max(0.1));
    let mut track: Vec<(Filter, Mat5)> = vec![(f.clone(), identity())];
    let mut elapsed = 0.0;
    while elapsed + 1e-9 < horizon {
        let step = dt.min(horizon - elapsed);
        let jac = f.predict(step, cfg);
        elapsed += step;
        track.push((f.clone(), jac));
    }
    // Rasterise the mean track from the current cell; each cell remembers the track point at
    // which the mean entered it (strictly increasing, so that every step spans some time).
    let mut mean_path = vec![current];
    let mut owner = vec![0usize];
    'track: for (j, (fj, _)) in track.iter().enumerate().skip(1) {
        let target = (fj.s[0].round() as i64, fj.s[1].round() as i64);
        while *mean_path.last().expect("non-empty") != target {
            let cur = *mean_path.last().expect("non-empty");
            let (ddx, ddy) = (target.0 - cur.0, target.1 - cur.1);
            let next =
                if ddx.abs() >= ddy.abs() { (cur.0 + ddx.signum(), cur.1) } else { (cur.0, cur.1 + ddy.signum()) };
            let o = j.max(owner.last().expect("non-empty") + 1);
            if !g.contains(next) || o >= track.len() {
                break 'track;
            }
            mean_path.push(next);
            owner.push(o);
        }
    }
    if mean_path.len() < 2 {
        // A (nearly) standing vehicle: one step spanning the whole horizon.
        owner.push(track.len() - 1);
    }
    let var_cell = cfg.cell_std.powi(2);
    let policies = owner
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let phi = track[a + 1..=b].iter().fold(identity(), |acc, (_, jac)| mat_mul(jac, &acc));
            step_policy(g, &track[a].0, &track[b].0, &phi, var_cell)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(EkfForecast { mean_path, policies, speed_mps, steer })
}

/// One setting tried by [`fit`] and its mean validation NLL.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitPoint {
    /// σ_cell (cells).
    pub cell_std: f64,
    /// Random-acceleration density (m/s²).
    pub accel_std: f64,
    /// Random steering-rate density (rad/s).
    pub steer_rate_std: f64,
    /// Mean NLL over the validation samples (`null` when infinite).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub val_nll: f64,
}

/// The fit of the EKF's free parameters on the validation split, as recorded in its result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EkfFit {
    /// Validation samples it was fitted on.
    pub samples: usize,
    /// The settings found (the configuration with the fitted values).
    pub fitted: EkfConfig,
    /// Their mean validation NLL.
    pub val_nll: f64,
    /// Every setting tried, in order (the first is the configured start).
    pub tried: Vec<FitPoint>,
}

/// Multipliers tried around a parameter's current value.
const FIT_FACTORS: [f64; 4] = [0.25, 0.5, 2.0, 4.0];
/// Passes over the three parameters.
const FIT_ROUNDS: usize = 2;

/// The fitted parameter `i` of [`fit`]'s coordinate search.
fn fitted_param(c: &mut EkfConfig, i: usize) -> &mut f64 {
    match i {
        0 => &mut c.cell_std,
        1 => &mut c.accel_std,
        _ => &mut c.steer_rate_std,
    }
}

/// Fits `cell_std`, `accel_std` and `steer_rate_std` to `val` (the validation samples) by the
/// coordinate search of the module documentation, from `start`: the setting of lowest mean
/// NLL wins (the earlier one on ties).
pub fn fit(val: &[&Sample], start: &EkfConfig) -> Result<EkfFit> {
    if val.is_empty() {
        return Err(Error::invalid("EKF fit", "the validation split is empty"));
    }
    let mean_nll = |c: &EkfConfig| -> Result<f64> {
        let nll = val
            .par_iter()
            .map(|s| {
                let f = forecast(s, c)?;
                Ok(crate::metrics::nll_seq(&f.policies, &s.future.cells, &s.source.display().to_string())?.value)
            })
            .collect::<Result<Vec<f64>>>()?;
        Ok(nll.iter().sum::<f64>() / nll.len() as f64)
    };
    let point = |c: &EkfConfig, val_nll: f64| FitPoint {
        cell_std: c.cell_std,
        accel_std: c.accel_std,
        steer_rate_std: c.steer_rate_std,
        val_nll,
    };
    let mut best = start.clone();
    let mut best_nll = mean_nll(&best)?;
    let mut tried = vec![point(&best, best_nll)];
    for _ in 0..FIT_ROUNDS {
        for i in 0..3 {
            let base = best.clone();
            for f in FIT_FACTORS {
                let mut c = base.clone();
                *fitted_param(&mut c, i) *= f;
                let v = mean_nll(&c)?;
                tried.push(point(&c, v));
                if v < best_nll {
                    (best, best_nll) = (c, v);
                }
            }
        }
    }
    Ok(EkfFit { samples: val.len(), fitted: best, val_nll: best_nll, tried })
}

/// The EKF settings a run uses: fitted on `val` when `cfg.fit` is set (with the fit), else `cfg`.
pub fn settings(val: &[&Sample], cfg: &EkfConfig) -> Result<(EkfConfig, Option<EkfFit>)> {
    if !cfg.fit {
        return Ok((cfg.clone(), None));
    }
    let f = fit(val, cfg)?;
    Ok((f.fitted.clone(), Some(f)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::sample::TimedPath;
    use crate::tensor::Tensor;

    fn sample_on_line(speed_cells_per_s: f64) -> Sample {
        let dt = 1.0 / speed_cells_per_s;
        let past: Vec<Cell> = (1..=30).rev().map(|k| (40 - k, 40)).collect();
        let future: Vec<Cell> = (0..30).map(|k| (40 + k, 40)).collect();
        let times = |n: usize, off: f64| (0..n).map(|i| off + i as f64 * dt).collect();
        Sample {
            source: "line.mat".into(),
            feat: Tensor::zeros(&[5, 80, 80]),
            past: TimedPath { times: times(30, 0.0), cells: past },
            future: TimedPath { times: times(30, 30.0 * dt), cells: future },
            cover: None,
            cost: None,
        }
    }

    #[test]
    fn straight_constant_speed_is_extrapolated_straight() {
        let s = sample_on_line(5.0);
        let f = forecast(&s, &EkfConfig::default()).unwrap();
        assert!((f.speed_mps - 5.0).abs() < 0.3, "speed {}", f.speed_mps);
        assert!(f.steer.abs() < 0.05);
        // 29 cells over 5.8 s at 5 m/s; the forecast stays on the line.
        assert!((f.mean_path.len() as i64 - 30).abs() <= 2, "{}", f.mean_path.len());
        assert!(f.mean_path.iter().all(|c| (c.1 - 40).abs() <= 1));
        Grid::square(80).check_path(&f.mean_path, "ekf").unwrap();
        // The policy prefers moving along the line, and the demo's NLL is far below uniform.
        let nll = crate::metrics::nll_seq(&f.policies, &s.future.cells, "line").unwrap();
        assert!(nll.value < 0.5, "nll {}", nll.value);
    }

    #[test]
    fn a_turning_past_gives_a_turning_forecast() {
        // Quarter circle of radius 20 m: the vehicle turns towards +y.
        let mut s = sample_on_line(5.0);
        let r = 20.0;
        let n = 40;
        let pts: Vec<Cell> = (0..=n)
            .map(|i| {
                let a = std::f64::consts::FRAC_PI_2 * (i as f64 / n as f64 - 1.0) * 0.6;
                ((40.0 + r * a.sin()).round() as i64, (40.0 + r - r * a.cos()).round() as i64)
            })
            .collect();
        let mut cells = crate::mdp::grid::repair_path(&pts).into_iter().map(|(c, _)| c).collect::<Vec<_>>();
        cells.dedup();
        let last = cells.pop().unwrap();
        assert_eq!(last, (40, 40));
        s.past = TimedPath { times: (0..cells.len()).map(|i| i as f64 * 0.2).collect(), cells };
        s.future.times = (0..s.future.cells.len()).map(|i| (s.past.cells.len() + i) as f64 * 0.2).collect();
        let f = forecast(&s, &EkfConfig::default()).unwrap();
        assert!(f.steer > 0.02, "steer {}", f.steer);
        assert!(f.mean_path.last().unwrap().1 > 45, "{:?}", f.mean_path.last());
    }

    /// The coordinate search tries 1 + 2 rounds × 3 parameters × 4 factors settings, records
    /// them, and never ends worse than it started; on straight constant-speed paths a tighter
    /// policy than the default wins.
    #[test]
    fn the_fit_records_its_search_and_improves_the_validation_nll() {
        let (a, b) = (sample_on_line(5.0), sample_on_line(3.0));
        let start = EkfConfig::default();
        let f = fit(&[&a, &b], &start).unwrap();
        assert_eq!(f.tried.len(), 1 + FIT_ROUNDS * 3 * FIT_FACTORS.len());
        assert_eq!((f.tried[0].cell_std, f.tried[0].val_nll.is_finite()), (start.cell_std, true));
        assert!(f.val_nll < f.tried[0].val_nll, "{} vs {}", f.val_nll, f.tried[0].val_nll);
        assert_eq!(f.val_nll, f.tried.iter().map(|p| p.val_nll).fold(f64::INFINITY, f64::min));
        assert_ne!(f.fitted, start);
        assert!(fit(&[], &start).is_err());
        let (unfitted, none) = settings(&[&a], &EkfConfig { fit: false, ..start.clone() }).unwrap();
        assert!(none.is_none() && unfitted.cell_std == start.cell_std);
    }
}
