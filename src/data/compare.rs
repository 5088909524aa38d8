//! A measured comparison of two sets of demonstrations — the synthetic benchmark beside real
//! samples in the authors' layout — so that what differs is seen, not guessed.
//!
//! Every sample is measured the same way, from its files alone (real data has no cover map):
//!
//! * **on and off the path**: per channel (max height relative to the crop's mean, as the
//!   authors normalise it; height variance; red, green, blue) the median over the cells of the
//!   past and future paths, the median over cells more than [`OFF_PATH_M`] from them, and their
//!   contrast `(on − off) / sd` with the crop's standard deviation;
//! * **across the path**: each channel and the luminance `(r + g + b) / 3` sampled
//!   perpendicular to the smoothed path at offsets `−15 … 15` m, averaged along the path; from
//!   the luminance profile the trail's width (full width at half the peak's height above the
//!   surroundings, `|offset| ≥ 10`) and brightness; where the path runs across that band (at
//!   each cross-section on it, the distance from the path to the middle of the cells above
//!   the half-height, and that distance over the band's half width: drivers who keep to the
//!   centre line score 0, who hold a line along its edge 1; and whether the path runs below
//!   the band's median height and on its darker cells, as in a worn line); from the height
//!   profile the depth of the corridor; the variance at the path and 4–6 m beside it; the
//!   share of cells more than [`AWAY_M`] from the path that are as bright as the path (other
//!   trails, worn open ground) and how smooth they are; how close the path passes to tall
//!   cover (cells [`TALL_M`] above the local ground, below);
//! * **texture**: the autocorrelation of each channel along rows and columns, its e-folding
//!   length, and the cell-scale residual (a cell minus the mean of its 3 × 3 neighbourhood);
//! * **distribution**: the shares of smooth (variance < 0.1 m²) and clipped (≥ 4.9 m²)
//!   cells, the crop's height range, the quantiles of the height above the local ground (the
//!   5th percentile of a 15 × 15 m window: how tall the vegetation stands), luminance
//!   quantiles and greenness;
//! * **missing returns**: NaN cells, cells with zero variance, and "flat" cells whose five
//!   channels equal their right neighbour's exactly (the mark of filled-in gaps);
//! * **kinematics**: past and future length, duration and chord speed, the curvature κ and
//!   the speed `√(vx² + vy²)` of the network's kinematic channels, the future's heading
//!   change, and how far the past's first and the future's last cell lie from the map's
//!   border (0 where the crop's edge cut the path short).
//!
//! For each measure the report gives the benchmark's 10th, 50th and 90th percentiles and each
//! real sample's value with its percentile rank among the benchmark's samples: a real value
//! at rank 2% or 98% is a difference worth closing. [`figure`] draws sample crops and the
//! cross-path profiles and autocorrelations.

use super::features::{kinematics, CurvatureSign};
use super::real;
use super::sample::{Sample, ENV_CHANNELS};
use super::schema::Split;
use crate::error::Result;
use crate::mdp::grid::Cell;
use crate::plot::{draw_text, Chart};
use crate::viz::{self, Image, Scale};
use serde::Serialize;
use std::fmt;
use std::path::Path;

/// Cells farther than this from every path cell are "off the path", m.
pub const OFF_PATH_M: f64 = 8.0;
/// Cells farther than this from the path count as "away from it" when looking for other
/// ground as bright as the path (trails elsewhere, open worn areas), m.
pub const AWAY_M: f64 = 6.0;
/// Half-width of the cross-path profiles, m.
pub const PROFILE_HALF_M: i64 = 15;
/// Largest autocorrelation lag measured, cells.
pub const MAX_LAG: usize = 20;
/// Points of the path averaged (each side) to smooth it before taking its direction.
const SMOOTHING: usize = 5;

/// Channel names in `feat` order, then the derived luminance.
pub const CHANNELS: [&str; 6] = ["height", "variance", "red", "green", "blue", "luminance"];

/// One measured quantity of one sample.
#[derive(Clone, Debug, PartialEq)]
struct Value {
    group: &'static str,
    name: String,
    value: f64,
}

/// What one sample measures.
#[derive(Clone, Debug)]
struct Measured {
    values: Vec<Value>,
    /// Per channel (and luminance), the mean cross-path profile at offsets `−15 … 15`.
    profiles: Vec<Vec<f64>>,
    /// Per channel, the autocorrelation at lags `0 … MAX_LAG`.
    autocorrelation: Vec<Vec<f64>>,
}

/// Quantiles of one measure over the benchmark's samples.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Spread {
    /// 10th percentile.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub p10: f64,
    /// Median.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub p50: f64,
    /// 90th percentile.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub p90: f64,
}

/// One row of the comparison.
#[derive(Clone, Debug, Serialize)]
pub struct Measure {
    /// What kind of measure (e.g. "texture").
    pub group: String,
    /// The measure.
    pub name: String,
    /// Over the benchmark's samples.
    pub ours: Spread,
    /// Each real sample's value.
    pub real: Vec<f64>,
    /// Each real value's percentile rank among the benchmark's values, 0–100.
    pub real_rank: Vec<f64>,
}

/// Curves over the benchmark and per real sample.
#[derive(Clone, Debug, Serialize)]
pub struct Curves {
    /// What the curve is (a channel name).
    pub name: String,
    /// Abscissae (offsets in m, or lags in cells).
    pub x: Vec<f64>,
    /// Benchmark quantiles at each abscissa.
    pub ours: Vec<Spread>,
    /// Each real sample's curve.
    pub real: Vec<Vec<f64>>,
}

