//! The batches of a training run: which training samples each step sees, augmented and turned
//! into network inputs.
//!
//! Epochs are seeded permutations of the train split (or balanced by trajectory type, see
//! [`crate::data::balance`]), taken `batch_size` samples at a time across epoch boundaries.
//! Each sample of a batch is augmented (rotation, see [`crate::data::augment`]; and, with
//! probability `more_kinematic`, the authors' replacement of the environment channels by the
//! constants of a flat open area) and its ten input channels are computed. Every random draw
//! comes from a stream keyed by the seed, the step and the batch slot, so step `k`'s batch is
//! the same whether or not a run was resumed before it, whatever the thread count.

use crate::config::RunConfig;
use crate::data::augment;
use crate::data::balance::epoch_order;
use crate::data::dataset::{Dataset, Item};
use crate::data::features::{input_channels, kinematics_only};
use crate::data::schema::Split;
use crate::error::Result;
use crate::mdp::Cell;
use crate::tensor::Tensor;
use rand::RngExt;
use rayon::prelude::*;

/// One training sample prepared for a step.
pub struct Prepared {
    /// Ten input channels.
    pub input: Tensor<f32>,
    /// The (augmented) past path.
    pub past: Vec<Cell>,
    /// The (augmented) future path.
    pub future: Vec<Cell>,
    /// Where it came from.
    pub source: String,
}

/// Prepares items for the network: augmentation (when `rng_key` = (seed, step) is given) and
/// features.
pub fn prepare(items: &[&Item], cfg: &RunConfig, data: &Dataset, rng_key: Option<(u64, u64)>) -> Result<Vec<Prepared>> {
    items
        .par_iter()
        .enumerate()
        .map(|(slot, item)| {
            let (sample, more_kin) = match rng_key {
                Some((seed, step)) => {
                    let index = step * cfg.train.batch_size as u64 + slot as u64;
                    let mut rng = crate::rng::stream(seed, "augment", index);
                    let s = augment::augment(&item.sample, cfg.augment.rotation, &mut rng)?;
                    let p = cfg.augment.more_kinematic;
                    let mk = p > 0.0 && rng.random::<f64>() < p;
                    (s, mk)
                }
                None => (item.sample.clone(), false),
            };
            let (mut input, _) = input_channels(&sample, &data.norm, &cfg.features)?;
            if more_kin {
                kinematics_only(&mut input);
            }
            Ok(Prepared {
                input,
                past: sample.past.cells,
                future: sample.future.cells,
                source: sample.source.display().to_string(),
            })
        })
        .collect()
}

/// The inputs of prepared samples as one `[N, 10, H, W]` batch.
pub fn stack(prepared: &[Prepared]) -> Result<Tensor<f32>> {
    Tensor::stack(prepared.iter().map(|p| &p.input))
}

/// The batch sequence of one run (seeded epoch orders, computed as far as needed).
pub struct Batches<'a> {
    data: &'a Dataset,
    cfg: RunConfig,
    seed: u64,
    epochs: Vec<Vec<usize>>,
}

impl<'a> Batches<'a> {
    /// The batches of a run on `data` with `cfg` and `seed`.
    pub fn new(data: &'a Dataset, cfg: &RunConfig, seed: u64) -> Batches<'a> {
        Batches { data, cfg: cfg.clone(), seed, epochs: Vec::new() }
    }

    /// Indices into the train split of step `step`'s samples (1-based).
    fn indices(&mut self, step: u64) -> Vec<usize> {
        let train = self.data.split(Split::Train);
        let types: Vec<_> = train.iter().map(|i| i.info.trajectory_type).collect();
        let b = self.cfg.train.batch_size;
        let start = (step - 1) as usize * b;
        let mut out = Vec::with_capacity(b);
        let (mut epoch, mut offset) = (0usize, 0usize);
        while out.len() < b {
            while self.epochs.len() <= epoch {
                let mut rng = crate::rng::stream(self.seed, "epoch", self.epochs.len() as u64);
                self.epochs.push(epoch_order(&types, self.cfg.augment.balance, &mut rng));
            }
            let order = &self.epochs[epoch];
            let want = start + out.len();
            if want < offset + order.len() {
                out.push(order[want - offset]);
            } else {
                offset += order.len();
                epoch += 1;
            }
        }
        out
    }

    /// The prepared (augmented) batch of step `step` (1-based), as training sees it.
    pub fn get(&mut self, step: u64) -> Result<Vec<Prepared>> {
        let indices = self.indices(step);
        let train = self.data.split(Split::Train);
        let items: Vec<&Item> = indices.iter().map(|&i| &train[i]).collect();
        prepare(&items, &self.cfg, self.data, Some((self.seed, step)))
    }
}
