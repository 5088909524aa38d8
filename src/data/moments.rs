//! Means and population standard deviations, accumulated one value at a time and merged in a
//! fixed order (so that parallel partial sums give the same result whatever the thread count):
//! the normalisation written with a generated dataset, and the statistics of `dataset-stats`.

/// A mean and a population standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

/// Count, sum and sum of squares of a stream of values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    n: f64,
    sum: f64,
    sum_sq: f64,
}

impl Moments {
    /// Adds one value.
    pub fn add(&mut self, v: f64) {
        self.n += 1.0;
        self.sum += v;
        self.sum_sq += v * v;
    }

    /// Adds another accumulator's values (after this one's).
    pub fn merge(&mut self, o: &Moments) {
        self.n += o.n;
        self.sum += o.sum;
        self.sum_sq += o.sum_sq;
    }

    /// Number of values added.
    pub fn count(&self) -> usize {
        self.n as usize
    }

    /// Mean and population standard deviation, `sqrt(E[v²] − E[v]²)` (clamped at zero against
    /// round-off); NaN without values.
    pub fn mean_std(&self) -> MeanStd {
        let mean = self.sum / self.n;
        MeanStd { mean, std: (self.sum_sq / self.n - mean * mean).max(0.0).sqrt() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn population_statistics_and_merging_in_parts() {
        let mut all = Moments::default();
        let (mut a, mut b) = (Moments::default(), Moments::default());
        for (i, v) in [1.0, 2.0, 3.0, 4.0].into_iter().enumerate() {
            all.add(v);
            if i < 2 { &mut a } else { &mut b }.add(v);
        }
        a.merge(&b);
        assert_eq!(a, all);
        assert_eq!(all.count(), 4);
        let s = all.mean_std();
        assert!((s.mean - 2.5).abs() < 1e-12 && (s.std - 1.25f64.sqrt()).abs() < 1e-12, "{s:?}");
        let mut constant = Moments::default();
        (0..3).for_each(|_| constant.add(10.0));
        assert_eq!(constant.mean_std(), MeanStd { mean: 10.0, std: 0.0 });
        assert!(Moments::default().mean_std().mean.is_nan());
    }
}