/// The comparison of a benchmark with real samples.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// What the benchmark is (a directory and split).
    pub ours_label: String,
    /// Benchmark samples measured.
    pub ours_samples: usize,
    /// The real sample files.
    pub real_files: Vec<String>,
    /// Every measure.
    pub measures: Vec<Measure>,
    /// Cross-path profiles per channel and luminance.
    pub profiles: Vec<Curves>,
    /// Autocorrelation per channel.
    pub autocorrelation: Vec<Curves>,
    /// Share of measures with every real value inside the benchmark's 10–90% band.
    pub inside_share: f64,
    /// Every sample's value of every measure (in the order of `measures`): the benchmark's, then
    /// the real ones; written as `compare_real.csv`, not into the JSON.
    #[serde(skip)]
    pub per_sample: Vec<SampleValues>,
}

/// One sample's measures.
#[derive(Clone, Debug)]
pub struct SampleValues {
    /// The sample's id (its file name without the extension).
    pub sample: String,
    /// Whether it is one of the real samples.
    pub real: bool,
    /// Its value of each measure.
    pub values: Vec<f64>,
}

impl Comparison {
    /// One line per sample and a column per measure, as CSV (measure names quoted), so that
    /// the measures can be joined with per-sample scores such as `kinirl realism`'s.
    pub fn per_sample_csv(&self) -> String {
        let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
        let mut csv = std::iter::once("sample,set".to_string())
            .chain(self.measures.iter().map(|m| quote(&m.name)))
            .collect::<Vec<_>>()
            .join(",");
        for s in &self.per_sample {
            csv.push('\n');
            csv.push_str(&quote(&s.sample));
            csv.push_str(if s.real { ",real" } else { ",ours" });
            for v in &s.values {
                csv.push_str(&if v.is_finite() { format!(",{v}") } else { ",".to_string() });
            }
        }
        csv.push('\n');
        csv
    }
}

/// A channel plane as f64, with the max height made relative to the crop's mean.
fn planes(s: &Sample) -> Vec<Vec<f64>> {
    let hw = s.grid().len();
    let d = s.feat.data();
    let mut out: Vec<Vec<f64>> =
        (0..ENV_CHANNELS).map(|c| d[c * hw..(c + 1) * hw].iter().map(|&v| v as f64).collect()).collect();
    let mean = finite_mean(&out[0]);
    out[0].iter_mut().for_each(|v| *v -= mean);
    let lum = (0..hw).map(|k| (out[2][k] + out[3][k] + out[4][k]) / 3.0).collect();
    out.push(lum);
    out
}

fn finite_mean(v: &[f64]) -> f64 {
    let (s, n) = v.iter().filter(|x| x.is_finite()).fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn sd(v: &[f64]) -> f64 {
    let m = finite_mean(v);
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    (f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / f.len().max(1) as f64).sqrt()
}

/// The `q`-quantile (0–1) of the finite values, by linear interpolation; NaN when empty.
fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos - pos.floor());
    v[i] + f * (v[(i + 1).min(v.len() - 1)] - v[i])
}

fn spread(values: &[f64]) -> Spread {
    Spread { p10: quantile(values, 0.1), p50: quantile(values, 0.5), p90: quantile(values, 0.9) }
}

/// Percentile rank (mid-rank, 0–100) of `x` among the finite `values`.
fn rank(values: &[f64], x: f64) -> f64 {
    let f: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if f.is_empty() || !x.is_finite() {
        return f64::NAN;
    }
    let below = f.iter().filter(|&&v| v < x).count() as f64;
    let equal = f.iter().filter(|&&v| v == x).count() as f64;
    100.0 * (below + 0.5 * equal) / f.len() as f64
}

/// Bilinear sample of a `rows × cols` plane at fractional `(x, y)`; NaN outside.
fn bilinear(p: &[f64], rows: usize, cols: usize, x: f64, y: f64) -> f64 {
    if !(x >= 0.0 && y >= 0.0 && x <= (rows - 1) as f64 && y <= (cols - 1) as f64) {
        return f64::NAN;
    }
    let (i, j) = ((x.floor() as usize).min(rows - 2), (y.floor() as usize).min(cols - 2));
    let (fx, fy) = (x - i as f64, y - j as f64);
    let at = |a: usize, b: usize| p[a * cols + b];
    (1.0 - fx) * ((1.0 - fy) * at(i, j) + fy * at(i, j + 1)) + fx * ((1.0 - fy) * at(i + 1, j) + fy * at(i + 1, j + 1))
}

/// A point of the smoothed path and the unit normal of its direction there.
type CrossSection = ([f64; 2], [f64; 2]);

/// Cross-sections of the path: every second point of the path smoothed over
/// `±SMOOTHING` points, with the unit normal of its direction (points where the smoothed path
/// stands still are skipped).
fn cross_sections(path: &[Cell]) -> Vec<CrossSection> {
    let n = path.len();
    let smooth: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(SMOOTHING), (i + SMOOTHING).min(n - 1));
            let k = (b - a + 1) as f64;
            let (sx, sy) = path[a..=b].iter().fold((0.0, 0.0), |(x, y), c| (x + c.0 as f64, y + c.1 as f64));
            (sx / k, sy / k)
        })
        .collect();
    (1..n.saturating_sub(1))
        .step_by(2)
        .filter_map(|i| {
            let (tx, ty) = (smooth[i + 1].0 - smooth[i - 1].0, smooth[i + 1].1 - smooth[i - 1].1);
            let len = tx.hypot(ty);
            (len >= 1e-9).then(|| ([smooth[i].0, smooth[i].1], [-ty / len, tx / len]))
        })
        .collect()
}

/// A plane sampled across the path at the cross-section `(at, normal)`, offsets
/// `−PROFILE_HALF_M ..= PROFILE_HALF_M` (NaN outside the crop).
fn section(p: &[f64], rows: usize, cols: usize, &(at, normal): &CrossSection) -> Vec<f64> {
    (-PROFILE_HALF_M..=PROFILE_HALF_M)
        .map(|off| bilinear(p, rows, cols, at[0] + off as f64 * normal[0], at[1] + off as f64 * normal[1]))
        .collect()
}

