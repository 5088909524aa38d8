//! A dataset on disk: its splits, samples, normalisation and per-sample labels.
//!
//! Two layouts are read:
//!
//! * a synthetic benchmark directory (see [`super::synthetic`]): `manifest.json` lists every
//!   sample with its split, trajectory type, situation, speed and junction label;
//! * a plain directory in the authors' style: `train/`, `val/` and `test/` folders of `.mat`
//!   samples. Trajectory types are then computed from the future cell path
//!   ([`TrajectoryType::of_cells`]); situation and speed are unknown.
//!
//! Both need `data_mean_std.mat` (the training split's normalisation) at the top level. The
//! grid is the samples' own: every sample of a dataset must have the same.
//!
//! A dataset is identified by its [`fingerprint`]: that of the files [`Dataset::load`] reads
//! (see [`crate::fingerprint`]), not of its path, so that runs on it are reused only while its
//! contents stay the same.

use super::features::Normalisation;
use super::sample::{PathPolicy, Sample};
use super::schema::{Manifest, Situation, Split, TrajectoryType};
use crate::error::{Error, Result};
use crate::mdp::grid::Grid;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Labels of one sample (what the manifest knows, or what the path tells).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ItemInfo {
    /// Identifier (file stem for plain directories).
    pub id: String,
    /// straight / small_curve / large_curve.
    pub trajectory_type: TrajectoryType,
    /// trail / junction / clearing, when known.
    pub situation: Option<Situation>,
    /// Speed at t0 (m/s), when known.
    pub speed_mps: Option<f64>,
    /// For junction samples: whether the vehicle took a turning branch.
    pub turned: Option<bool>,
}

/// A sample with its labels.
#[derive(Clone, Debug)]
pub struct Item {
    /// The demonstration.
    pub sample: Sample,
    /// Its labels.
    pub info: ItemInfo,
}

impl Item {
    /// A sample of a plain directory: its id its file's stem, its trajectory type from its
    /// future, no situation, speed or junction labels.
    pub fn unlabelled(sample: Sample) -> Item {
        let info = ItemInfo {
            id: sample.source.file_stem().map(|x| x.to_string_lossy().to_string()).unwrap_or_default(),
            trajectory_type: TrajectoryType::of_cells(&sample.future.cells),
            situation: None,
            speed_mps: None,
            turned: None,
        };
        Item { sample, info }
    }
}

/// A loaded dataset.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Where it was read from.
    pub dir: PathBuf,
    /// The training split's normalisation.
    pub norm: Normalisation,
    /// The manifest, for synthetic datasets.
    pub manifest: Option<Manifest>,
    /// The content fingerprint of its files (see [`fingerprint`]).
    pub fingerprint: String,
    grid: Grid,
    splits: [Vec<Item>; 3],
}

fn split_index(s: Split) -> usize {
    match s {
        Split::Train => 0,
        Split::Val => 1,
        Split::Test => 2,
    }
}

/// The `.mat` samples of one split of a plain directory, sorted.
fn plain_split_files(dir: &Path, s: Split) -> Result<Vec<PathBuf>> {
    let sub = dir.join(s.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(&sub)
        .map_err(|e| Error::io(&sub, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mat"))
        .collect();
    files.sort();
    Ok(files)
}

/// The content fingerprint of the dataset in `dir`: of the files [`Dataset::load`] reads — the
/// normalisation, the manifest and the samples it lists, or every split's `.mat` samples —
/// with their paths relative to `dir`. Other files (previews, comparisons) do not count.
pub fn fingerprint(dir: &Path) -> Result<String> {
    let mut files = vec![dir.join("data_mean_std.mat")];
    if dir.join("manifest.json").is_file() {
        files.push(dir.join("manifest.json"));
        files.extend(Manifest::read(dir)?.samples.iter().map(|s| dir.join(&s.file)));
    } else {
        for s in Split::ALL {
            files.extend(plain_split_files(dir, s)?);
        }
    }
    crate::fingerprint::of_files(dir, &files).map_err(|(p, e)| Error::io(&p, e))
}

impl Dataset {
    /// Loads every split of the dataset in `dir` (samples in parallel, order preserved).
    pub fn load(dir: &Path, policy: PathPolicy) -> Result<Dataset> {
        let norm = Normalisation::read(&dir.join("data_mean_std.mat"))?;
        let mut splits: [Vec<Item>; 3] = Default::default();
        let manifest = if dir.join("manifest.json").is_file() { Some(Manifest::read(dir)?) } else { None };
        match &manifest {
            Some(m) => {
                let items: Vec<(Split, Item)> = m
                    .samples
                    .par_iter()
                    .map(|info| {
                        let sample = Sample::read(&dir.join(&info.file), policy)?;
                        let item_info = ItemInfo {
                            id: info.id.clone(),
                            trajectory_type: info.trajectory_type,
                            situation: Some(info.situation),
                            speed_mps: Some(info.speed_mps),
                            turned: info.junction.as_ref().map(|j| j.turned),
                        };
                        Ok((info.split, Item { sample, info: item_info }))
                    })
                    .collect::<Result<_>>()?;
                for (s, item) in items {
                    splits[split_index(s)].push(item);
                }
            }
            None => {
                for s in Split::ALL {
                    splits[split_index(s)] = plain_split_files(dir, s)?
                        .par_iter()
                        .map(|f| Ok(Item::unlabelled(Sample::read(f, policy)?)))
                        .collect::<Result<_>>()?;
                }
            }
        }
        let Some(first) = splits[0].first() else {
            return Err(Error::invalid(format!("dataset {}", dir.display()), "the train split is empty"));
        };
        let grid = first.sample.grid();
        if let Some(other) = splits.iter().flatten().find(|i| i.sample.grid() != grid) {
            let g = other.sample.grid();
            return Err(Error::format(
                &other.sample.source,
                "feat",
                format!("a {}×{} grid, but the dataset's is {}×{}", g.rows, g.cols, grid.rows, grid.cols),
            ));
        }
        Ok(Dataset { dir: dir.to_path_buf(), norm, manifest, fingerprint: fingerprint(dir)?, grid, splits })
    }

    /// The grid every sample of the dataset has.
    pub fn grid(&self) -> Grid {
        self.grid
    }

    /// The items of one split.
    pub fn split(&self, s: Split) -> &[Item] {
        &self.splits[split_index(s)]
    }
}
