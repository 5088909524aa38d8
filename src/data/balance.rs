//! Trajectory-type balancing (the paper's §4.1: straight paths dominate the data).
//!
//! With balancing on, each epoch draws the same number of samples from every trajectory type
//! present (straight, small curve, large curve): `⌈n / k⌉` each for `n` training samples and `k`
//! types, so minority types are oversampled and the majority undersampled. Within a type,
//! samples are taken in a shuffled order and reshuffled when exhausted, so no sample repeats
//! before every sample of its type has been used. Without balancing an epoch is a permutation.

use super::schema::TrajectoryType;
use rand::seq::SliceRandom;
use rand::Rng;

/// The sample order of one epoch over items of the given types.
pub fn epoch_order<R: Rng>(types: &[TrajectoryType], balance: bool, rng: &mut R) -> Vec<usize> {
    let n = types.len();
    let mut order: Vec<usize> = if balance {
        let groups: Vec<Vec<usize>> =
            [TrajectoryType::Straight, TrajectoryType::SmallCurve, TrajectoryType::LargeCurve]
                .iter()
                .map(|t| (0..n).filter(|&i| types[i] == *t).collect::<Vec<_>>())
                .filter(|g| !g.is_empty())
                .collect();
        let share = n.div_ceil(groups.len().max(1));
        let mut out = Vec::with_capacity(share * groups.len());
        for mut g in groups {
            let mut drawn = 0;
            while drawn < share {
                g.shuffle(rng);
                let take = (share - drawn).min(g.len());
                out.extend_from_slice(&g[..take]);
                drawn += take;
            }
        }
        out
    } else {
        (0..n).collect()
    };
    order.shuffle(rng);
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use TrajectoryType::*;

    #[test]
    fn balanced_epochs_have_equal_shares_and_no_early_repeats() {
        let mut types = vec![Straight; 70];
        types.extend(vec![SmallCurve; 20]);
        types.extend(vec![LargeCurve; 10]);
        let mut rng = crate::rng::stream(1, "balance-test", 0);
        let order = epoch_order(&types, true, &mut rng);
        let count = |t| order.iter().filter(|&&i| types[i] == t).count();
        assert_eq!((count(Straight), count(SmallCurve), count(LargeCurve)), (34, 34, 34));
        // Straight samples are undersampled without repeats; large curves each appear 3–4 times.
        let mut straight: Vec<usize> = order.iter().copied().filter(|&i| types[i] == Straight).collect();
        straight.sort();
        straight.dedup();
        assert_eq!(straight.len(), 34);
        for i in 90..100 {
            let k = order.iter().filter(|&&j| j == i).count();
            assert!((3..=4).contains(&k), "sample {i} appears {k} times");
        }
    }

    #[test]
    fn unbalanced_epochs_are_permutations_and_missing_types_are_skipped() {
        let types = vec![Straight, Straight, LargeCurve];
        let mut rng = crate::rng::stream(2, "balance-test", 0);
        let mut order = epoch_order(&types, false, &mut rng);
        order.sort();
        assert_eq!(order, vec![0, 1, 2]);
        let order = epoch_order(&types, true, &mut rng);
        assert_eq!(order.len(), 4);
        assert_eq!(order.iter().filter(|&&i| i == 2).count(), 2);
    }
}