/// Mean profile of each plane over the cross-sections, at offsets
/// `−PROFILE_HALF_M ..= PROFILE_HALF_M`.
fn profiles(planes: &[Vec<f64>], sections: &[CrossSection], rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let width = (2 * PROFILE_HALF_M + 1) as usize;
    let mut sum = vec![vec![0.0; width]; planes.len()];
    let mut count = vec![vec![0usize; width]; planes.len()];
    for cs in sections {
        for (c, p) in planes.iter().enumerate() {
            for (o, v) in section(p, rows, cols, cs).into_iter().enumerate() {
                if v.is_finite() {
                    sum[c][o] += v;
                    count[c][o] += 1;
                }
            }
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, n)| s.iter().zip(n).map(|(&s, &n)| if n > 0 { s / n as f64 } else { f64::NAN }).collect())
        .collect()
}

/// The cells `lo ..= hi` (offsets) of a cross-section around offset `from` whose values are at
/// least `half`.
fn band(section: &[f64], from: i64, half: f64) -> (i64, i64) {
    let at = |o: i64| section[(o + PROFILE_HALF_M) as usize];
    let extent = |dir: i64| {
        let mut o = from;
        while (o + dir).abs() <= PROFILE_HALF_M && at(o + dir) >= half {
            o += dir;
        }
        o
    };
    (extent(-1), extent(1))
}

/// Where the path runs across the bright band it follows: at every one of its cross-sections
/// whose path cell is at least `half` bright, the distance from the path to the middle of the band of
/// cells at least `half` bright around it, in m, as a share of the band's half width, and as a
/// signed share (positive: the band's middle lies on the side of the cross-section's normal,
/// which is to the left of the direction of travel in a figure drawn with rows downwards);
/// the medians over those cross-sections; the spread of the signed share along the path
/// (75th − 25th percentile: how far the path swings across the band) and of the band's width
/// (how ragged its edges are), in m; and where the path lies within the band's own relief and
/// shading: the median of the path's height minus the band's median height (negative: the
/// path holds the band's low line, as wheel ruts would), and the median share of the band's
/// cells brighter than the path's (0: it runs on the brightest part, 1: on the darkest). NaN
/// when there are none.
fn line_across_band(
    height: &[f64],
    lum: &[f64],
    sections: &[CrossSection],
    rows: usize,
    cols: usize,
    half: f64,
) -> [f64; 7] {
    let (mut metres, mut share, mut signed, mut width) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut relief, mut darker) = (Vec::new(), Vec::new());
    let mid = PROFILE_HALF_M as usize;
    for cs in sections {
        let s = section(lum, rows, cols, cs);
        if s[mid] >= half {
            let (lo, hi) = band(&s, 0, half);
            let off = (lo + hi) as f64 / 2.0;
            metres.push(off.abs());
            share.push(off.abs() / ((hi - lo + 1) as f64 / 2.0));
            signed.push(off / ((hi - lo + 1) as f64 / 2.0));
            width.push((hi - lo + 1) as f64);
            let cells = (lo + PROFILE_HALF_M) as usize..=(hi + PROFILE_HALF_M) as usize;
            let h = section(height, rows, cols, cs);
            relief.push(h[mid] - quantile(&h[cells.clone()], 0.5));
            darker.push(s[cells.clone()].iter().filter(|&&v| v > s[mid]).count() as f64 / cells.count() as f64);
        }
    }
    let spread = |v: &[f64]| quantile(v, 0.75) - quantile(v, 0.25);
    [
        quantile(&metres, 0.5),
        quantile(&share, 0.5),
        quantile(&signed, 0.5),
        spread(&signed),
        spread(&width),
        quantile(&relief, 0.5),
        quantile(&darker, 0.5),
    ]
}

/// Normalised autocorrelation of a plane along rows and columns at lags `0 ..= MAX_LAG`.
fn autocorrelation(p: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    let m = finite_mean(p);
    let var = sd(p).powi(2);
    (0..=MAX_LAG)
        .map(|k| {
            let (mut s, mut n) = (0.0, 0usize);
            for i in 0..rows {
                for j in 0..cols {
                    let a = p[i * cols + j] - m;
                    for (di, dj) in [(k, 0), (0, k)] {
                        if i + di < rows && j + dj < cols {
                            let b = p[(i + di) * cols + j + dj] - m;
                            if a.is_finite() && b.is_finite() {
                                s += a * b;
                                n += 1;
                            }
                        }
                    }
                }
            }
            if n == 0 || var <= 0.0 {
                f64::NAN
            } else {
                s / n as f64 / var
            }
        })
        .collect()
}

/// The lag (interpolated) at which an autocorrelation first falls below 1/e; `MAX_LAG` if never.
fn e_folding(r: &[f64]) -> f64 {
    let t = (-1.0f64).exp();
    for k in 1..r.len() {
        if r[k] < t {
            return (k - 1) as f64 + (r[k - 1] - t) / (r[k - 1] - r[k]);
        }
    }
    MAX_LAG as f64
}

/// Standard deviation of a plane minus its 3 × 3 mean, over interior cells.
fn residual_sd(p: &[f64], rows: usize, cols: usize) -> f64 {
    let mut r = Vec::with_capacity(rows * cols);
    for i in 1..rows - 1 {
        for j in 1..cols - 1 {
            let mean = (0..9).map(|k| p[(i + k / 3 - 1) * cols + j + k % 3 - 1]).sum::<f64>() / 9.0;
            r.push(p[i * cols + j] - mean);
        }
    }
    sd(&r)
}

