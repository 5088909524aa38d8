//! Realism of a dataset judged by a trained model (issue 4): the authors' published network is
//! applied unchanged to our samples, once with their environment channels and once with
//! channels 0–4 replaced by the constants the authors used to show kinematics alone. If the
//! benchmark looks like off-road data to their model, the environment should help it, as it
//! does on their two real samples (NLL 0.499 with, 0.616 without). Swapping one channel at a
//! time for its constant shows which channels carry the effect; the groups (situation,
//! trajectory type, speed, whether the path runs to the map's border) show where, and the
//! moves grouped by their distance from the border show where along the path.

use crate::config::RunConfig;
use crate::data::dataset::{Dataset, Item};
use crate::data::features::{input_channels, Normalisation, KINEMATICS_ONLY_ENV};
use crate::data::sample::{PathPolicy, ENV_CHANNELS};
use crate::data::schema::Split;
use crate::data::synthetic::config::StatsConfig;
use crate::error::Result;
use crate::mdp::grid::Grid;
use crate::method::Method;
use crate::metrics::{self, mean_ci, MeanCi};
use crate::nn::checkpoint::load_weights;
use crate::nn::NetworkConfig;
use crate::tensor::Tensor;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt;
use std::path::Path;

/// Mean NLL of one input variant and its paired difference to the full input.
#[derive(Clone, Debug, Serialize)]
pub struct Variant {
    /// What was replaced.
    pub name: String,
    /// Mean NLL over the samples.
    pub nll: MeanCi,
    /// Paired difference `variant − full` (positive: the replaced channels helped).
    pub minus_full: MeanCi,
}

/// One group's scores (a situation, a trajectory type or a speed band): NLL with every
/// channel, with kinematics alone, and their paired difference over its samples.
#[derive(Clone, Debug, Serialize)]
pub struct Group {
    /// The group (e.g. trail, large_curve, v ≥ 8 m/s).
    pub name: String,
    /// Its samples.
    pub samples: usize,
    /// With every channel.
    pub full: MeanCi,
    /// Channels 0–4 replaced by the authors' constants.
    pub kinematics_alone: MeanCi,
    /// Paired difference `kinematics alone − full` (positive: the environment helped).
    pub minus_full: MeanCi,
}

/// Demonstrated moves of one band and the environment's mean gain on them.
#[derive(Clone, Debug, Serialize)]
pub struct MoveGroup {
    /// The band (e.g. moves < 3 cells from the border).
    pub name: String,
    /// Moves in it.
    pub moves: usize,
    /// Mean of `log π(move)` with every channel − with kinematics alone.
    pub gain: MeanCi,
}

/// The realism report.
#[derive(Clone, Debug, Serialize)]
pub struct Realism {
    /// Samples scored.
    pub samples: usize,
    /// NLL of the uniform policy on the same samples.
    pub uniform_nll: MeanCi,
    /// With every channel.
    pub full: MeanCi,
    /// Channels 0–4 replaced by the authors' constants, then each alone.
    pub variants: Vec<Variant>,
    /// By situation (where known).
    pub by_situation: Vec<Group>,
    /// By trajectory type.
    pub by_trajectory_type: Vec<Group>,
    /// By speed at t0 (where known), in the bands of `kinirl dataset-stats`' junction table
    /// ([`StatsConfig::speed_band`]).
    pub by_speed: Vec<Group>,
    /// By whether the path runs to the map's border ([`crate::data::sample::Sample::path_at_edge`]: the past
    /// begins or the future ends there, as when the crop's edge cuts it short) or not.
    pub by_edge: Vec<Group>,
    /// Every demonstrated move by its cell's distance from the map's border: the mean gain
    /// `log π(move)` with every channel − with kinematics alone (positive: the environment
    /// helped; its interval treats the moves as independent, which those of one path are not);
    /// bands without a move are left out.
    pub by_border: Vec<MoveGroup>,
    /// Per sample: its NLL with every channel and under each input variant.
    pub per_sample: Vec<SampleVariants>,
}

/// One sample's scores.
#[derive(Clone, Debug, Serialize)]
pub struct SampleVariants {
    /// The sample's id.
    pub id: String,
    /// NLL with every channel.
    pub full: f64,
    /// NLL under each of [`Realism::variants`], in their order (the first is kinematics
    /// alone). On the authors' two real samples these show what a swap costs on data the
    /// authors' model was trained for: replacing blue alone costs it more than replacing every
    /// environment channel, so a swap's cost on a benchmark reads against these, not zero.
    pub variants: Vec<f64>,
}

impl SampleVariants {
    /// NLL with kinematics alone.
    pub fn kinematics_alone(&self) -> f64 {
        self.variants[0]
    }
}

/// An edit of the network input.
type Edit = Box<dyn Fn(&mut Tensor<f32>) + Sync>;

/// One item scored under an input variant.
struct Scored {
    /// Its NLL.
    nll: f64,
    /// `log π(a_t | s_t)` of each demonstrated move, in order.
    moves: Vec<f64>,
}

