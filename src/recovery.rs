//! Reward recovery: does a learned reward map rank the terrain as the true cost map does?
//!
//! The synthetic benchmark stores every cell's cover class and traversal cost with each sample
//! (`data::synthetic::cover`), which real data never has. For a max-ent IRL method (Alg. 1)
//! the network's output *is* a reward map, so two scores ask whether it learned the terrain:
//!
//! * **Spearman's ρ** between the reward and `−cost` over the crop's traversable cells (ranks
//!   with ties averaged: the cost takes a handful of values, one per class);
//! * **AUC** of the reward for telling traversable cells from obstacles (bushes, trees, rocks):
//!   the probability that a random traversable cell has a higher reward than a random obstacle
//!   (ties count one half), by the Mann–Whitney rank sum.
//!
//! What they do not say. A reward is identifiable only up to potential-based shaping (Ng et al.
//! 1999) and, in max-ent IRL on a finite horizon, only where demonstrations reach: a reward
//! that orders cells unlike the cost can still give the right policy. With kinematic channels
//! (`ours`) the reward also carries a heading term — cells ahead of the vehicle score higher
//! whatever their cover — which lowers ρ without any error about the terrain. So: high ρ and
//! AUC say the network learned the terrain; low values do not prove it did not.

use crate::data::synthetic::cover::Cover;
use crate::error::{Error, Result};
use crate::plot::draw_text;
use crate::viz::{heatmap, Image, Scale};
use serde::{Deserialize, Serialize};

/// The two recovery scores of one sample; NaN (`null` in JSON) where undefined.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recovery {
    /// Spearman's ρ between reward and −cost over traversable cells (undefined when either is
    /// constant there).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub spearman: f64,
    /// AUC of the reward for traversable vs obstacle cells (undefined without both kinds).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub auc: f64,
}

/// The recovery scores of `reward` against a sample's ground truth `cost` and `cover` (class
/// ids, see [`Cover`]), all row-major over the same grid. `source` names the sample in errors.
pub fn reward_recovery(reward: &[f64], cost: &[f32], cover: &[f32], source: &str) -> Result<Recovery> {
    let n = reward.len();
    if cost.len() != n || cover.len() != n {
        return Err(Error::invalid(
            source,
            format!("reward has {n} cells but cost has {} and cover {}", cost.len(), cover.len()),
        ));
    }
    let traversable = traversable(cover, source)?;
    if let Some(k) = (0..n).find(|&k| !reward[k].is_finite() || !cost[k].is_finite()) {
        return Err(Error::invalid(
            source,
            format!("cell {k}: reward {} cost {} (must be finite)", reward[k], cost[k]),
        ));
    }
    let free: Vec<usize> = (0..n).filter(|&k| traversable[k]).collect();
    let r: Vec<f64> = free.iter().map(|&k| reward[k]).collect();
    let c: Vec<f64> = free.iter().map(|&k| -f64::from(cost[k])).collect();
    let spearman = pearson(&ranks(&r), &ranks(&c));
    let all = ranks(reward);
    let n_pos = free.len() as f64;
    let n_neg = (n - free.len()) as f64;
    let rank_sum: f64 = free.iter().map(|&k| all[k]).sum();
    let auc =
        if n_pos > 0.0 && n_neg > 0.0 { (rank_sum - n_pos * (n_pos + 1.0) / 2.0) / (n_pos * n_neg) } else { f64::NAN };
    Ok(Recovery { spearman, auc })
}

/// Whether each cell of a `cover` map (class ids, see [`Cover`]) is traversable.
fn traversable(cover: &[f32], source: &str) -> Result<Vec<bool>> {
    cover
        .iter()
        .enumerate()
        .map(|(k, &id)| {
            let class = (id >= 0.0 && id.fract() == 0.0).then(|| Cover::from_id(id as usize)).flatten();
            class.map(|c| !c.is_obstacle()).ok_or_else(|| {
                Error::invalid(format!("{source}: field `cover`"), format!("cell {k} holds {id}, not a class id 0–6"))
            })
        })
        .collect()
}

/// Colour of obstacle cells in [`recovery_figure`]'s true-cost panels.
pub const OBSTACLE: [u8; 3] = [150, 30, 30];

/// Pixels per cell in [`recovery_figure`].
const ZOOM: usize = 2;

/// One test sample of [`recovery_figure`]: its ground truth and each method's learned reward
/// (row-major, `rows × cols` cells), in the order of the figure's method names.
pub struct FigureSample<'a> {
    /// The sample's name, for errors.
    pub source: String,
    /// Traversal cost per cell.
    pub cost: &'a [f32],
    /// Cover class per cell.
    pub cover: &'a [f32],
    /// One reward map per method.
    pub rewards: Vec<Vec<f64>>,
}