/// Cells standing at least this high above the local ground are tall cover (bushes, trees), m.
pub const TALL_M: f64 = 1.5;
/// Half-side of the window whose lowest cells give the local ground, cells.
const GROUND_WINDOW: usize = 7;

/// Each cell's height above the local ground: the 5th percentile of the heights in the
/// `(2 · GROUND_WINDOW + 1)²` window around it (clipped at the crop's border).
fn above_ground(h: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    (0..rows * cols)
        .map(|k| {
            let (i, j) = (k / cols, k % cols);
            let window: Vec<f64> = (i.saturating_sub(GROUND_WINDOW)..(i + GROUND_WINDOW + 1).min(rows))
                .flat_map(|a| (j.saturating_sub(GROUND_WINDOW)..(j + GROUND_WINDOW + 1).min(cols)).map(move |b| (a, b)))
                .map(|(a, b)| h[a * cols + b])
                .collect();
            h[k] - quantile(&window, 0.05)
        })
        .collect()
}

/// Cell-path length in cells, duration and chord speed (straight-line distance over time).
fn path_motion(cells: &[Cell], times: &[f64]) -> (f64, f64, f64) {
    let n = cells.len();
    let duration = times[n - 1] - times[0];
    let (a, b) = (cells[0], cells[n - 1]);
    let chord = ((b.0 - a.0) as f64).hypot((b.1 - a.1) as f64);
    (n as f64, duration, if duration > 0.0 { chord / duration } else { f64::NAN })
}

/// Heading change between the first and last four steps of a path, degrees.
fn heading_change(path: &[Cell]) -> f64 {
    let n = path.len();
    if n < 3 {
        return 0.0;
    }
    let k = 4.min(n - 1);
    let h = |a: Cell, b: Cell| ((b.1 - a.1) as f64).atan2((b.0 - a.0) as f64);
    let d = (h(path[n - 1 - k], path[n - 1]) - h(path[0], path[k])).to_degrees().rem_euclid(360.0);
    if d > 180.0 {
        360.0 - d
    } else {
        d
    }
}