/// Each item scored for inputs transformed by `edit`.
fn score(
    method: &Method,
    items: &[Item],
    norm: &Normalisation,
    cfg: &RunConfig,
    edit: &(dyn Fn(&mut Tensor<f32>) + Sync),
) -> Result<Vec<Scored>> {
    items
        .par_iter()
        .map(|it| {
            let (mut x, _) = input_channels(&it.sample, norm, &cfg.features)?;
            edit(&mut x);
            let (_, policies) = method.run(&Tensor::stack([&x])?, cfg)?;
            let (p, path) = (&policies[0], &it.sample.future.cells);
            let nll = metrics::nll(p, path, &it.sample.source.display().to_string())?.value;
            // `nll` has checked that the path is 4-connected and on the grid.
            let moves = path
                .windows(2)
                .map(|w| p.log_prob(Grid::action_between(w[0], w[1]).expect("4-connected"), p.grid.index(w[0])))
                .collect();
            Ok(Scored { nll, moves })
        })
        .collect()
}

/// Bands of a move's distance (cells) from the map's border, for [`Realism::by_border`].
const BORDER_BANDS: [usize; 4] = [3, 6, 10, 15];

fn set_channel(x: &mut Tensor<f32>, c: usize, v: f32) {
    let hw = x.shape()[1] * x.shape()[2];
    x.data_mut()[c * hw..(c + 1) * hw].iter_mut().for_each(|o| *o = v);
}

/// Scores `items` with and without their environment channels; `bands` gives the speed bands
/// of [`Realism::by_speed`].
pub fn realism(
    method: &Method,
    items: &[Item],
    norm: &Normalisation,
    cfg: &RunConfig,
    bands: &StatsConfig,
) -> Result<Realism> {
    let scored = score(method, items, norm, cfg, &|_| {})?;
    let full: Vec<f64> = scored.iter().map(|s| s.nll).collect();
    let uniform: Vec<f64> = items.iter().map(|it| crate::evaluate::uniform_nll(it.sample.future.cells.len())).collect();
    let mut variants = Vec::new();
    let names = ["max height", "height variance", "red", "green", "blue"];
    let all = |x: &mut Tensor<f32>| (0..ENV_CHANNELS).for_each(|c| set_channel(x, c, KINEMATICS_ONLY_ENV[c]));
    let mut edits: Vec<(String, Edit)> = vec![("channels 0–4 (kinematics alone)".into(), Box::new(all))];
    for (c, name) in names.iter().enumerate() {
        edits.push((
            format!("channel {c} ({name})"),
            Box::new(move |x: &mut Tensor<f32>| set_channel(x, c, KINEMATICS_ONLY_ENV[c])),
        ));
    }
    let mut per_variant: Vec<Vec<f64>> = Vec::new();
    let mut moves_alone = Vec::new();
    for (name, edit) in &edits {
        let variant = score(method, items, norm, cfg, edit.as_ref())?;
        let v: Vec<f64> = variant.iter().map(|s| s.nll).collect();
        if per_variant.is_empty() {
            moves_alone = variant;
        }
        let diff: Vec<f64> = v.iter().zip(&full).map(|(a, b)| a - b).collect();
        variants.push(Variant { name: name.clone(), nll: mean_ci(&v), minus_full: mean_ci(&diff) });
        per_variant.push(v);
    }
    let kinematics_alone = &per_variant[0];
    // The groups of the items that `key` labels, ordered by the labels' (rank, name).
    let groups = |key: &dyn Fn(&Item) -> Option<(u8, String)>| -> Vec<Group> {
        let mut labels: Vec<(u8, String)> = items.iter().filter_map(key).collect();
        labels.sort();
        labels.dedup();
        labels
            .into_iter()
            .map(|label| {
                let idx: Vec<usize> = (0..items.len()).filter(|&i| key(&items[i]).as_ref() == Some(&label)).collect();
                let pick = |f: &dyn Fn(usize) -> f64| mean_ci(&idx.iter().map(|&i| f(i)).collect::<Vec<_>>());
                Group {
                    name: label.1,
                    samples: idx.len(),
                    full: pick(&|i| full[i]),
                    kinematics_alone: pick(&|i| kinematics_alone[i]),
                    minus_full: pick(&|i| kinematics_alone[i] - full[i]),
                }
            })
            .collect()
    };
    let by_situation = groups(&|i| i.info.situation.map(|s| (0, s.name().to_string())));
    let by_trajectory_type = groups(&|i| Some((0, i.info.trajectory_type.name().to_string())));
    let (slow, fast) = (bands.slow_speed_mps, bands.fast_speed_mps);
    let labels = [format!("v ≤ {slow} m/s"), format!("{slow} < v < {fast} m/s"), format!("v ≥ {fast} m/s")];
    let by_speed = groups(&|i| i.info.speed_mps.map(|v| bands.speed_band(v)).map(|b| (b as u8, labels[b].clone())));
    let edge = ["path inside the map", "path at its edge"];
    let by_edge = groups(&|i| {
        let at = i.sample.path_at_edge();
        Some((u8::from(at), edge[usize::from(at)].to_string()))
    });
    // Every demonstrated move's gain from the environment, by its cell's distance from the
    // map's border.
    let mut gains: Vec<Vec<f64>> = vec![Vec::new(); BORDER_BANDS.len() + 1];
    for ((it, f), k) in items.iter().zip(&scored).zip(&moves_alone) {
        let g = it.sample.grid();
        for (t, &c) in it.sample.future.cells.iter().enumerate().take(f.moves.len()) {
            let d = g.border_distance(c) as usize;
            gains[BORDER_BANDS.partition_point(|&b| b <= d)].push(f.moves[t] - k.moves[t]);
        }
    }
    let by_border = gains
        .iter()
        .enumerate()
        .filter(|(_, v)| !v.is_empty())
        .map(|(b, v)| MoveGroup {
            name: match b {
                0 => format!("moves < {} cells from the border", BORDER_BANDS[0]),
                b if b == BORDER_BANDS.len() => format!("moves ≥ {} cells from the border", BORDER_BANDS[b - 1]),
                b => format!("moves {}–{} cells from the border", BORDER_BANDS[b - 1], BORDER_BANDS[b] - 1),
            },
            moves: v.len(),
            gain: mean_ci(v),
        })
        .collect();
    let per_sample = (0..items.len())
        .map(|i| SampleVariants {
            id: items[i].info.id.clone(),
            full: full[i],
            variants: per_variant.iter().map(|v| v[i]).collect(),
        })
        .collect();
    Ok(Realism {
        samples: items.len(),
        uniform_nll: mean_ci(&uniform),
        full: mean_ci(&full),
        variants,
        by_situation,
        by_trajectory_type,
        by_speed,
        by_edge,
        by_border,
        per_sample,
    })
}