/// Learned reward beside the true cost map (issue 18): one row per sample; the first panel is
/// `−cost` over the traversable cells (viridis, bright = cheap) with obstacles in
/// [`OBSTACLE`], then each method's reward, each panel on its own linear scale (a reward is
/// identifiable only up to shaping, so only its ordering is comparable to the cost's).
pub fn recovery_figure(methods: &[String], samples: &[FigureSample], rows: usize, cols: usize) -> Result<Image> {
    let header = 12;
    let (pw, ph) = (cols * ZOOM, rows * ZOOM);
    let gap = 4;
    let width = (methods.len() + 1) * (pw + gap) + gap;
    let mut img = Image::new(width, header + samples.len() * (ph + gap) + gap, [255, 255, 255]);
    let titles = std::iter::once("-cost (true)").chain(methods.iter().map(String::as_str));
    for (i, title) in titles.enumerate() {
        draw_text(&mut img, 2, gap + i * (pw + gap), title, [0, 0, 0]);
    }
    let n = rows * cols;
    for (r, s) in samples.iter().enumerate() {
        if s.cost.len() != n
            || s.cover.len() != n
            || s.rewards.len() != methods.len()
            || s.rewards.iter().any(|m| m.len() != n)
        {
            return Err(Error::invalid(
                &s.source,
                format!("the figure needs {n} cells of cost, cover and each method's reward map"),
            ));
        }
        let free = traversable(s.cover, &s.source)?;
        let cheap: Vec<f64> = s.cost.iter().map(|&c| -f64::from(c)).collect();
        let (lo, hi) = (0..n)
            .filter(|&k| free[k])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), k| (a.min(cheap[k]), b.max(cheap[k])));
        let mut truth = heatmap(&cheap, rows, cols, Scale::Fixed(lo, hi));
        (0..n).filter(|&k| !free[k]).for_each(|k| truth.put(k / cols, k % cols, OBSTACLE));
        let top = header + gap + r * (ph + gap);
        img.blit(&truth.upscale(ZOOM), top, gap);
        for (m, reward) in s.rewards.iter().enumerate() {
            img.blit(&heatmap(reward, rows, cols, Scale::Auto).upscale(ZOOM), top, gap + (m + 1) * (pw + gap));
        }
    }
    Ok(img)
}

/// Ranks 1..n of `v`, ties given their average rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            out[k] = rank;
        }
        i = j + 1;
    }
    out
}

/// Pearson's correlation; NaN when either side is constant or empty.
fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa > 0.0 && sbb > 0.0 {
        sab / (saa * sbb).sqrt()
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×3 crop: trail, dirt, short grass, tall grass and three obstacles.
    fn truth() -> (Vec<f32>, Vec<f32>) {
        let cover = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 2.0, 0.0];
        let cost = vec![0.0, 0.3, 0.5, 2.0, 1000.0, 1000.0, 1000.0, 0.5, 0.0];
        (cover, cost)
    }

    #[test]
    fn the_figure_puts_truth_and_reward_side_by_side() {
        let (cover, cost) = truth();
        let reward: Vec<f64> = cost.iter().map(|&c| -f64::from(c)).collect();
        let sample = FigureSample { source: "t".into(), cost: &cost, cover: &cover, rewards: vec![reward] };
        let img = recovery_figure(&["ours".into()], &[sample], 3, 3).unwrap();
        let px = |row: usize, col: usize| {
            let i = (row * img.width + col) * 3;
            [img.rgb[i], img.rgb[i + 1], img.rgb[i + 2]]
        };
        // Truth panel at column 4, rows from 16; cell (r, c) is pixel (16 + 2r, 4 + 2c).
        assert_eq!(px(16, 4), crate::viz::viridis(1.0), "the cheapest traversable cell is brightest");
        assert_eq!(px(16 + 2, 4 + 2), OBSTACLE, "cell (1, 1) holds an obstacle");
        // The reward panel starts one panel (6 px) and a gap (4 px) further right.
        assert_eq!(px(16, 14), crate::viz::viridis(1.0));
        let bad = FigureSample { source: "t".into(), cost: &cost, cover: &cover, rewards: vec![] };
        assert!(recovery_figure(&["ours".into()], &[bad], 3, 3).is_err());
    }

    #[test]
    fn a_reward_equal_to_minus_cost_recovers_perfectly() {
        let (cover, cost) = truth();
        let reward: Vec<f64> = cost.iter().map(|&c| -f64::from(c)).collect();
        let r = reward_recovery(&reward, &cost, &cover, "t").unwrap();
        assert!((r.spearman - 1.0).abs() < 1e-12, "{r:?}");
        assert!((r.auc - 1.0).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn an_inverted_reward_scores_minus_one_and_zero_and_a_constant_one_is_undefined_and_half() {
        let (cover, cost) = truth();
        let inverted: Vec<f64> = cost.iter().map(|&c| f64::from(c)).collect();
        let r = reward_recovery(&inverted, &cost, &cover, "t").unwrap();
        assert!((r.spearman + 1.0).abs() < 1e-12 && r.auc.abs() < 1e-12, "{r:?}");
        let flat = reward_recovery(&[0.5; 9], &cost, &cover, "t").unwrap();
        assert!(flat.spearman.is_nan() && (flat.auc - 0.5).abs() < 1e-12, "{flat:?}");
    }

    #[test]
    fn ties_take_their_average_rank() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn bad_ground_truth_is_named() {
        let (mut cover, cost) = truth();
        cover[4] = 9.0;
        let e = reward_recovery(&[0.0; 9], &cost, &cover, "s.mat").unwrap_err().to_string();
        assert!(e.contains("s.mat") && e.contains("cover") && e.contains("cell 4"), "{e}");
        let e = reward_recovery(&[0.0; 8], &cost, &truth().0, "s.mat").unwrap_err().to_string();
        assert!(e.contains("8 cells"), "{e}");
    }
}