/// Everything measured on one sample.
fn measure(s: &Sample) -> Measured {
    let g = s.grid();
    let (rows, cols) = (g.rows, g.cols);
    let planes = planes(s);
    let path: Vec<Cell> = s.past.cells.iter().chain(&s.future.cells).copied().collect();
    let dist: Vec<f64> = (0..rows * cols)
        .map(|k| {
            let (i, j) = ((k / cols) as i64, (k % cols) as i64);
            path.iter().map(|c| ((c.0 - i).pow(2) + (c.1 - j).pow(2)) as f64).fold(f64::INFINITY, f64::min).sqrt()
        })
        .collect();
    let mut values = Vec::new();
    let mut push = |group: &'static str, name: String, value: f64| values.push(Value { group, name, value });
    for (c, p) in planes.iter().take(ENV_CHANNELS).enumerate() {
        let pick = |keep: &dyn Fn(f64) -> bool| -> Vec<f64> {
            (0..p.len()).filter(|&k| keep(dist[k])).map(|k| p[k]).collect()
        };
        let (on, off) = (quantile(&pick(&|d| d == 0.0), 0.5), quantile(&pick(&|d| d > OFF_PATH_M), 0.5));
        push("path vs off-path", format!("{} on the path (median)", CHANNELS[c]), on);
        push("path vs off-path", format!("{} off the path (median)", CHANNELS[c]), off);
        push("path vs off-path", format!("{} contrast (on − off) / sd", CHANNELS[c]), (on - off) / sd(p));
    }
    let sections = cross_sections(&path);
    let prof = profiles(&planes, &sections, rows, cols);
    let at = |c: usize, off: i64| prof[c][(off + PROFILE_HALF_M) as usize];
    let baseline = |c: usize| {
        finite_mean(&(-PROFILE_HALF_M..=PROFILE_HALF_M).filter(|o| o.abs() >= 10).map(|o| at(c, o)).collect::<Vec<_>>())
    };
    let lum = CHANNELS.len() - 1;
    let (peak_at, peak) = (-3..=3)
        .map(|o| (o, at(lum, o)))
        .filter(|p| p.1.is_finite())
        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    let lum_base = baseline(lum);
    let half = lum_base + 0.5 * (peak - lum_base);
    let (lo, hi) = band(&prof[lum], peak_at, half);
    let width = if peak > lum_base { (hi - lo + 1) as f64 } else { 0.0 };
    push("across the path", "trail width (luminance FWHM), m".into(), width);
    push("across the path", "trail brightness above surroundings (luminance)".into(), peak - lum_base);
    let [line_m, line_share, line_side, line_swing, band_spread, relief, darker] = if peak > lum_base {
        line_across_band(&planes[0], &planes[lum], &sections, rows, cols, half)
    } else {
        [f64::NAN; 7]
    };
    push("across the path", "path's distance from the band's middle (median), m".into(), line_m);
    push("across the path", "that distance as a share of the band's half width".into(), line_share);
    push("across the path", "the band's middle, signed share (+: left of travel as drawn)".into(), line_side);
    push("across the path", "its spread along the path (75th − 25th percentile)".into(), line_swing);
    push("across the path", "the band's width, spread along the path, m".into(), band_spread);
    push("across the path", "path's height minus the band's median height, m".into(), relief);
    push("across the path", "share of the band's cells brighter than the path".into(), darker);
    push("across the path", "height corridor depth (surroundings − path), m".into(), baseline(0) - at(0, 0));
    push("across the path", "variance at the path, m²".into(), at(1, 0));
    push(
        "across the path",
        "variance 4–6 m beside the path, m²".into(),
        finite_mean(&[-6, -5, -4, 4, 5, 6].map(|o| at(1, o))),
    );
    let acf: Vec<Vec<f64>> = planes.iter().take(ENV_CHANNELS).map(|p| autocorrelation(p, rows, cols)).collect();
    for c in 0..ENV_CHANNELS {
        push("texture", format!("{} autocorrelation length, cells", CHANNELS[c]), e_folding(&acf[c]));
    }
    for c in 0..ENV_CHANNELS {
        push("texture", format!("{} cell-scale residual sd", CHANNELS[c]), residual_sd(&planes[c], rows, cols));
    }
    let path_lum =
        quantile(&(0..rows * cols).filter(|&k| dist[k] == 0.0).map(|k| planes[lum][k]).collect::<Vec<_>>(), 0.5);
    let away: Vec<usize> = (0..rows * cols).filter(|&k| dist[k] > AWAY_M).collect();
    let as_bright: Vec<usize> = away.iter().copied().filter(|&k| planes[lum][k] >= 0.9 * path_lum).collect();
    push(
        "across the path",
        "share of cells > 6 m from the path as bright as it (≥ 90% of its luminance)".into(),
        as_bright.len() as f64 / away.len().max(1) as f64,
    );
    push(
        "across the path",
        "variance of those cells (median), m²".into(),
        quantile(&as_bright.iter().map(|&k| planes[1][k]).collect::<Vec<_>>(), 0.5),
    );
    let var = &planes[1];
    let share =
        |keep: &dyn Fn(usize) -> bool| (0..rows * cols).filter(|&k| keep(k)).count() as f64 / (rows * cols) as f64;
    push("distribution", "share of cells with variance < 0.1 m²".into(), share(&|k| var[k] < 0.1));
    push("distribution", "share of cells with variance ≥ 4.9 m²".into(), share(&|k| var[k] >= 4.9));
    let h = &planes[0];
    let (hmin, hmax) =
        h.iter().filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |a, &v| (a.0.min(v), a.1.max(v)));
    push("distribution", "height range of the crop, m".into(), hmax - hmin);
    let above = above_ground(h, rows, cols);
    for (q, label) in [(0.5, "median"), (0.75, "75th percentile"), (0.9, "90th percentile")] {
        push("distribution", format!("height above the local ground, {label}, m"), quantile(&above, q));
    }
    // How close the path passes to tall cover: per path cell, the distance to the nearest cell
    // standing TALL_M above the local ground (NaN-free: the crop's edge bounds it).
    let tall: Vec<(i64, i64)> =
        (0..rows * cols).filter(|&k| above[k] >= TALL_M).map(|k| ((k / cols) as i64, (k % cols) as i64)).collect();
    let to_tall: Vec<f64> = path
        .iter()
        .map(|c| {
            tall.iter().map(|t| ((t.0 - c.0).pow(2) + (t.1 - c.1).pow(2)) as f64).fold(f64::INFINITY, f64::min).sqrt()
        })
        .collect();
    push(
        "across the path",
        format!("distance from the path to tall cover (≥ {TALL_M} m above the ground), median, m"),
        quantile(&to_tall, 0.5),
    );
    push(
        "across the path",
        "share of the path within 3 m of tall cover".into(),
        to_tall.iter().filter(|&&d| d <= 3.0).count() as f64 / to_tall.len().max(1) as f64,
    );
    push("distribution", "luminance 10th percentile".into(), quantile(&planes[lum], 0.1));
    push("distribution", "luminance 90th percentile".into(), quantile(&planes[lum], 0.9));
    let green: Vec<f64> = (0..rows * cols).map(|k| planes[3][k] - 0.5 * (planes[2][k] + planes[4][k])).collect();
    push("distribution", "greenness g − (r + b)/2 (mean)".into(), finite_mean(&green));
    let d = s.feat.data();
    let hw = rows * cols;
    push("missing returns", "share of NaN cells".into(), share(&|k| (0..ENV_CHANNELS).any(|c| d[c * hw + k].is_nan())));
    push("missing returns", "share of cells with zero variance".into(), share(&|k| d[hw + k] == 0.0));
    push(
        "missing returns",
        "share of flat cells (= right neighbour)".into(),
        share(&|k| k % cols + 1 < cols && (0..ENV_CHANNELS).all(|c| d[c * hw + k] == d[c * hw + k + 1])),
    );
    let (pn, pd, pv) = path_motion(&s.past.cells, &s.past.times);
    let (fnn, fd, fv) = path_motion(&s.future.cells, &s.future.times);
    push("kinematics", "past cells".into(), pn);
    push("kinematics", "past duration, s".into(), pd);
    push("kinematics", "past chord speed, m/s".into(), pv);
    push("kinematics", "future cells".into(), fnn);
    push("kinematics", "future duration, s".into(), fd);
    push("kinematics", "future chord speed, m/s".into(), fv);
    push("kinematics", "future over past chord speed".into(), fv / pv);
    let k = kinematics(&s.past.cells, rows, cols, CurvatureSign::Authors);
    push("kinematics", "|κ| channel".into(), k.kappa.abs());
    push("kinematics", "speed channel √(vx² + vy²)".into(), k.vx.hypot(k.vy));
    push("kinematics", "future heading change, deg".into(), heading_change(&s.future.cells));
    // Cells between a path's far end and the map's border (0: on it, as when the crop's edge
    // cut the path short).
    let to_border = |c: Option<&Cell>| c.map_or(f64::NAN, |&c| s.grid().border_distance(c) as f64);
    push("kinematics", "past's first cell to the map's border, cells".into(), to_border(s.past.cells.first()));
    push("kinematics", "future's last cell to the map's border, cells".into(), to_border(s.future.cells.last()));
    Measured { values, profiles: prof, autocorrelation: acf }
}

/// Per abscissa, the benchmark's quantiles of a family of curves.
fn curve_spread(curves: &[&Vec<f64>]) -> Vec<Spread> {
    let len = curves.first().map_or(0, |c| c.len());
    (0..len).map(|i| spread(&curves.iter().map(|c| c[i]).collect::<Vec<_>>())).collect()
}