impl fmt::Display for Realism {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = |m: &MeanCi| m.display(3);
        write!(f, "  uniform policy               NLL {}", d(&self.uniform_nll))?;
        write!(f, "\n  with every channel           NLL {}", d(&self.full))?;
        for v in &self.variants {
            write!(f, "\n  {:<32} NLL {}   minus full {}", v.name, d(&v.nll), d(&v.minus_full))?;
        }
        for s in self.by_situation.iter().chain(&self.by_trajectory_type).chain(&self.by_speed).chain(&self.by_edge) {
            write!(
                f,
                "\n  {:<16} ({:>3} samples) with every channel {}   kinematics alone {}   minus full {}",
                s.name,
                s.samples,
                d(&s.full),
                d(&s.kinematics_alone),
                d(&s.minus_full)
            )?;
        }
        for m in &self.by_border {
            write!(
                f,
                "\n  {:<36} ({:>4} moves) log-probability with every channel − kinematics alone {}",
                m.name,
                m.moves,
                d(&m.gain)
            )?;
        }
        Ok(())
    }
}

/// The judging model: `weights`, or the authors' published one in the reference folder (see
/// [`crate::io::find_reference_dir`]).
fn judge(weights: Option<&Path>) -> Result<Method> {
    let weights = match weights {
        Some(w) => w.to_path_buf(),
        None => crate::io::authors_weights("realism")?,
    };
    Ok(Method::trained(load_weights(&weights, &NetworkConfig::default())?))
}

/// `kinirl realism --data`: the model `weights` (by default the authors' published one) on one
/// split of the dataset in `data`, with its own normalisation; writes `realism.json` into `data`.
pub fn realism_of_dataset(data: &Path, weights: Option<&Path>, split: Split) -> Result<Realism> {
    let ds = Dataset::load(data, PathPolicy::Error)?;
    let method = judge(weights)?;
    let bands = ds.manifest.as_ref().map_or_else(StatsConfig::default, |m| m.config.stats.clone());
    let r = realism(&method, ds.split(split), &ds.norm, &RunConfig::default(), &bands)?;
    crate::io::write_json_atomic(&data.join("realism.json"), &r)?;
    Ok(r)
}

/// `kinirl realism --samples`: the model `weights` on every sample of a directory in the
/// authors' layout (such as their two real samples, see [`crate::data::real`]), normalised
/// with `mean_std` — for a model trained here, its benchmark's `data_mean_std.mat`, as the
/// transfer check does — e.g. to see which channels it reads to its cost on real data. Writes
/// nothing: the directory may be the read-only reference folder.
pub fn realism_of_samples(samples: &Path, mean_std: &Path, weights: Option<&Path>) -> Result<Realism> {
    let items: Vec<Item> = crate::data::real::load_samples(samples)?.into_iter().map(Item::unlabelled).collect();
    let norm = Normalisation::read(mean_std)?;
    realism(&judge(weights)?, &items, &norm, &RunConfig::default(), &StatsConfig::default())
}
