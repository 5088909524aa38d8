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
    let mut traversable = Vec::with_capacity(n);
    for k in 0..n {
        let id = cover[k];
        let class =
            (id >= 0.0 && id.fract() == 0.0).then(|| Cover::from_id(id as usize)).flatten().ok_or_else(|| {
                Error::invalid(format!("{source}: field `cover`"), format!("cell {k} holds {id}, not a class id 0–6"))
            })?;
        if !reward[k].is_finite() || !cost[k].is_finite() {
            return Err(Error::invalid(
                source,
                format!("cell {k}: reward {} cost {} (must be finite)", reward[k], cost[k]),
            ));
        }
        traversable.push(!class.is_obstacle());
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