/// Compares the benchmark samples `ours` with the real samples `real`.
///
/// # Panics
/// If either set is empty (callers load at least one sample of each).
pub fn compare(ours_label: &str, ours: &[Sample], real: &[Sample]) -> Comparison {
    use rayon::prelude::*;
    assert!(!ours.is_empty() && !real.is_empty(), "compare needs samples on both sides");
    let mo: Vec<Measured> = ours.par_iter().map(measure).collect();
    let mr: Vec<Measured> = real.iter().map(measure).collect();
    let measures: Vec<Measure> = (0..mo[0].values.len())
        .map(|i| {
            let ov: Vec<f64> = mo.iter().map(|m| m.values[i].value).collect();
            let rv: Vec<f64> = mr.iter().map(|m| m.values[i].value).collect();
            Measure {
                group: mo[0].values[i].group.to_string(),
                name: mo[0].values[i].name.clone(),
                ours: spread(&ov),
                real_rank: rv.iter().map(|&x| rank(&ov, x)).collect(),
                real: rv,
            }
        })
        .collect();
    let inside = measures
        .iter()
        .filter(|m| {
            m.real.iter().all(|&x| m.ours.p10 <= x && x <= m.ours.p90 || (m.ours.p10 == m.ours.p90 && x == m.ours.p10))
        })
        .count();
    let family = |name: &str, x: Vec<f64>, pick: &dyn Fn(&Measured) -> &Vec<f64>| Curves {
        name: name.to_string(),
        x,
        ours: curve_spread(&mo.iter().map(pick).collect::<Vec<_>>()),
        real: mr.iter().map(|m| pick(m).clone()).collect(),
    };
    let per_sample = ours
        .iter()
        .zip(&mo)
        .map(|(s, m)| (s, m, false))
        .chain(real.iter().zip(&mr).map(|(s, m)| (s, m, true)))
        .map(|(s, m, real)| SampleValues {
            sample: s.source.file_stem().map_or_else(|| s.source.display().to_string(), |f| f.to_string_lossy().into()),
            real,
            values: m.values.iter().map(|v| v.value).collect(),
        })
        .collect();
    let offsets: Vec<f64> = (-PROFILE_HALF_M..=PROFILE_HALF_M).map(|o| o as f64).collect();
    let lags: Vec<f64> = (0..=MAX_LAG).map(|k| k as f64).collect();
    Comparison {
        ours_label: ours_label.to_string(),
        ours_samples: ours.len(),
        real_files: real.iter().map(|s| s.source.display().to_string()).collect(),
        inside_share: inside as f64 / measures.len() as f64,
        measures,
        profiles: (0..CHANNELS.len()).map(|c| family(CHANNELS[c], offsets.clone(), &|m| &m.profiles[c])).collect(),
        autocorrelation: (0..ENV_CHANNELS)
            .map(|c| family(CHANNELS[c], lags.clone(), &|m| &m.autocorrelation[c]))
            .collect(),
        per_sample,
    }
}

/// A number with three significant digits, `—` when undefined.
fn num(v: f64) -> String {
    if !v.is_finite() {
        "—".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({} samples) beside {} real samples:",
            self.ours_label,
            self.ours_samples,
            self.real_files.len()
        )?;
        for (k, r) in self.real_files.iter().enumerate() {
            writeln!(f, "  real {}: {r}", k + 1)?;
        }
        writeln!(f, "{:<52} {:>24}   real (percentile rank in ours)", "measure", "ours p10 / p50 / p90")?;
        let mut group = "";
        for m in &self.measures {
            if m.group != group {
                group = &m.group;
                writeln!(f, "{group}")?;
            }
            let ours = format!("{} / {} / {}", num(m.ours.p10), num(m.ours.p50), num(m.ours.p90));
            let real: Vec<String> = m
                .real
                .iter()
                .zip(&m.real_rank)
                .map(|(v, r)| {
                    let flag = if *r < 5.0 || *r > 95.0 { " !" } else { "" };
                    format!("{} ({:.0}%{flag})", num(*v), r)
                })
                .collect();
            writeln!(f, "  {:<50} {:>24}   {}", m.name, ours, real.join("  "))?;
        }
        write!(
            f,
            "{:.0}% of the measures have every real value inside the benchmark's 10–90% band \
             (! marks a real value outside its 5–95% band)",
            100.0 * self.inside_share
        )
    }
}

/// Colours of the real samples' curves (orange, vermilion, reddish purple: colour-blind safe).
const REAL_COLOURS: [[u8; 3]; 3] = [[230, 159, 0], [213, 94, 0], [204, 121, 167]];
const OURS_LINE: [u8; 3] = [0, 114, 178];
const OURS_BAND: [u8; 3] = [190, 215, 235];

fn charts(curves: &[Curves], what: &str, x_label: &str) -> Vec<Image> {
    curves
        .iter()
        .map(|c| {
            let mut chart = Chart::new(&format!("{} {what}", c.name), x_label).band(
                c.x.clone(),
                c.ours.iter().map(|s| s.p10).collect(),
                c.ours.iter().map(|s| s.p90).collect(),
                OURS_BAND,
            );
            chart = chart.line(c.x.iter().zip(&c.ours).map(|(&x, s)| (x, s.p50)).collect(), OURS_LINE);
            for (k, r) in c.real.iter().enumerate() {
                chart = chart
                    .line(c.x.iter().copied().zip(r.iter().copied()).collect(), REAL_COLOURS[k % REAL_COLOURS.len()]);
            }
            chart.render(240, 150)
        })
        .collect()
}

/// Sample crops: per sample its RGB with the path, relative height and variance.
fn crops(samples: &[&Sample]) -> Vec<Image> {
    let mut out = Vec::new();
    for s in samples {
        let g = s.grid();
        let p = planes(s);
        let mut rgb = viz::sample_rgb(&s.feat, &s.past.cells, &s.future.cells);
        rgb = rgb.upscale(2);
        out.push(rgb);
        out.push(viz::heatmap(&p[0], g.rows, g.cols, Scale::Fixed(-5.0, 12.0)).upscale(2));
        out.push(viz::heatmap(&p[1], g.rows, g.cols, Scale::Fixed(0.0, 5.0)).upscale(2));
    }
    out
}

/// The comparison figure: crops of the real samples and of `examples` of ours (RGB with the
/// past path in red and the future in white, relative max height on −5…12 m, variance on
/// 0…5 m²), then the cross-path profiles and the autocorrelations, the benchmark's median in
/// blue over its 10–90% band and the real samples in orange, vermilion and purple.
pub fn figure(cmp: &Comparison, real: &[Sample], examples: &[&Sample]) -> Image {
    let shown: Vec<&Sample> = real.iter().chain(examples.iter().copied()).collect();
    let crop_grid = Image::grid(&crops(&shown), 6, 4);
    let mut panels = charts(&cmp.profiles, "across the path", "offset from the path, m");
    panels.extend(charts(&cmp.autocorrelation, "autocorrelation", "lag, cells"));
    let chart_grid = Image::grid(&panels, 6, 4);
    let legend_h = 24;
    let mut img = Image::new(
        crop_grid.width.max(chart_grid.width),
        legend_h + crop_grid.height + chart_grid.height,
        [255, 255, 255],
    );
    let mut col = 4;
    draw_text(&mut img, 4, col, "ours: median and 10-90% band", OURS_LINE);
    col += crate::plot::text_width("ours: median and 10-90% band") + 18;
    for (k, _) in real.iter().enumerate() {
        let label = format!("real {}", k + 1);
        draw_text(&mut img, 4, col, &label, REAL_COLOURS[k % REAL_COLOURS.len()]);
        col += crate::plot::text_width(&label) + 18;
    }
    draw_text(
        &mut img,
        14,
        4,
        "crops: rgb with past (red) and future (white), height -5..12 m, variance 0..5",
        [20, 20, 20],
    );
    img.blit(&crop_grid, legend_h, 0);
    img.blit(&chart_grid, legend_h + crop_grid.height, 0);
    img
}

/// Compares the `split` folder of the dataset in `dir` with the real samples in `real_dir`,
/// and writes the report as `compare_real.json`, every sample's measures as
/// `compare_real.csv` and the figure as `compare_real.png` into `dir`. The figure shows the
/// first four benchmark samples.
pub fn compare_with_real(dir: &Path, split: Split, real_dir: &Path) -> Result<Comparison> {
    let ours = real::load_samples(&dir.join(split.name()))?;
    let theirs = real::load_samples(real_dir)?;
    let cmp = compare(&format!("{} ({})", dir.display(), split.name()), &ours, &theirs);
    crate::io::write_json_atomic(&dir.join("compare_real.json"), &cmp)?;
    crate::io::write_atomic(&dir.join("compare_real.csv"), cmp.per_sample_csv().as_bytes())?;
    let examples: Vec<&Sample> = ours.iter().step_by((ours.len() / 4).max(1)).take(4).collect();
    figure(&cmp, &theirs, &examples).save_png(&dir.join("compare_real.png"))?;
    Ok(cmp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::sample::TimedPath;
    use crate::tensor::Tensor;

    /// A straight trail along row 40: bright, smooth and 4 m lower than its surroundings,
    /// 5 cells wide; the path runs down its middle.
    fn trail_sample(width: i64) -> Sample {
        trail_sample_on(width, 40)
    }

    /// [`trail_sample`] with the path along row `row`.
    fn trail_sample_on(width: i64, row: i64) -> Sample {
        let n = 80usize;
        let mut feat = vec![0f32; 5 * n * n];
        for i in 0..n {
            for j in 0..n {
                let on = ((i as i64) - 40).abs() <= width / 2;
                let k = i * n + j;
                feat[k] = if on { 100.0 } else { 104.0 };
                feat[n * n + k] = if on { 0.02 } else { 2.0 };
                for c in 2..5 {
                    feat[c * n * n + k] = if on { 200.0 } else { 100.0 };
                }
            }
        }
        let cells = |a: i64, b: i64| (a..b).map(|j| (row, j)).collect::<Vec<_>>();
        let times = |len: usize| (0..len).map(|t| t as f64 * 0.2).collect::<Vec<_>>();
        let past = cells(10, 40);
        let future = cells(40, 70);
        Sample {
            source: "trail.mat".into(),
            feat: Tensor::from_vec(&[5, n, n], feat).unwrap(),
            past: TimedPath { times: times(past.len()), cells: past },
            future: TimedPath { times: times(future.len()), cells: future },
            cover: None,
            cost: None,
        }
    }

    fn value(m: &Measured, name: &str) -> f64 {
        m.values.iter().find(|v| v.name.starts_with(name)).unwrap_or_else(|| panic!("no measure {name}")).value
    }

    #[test]
    fn a_known_trail_measures_its_width_depth_and_contrast() {
        let m = measure(&trail_sample(5));
        assert_eq!(value(&m, "trail width"), 5.0);
        assert!((value(&m, "trail brightness") - 100.0).abs() < 1e-9);
        assert!((value(&m, "height corridor depth") - 4.0).abs() < 1e-9);
        // Within 7 cells of the trail (10 of 80 rows off it) the ground is the trail's, 4 m
        // below; elsewhere every window's ground is the cell's own level.
        assert_eq!(value(&m, "height above the local ground, median"), 0.0);
        assert!((value(&m, "height above the local ground, 90th") - 4.0).abs() < 1e-9);
        // The ground beside the trail stands 4 m above the trail's (the local ground) from
        // 3 rows off the path, as far as the trail's cells reach into a 15 × 15 window.
        assert_eq!(value(&m, "distance from the path to tall cover"), 3.0);
        assert_eq!(value(&m, "share of the path within 3 m of tall cover"), 1.0);
        assert!((value(&m, "variance at the path") - 0.02).abs() < 1e-6);
        assert!(value(&m, "red contrast") > 2.0);
        assert!(value(&m, "variance contrast") < -2.0);
        // 30 past cells over 5.8 s; the chord is 29 m.
        assert_eq!(value(&m, "past cells"), 30.0);
        assert!((value(&m, "past chord speed") - 29.0 / 5.8).abs() < 1e-9);
        assert_eq!(value(&m, "future heading change"), 0.0);
        assert_eq!(value(&m, "share of NaN cells"), 0.0);
        // Along the trail the maps are constant, across it a step: long correlation.
        assert!(value(&m, "red autocorrelation length") > 5.0);
        let m9 = measure(&trail_sample(9));
        assert_eq!(value(&m9, "trail width"), 9.0);
        assert_eq!((value(&m, "path's distance"), value(&m, "that distance")), (0.0, 0.0));
        // Rows 36–44, the path on row 42: 2 m from the middle, 2 / 4.5 of the half width.
        let side = measure(&trail_sample_on(9, 42));
        assert_eq!(value(&side, "path's distance"), 2.0);
        assert!((value(&side, "that distance") - 2.0 / 4.5).abs() < 1e-12);
        // Travelling along increasing columns, the middle (row 40) is to the left of a path on
        // row 42 and to the right of one on row 38; a straight path does not swing.
        assert!((value(&side, "the band's middle, signed") - 2.0 / 4.5).abs() < 1e-12);
        let other = measure(&trail_sample_on(9, 38));
        assert!((value(&other, "the band's middle, signed") + 2.0 / 4.5).abs() < 1e-12);
        assert_eq!(value(&side, "its spread along the path"), 0.0);
        assert_eq!(value(&side, "the band's width, spread"), 0.0);
        // A flat, evenly bright band: the path is neither below it nor darker than any of it.
        assert_eq!(
            (value(&side, "path's height minus"), value(&side, "share of the band's cells brighter")),
            (0.0, 0.0)
        );
    }

    #[test]
    fn a_path_in_a_worn_line_is_below_and_darker_than_its_band() {
        // The path's row 42 of the 9-cell band (rows 36–44) worn 0.2 m lower and darker (180
        // against 200: still above the band's half height of 150).
        let mut s = trail_sample_on(9, 42);
        let n = 80;
        let mut feat = s.feat.data().to_vec();
        for j in 0..n {
            let k = 42 * n + j;
            feat[k] -= 0.2;
            for c in 2..5 {
                feat[c * n * n + k] = 180.0;
            }
        }
        s.feat = Tensor::from_vec(&[5, n, n], feat).unwrap();
        let m = measure(&s);
        assert!((value(&m, "path's height minus") + 0.2).abs() < 1e-4, "{}", value(&m, "path's height minus"));
        assert!((value(&m, "share of the band's cells brighter") - 8.0 / 9.0).abs() < 1e-12);
        assert_eq!(value(&m, "trail width"), 9.0);
    }

    #[test]
    fn white_noise_has_a_short_autocorrelation_and_a_large_residual() {
        let mut rng = crate::rng::stream(1, "compare-test", 0);
        use rand_distr::{Distribution, StandardNormal};
        let noise: Vec<f64> = (0..6400).map(|_| StandardNormal.sample(&mut rng)).collect();
        let r = autocorrelation(&noise, 80, 80);
        assert!((r[0] - 1.0).abs() < 1e-9);
        assert!(e_folding(&r) < 1.0, "{}", e_folding(&r));
        assert!((residual_sd(&noise, 80, 80) - (8.0f64 / 9.0).sqrt()).abs() < 0.05);
    }

    #[test]
    fn ranks_and_the_inside_share_flag_what_differs() {
        assert_eq!(rank(&[1.0, 2.0, 3.0, 4.0], 2.5), 50.0);
        assert_eq!(rank(&[1.0, 2.0, 3.0, 4.0], 0.0), 0.0);
        let ours: Vec<Sample> = (0..5).map(|_| trail_sample(5)).collect();
        let same = compare("ours", &ours, &[trail_sample(5)]);
        assert_eq!(same.inside_share, 1.0);
        let wide = compare("ours", &ours, &[trail_sample(11)]);
        let w = wide.measures.iter().find(|m| m.name.starts_with("trail width")).unwrap();
        assert_eq!((w.ours.p50, w.real[0], w.real_rank[0]), (5.0, 11.0, 100.0));
        assert!(wide.inside_share < 1.0);
        let text = wide.to_string();
        assert!(text.contains("trail width") && text.contains("(100% !)"), "{text}");
        let img = figure(&wide, &[trail_sample(11)], &[&ours[0]]);
        assert!(img.width > 0 && img.height > 0);
        // Per sample: a header and one line per sample, the real one last, a column per measure.
        let csv = wide.per_sample_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + 5 + 1);
        assert!(lines[0].starts_with("sample,set,\"") && lines[6].contains(",real,"), "{}", lines[6]);
        let width_col = 2 + wide.measures.iter().position(|m| m.name.starts_with("trail width")).unwrap();
        let cells = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
        assert_eq!(cells(lines[1]).len(), 2 + wide.measures.len());
        assert_eq!((cells(lines[1])[width_col].as_str(), cells(lines[6])[width_col].as_str()), ("5", "11"));
    }
}
