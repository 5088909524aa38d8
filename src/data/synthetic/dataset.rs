//! Generating a dataset directory: samples in the authors' MAT layout, splits by scene, the
//! training split's normalisation, and the manifest.
//!
//! ```text
//! DIR/manifest.json          generator config (resolved), seed, code version, scenes, samples
//! DIR/data_mean_std.mat      train-split mean and population std of variance, red, green, blue
//! DIR/{train,val,test}/<id>.mat
//! DIR/preview/*.png          (write_preview)
//! ```
//!
//! A sample file holds `feat` float32 (5, g, g) — max height, height variance, red, green,
//! blue —, `past_traj` and `future_traj` float64 (n, 4) — `[row, column, unix entry time, 0]`,
//! `future_traj[0] = (g/2, g/2)` —, `cover` float32 (g, g) class ids (see [`Cover`]) and
//! `cost` float32 (g, g) traversal costs (obstacles carry the configured sentinel, 1000 by
//! default). Scenes are assigned to splits by a seeded shuffle of their indices, so no scene
//! is in two splits. Scenes are generated in parallel, but every random draw comes from a
//! stream named by the scene (and route), so the bytes do not depend on the thread count.

use super::config::GeneratorConfig;
use super::cover::Cover;
use super::scene;
use super::sensor::channel;
use crate::data::features::Normalisation;
use crate::data::mat::{write_mat, MatVar};
use crate::data::moments::Moments;
use crate::data::schema::{ClassInfo, Manifest, SampleInfo, SceneInfo, Split, FORMAT};
use crate::error::{Error, Result};
use crate::rng::stream;
use rand::RngExt;
use rayon::prelude::*;
use std::path::Path;

/// Names of the normalised channels and their feature channel, as in `data_mean_std.mat`.
pub const NORMALISED: [(&str, usize); 4] =
    [("variance", channel::VARIANCE), ("red", channel::RED), ("green", channel::GREEN), ("blue", channel::BLUE)];

/// The split of every scene: a seeded shuffle, then the first `train` fraction, the next `val`.
pub fn scene_splits(config: &GeneratorConfig, seed: u64) -> Vec<Split> {
    let n = config.scene_count();
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = stream(seed, "splits", 0);
    for k in (1..n).rev() {
        order.swap(k, rng.random_range(0..=k));
    }
    let n_val = ((config.splits.val * n as f64).round() as usize).max(1);
    let n_test = ((config.splits.test * n as f64).round() as usize).max(1);
    let n_train = n - n_val - n_test;
    let mut splits = vec![Split::Train; n];
    for (rank, &s) in order.iter().enumerate() {
        splits[s] = if rank < n_train {
            Split::Train
        } else if rank < n_train + n_val {
            Split::Val
        } else {
            Split::Test
        };
    }
    splits
}

/// Adds the normalised channels of a sample's `feat` (`cells` cells per channel), one
/// accumulator per channel of [`NORMALISED`].
fn add_feat(moments: &mut [Moments; 4], feat: &[f32], cells: usize) {
    for (m, &(_, ch)) in moments.iter_mut().zip(&NORMALISED) {
        feat[ch * cells..(ch + 1) * cells].iter().for_each(|&v| m.add(f64::from(v)));
    }
}

/// A path as an `(n, 4)` row-major `[x, y, t, 0]` array.
fn path_rows(visits: &[super::raster::Visit]) -> Vec<f64> {
    visits.iter().flat_map(|v| [v.cell[0] as f64, v.cell[1] as f64, v.t, 0.0]).collect()
}

/// Generates scene `scene` and writes its samples.
fn write_scene(
    out: &Path,
    config: &GeneratorConfig,
    seed: u64,
    scene: usize,
    split: Split,
) -> Result<(SceneInfo, Vec<SampleInfo>, [Moments; 4])> {
    let run = scene::run(config, seed, scene)?;
    let g = config.grid;
    let mut infos = Vec::with_capacity(run.samples.len());
    let mut moments = [Moments::default(); 4];
    for s in run.samples {
        let id = format!("s{scene:04}_{:03}", s.index);
        let file = format!("{}/{id}.mat", split.name());
        write_mat(
            &out.join(&file),
            &[
                MatVar::f32("feat", &[5, g, g], s.feat.clone()),
                MatVar::f64("past_traj", &[s.cut.past.len(), 4], path_rows(&s.cut.past)),
                MatVar::f64("future_traj", &[s.cut.future.len(), 4], path_rows(&s.cut.future)),
                MatVar::f32("cover", &[g, g], s.cover),
                MatVar::f32("cost", &[g, g], s.cost),
            ],
        )?;
        if split == Split::Train {
            add_feat(&mut moments, &s.feat, g * g);
        }
        infos.push(SampleInfo {
            id,
            file,
            split,
            scene,
            route: s.route,
            driver: config.drivers[s.profile].name.clone(),
            speed_mps: s.speed_mps,
            heading_deg: s.heading_deg,
            heading_change_deg: s.heading_change_deg,
            trajectory_type: s.trajectory,
            situation: s.situation,
            junction: s.junction,
            t0_unix: s.t0_unix,
            past_len: s.cut.past.len(),
            future_len: s.cut.future.len(),
        });
    }
    let mut info = run.info;
    info.split = split.name().to_string();
    Ok((info, infos, moments))
}

/// Generates a dataset of `config.samples` samples into the new or empty directory `out`.
///
/// `progress(done, total)` is called on the calling thread after each batch of scenes, with
/// counts of samples. Returns the manifest it wrote.
pub fn generate(out: &Path, config: &GeneratorConfig, seed: u64, progress: &dyn Fn(usize, usize)) -> Result<Manifest> {
    config.validate()?;
    if let Ok(mut entries) = std::fs::read_dir(out) {
        if entries.next().is_some() {
            return Err(Error::invalid(
                "output directory",
                format!("{} is not empty; choose a new directory or remove it", out.display()),
            ));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let splits = scene_splits(config, seed);
    let n = config.scene_count();
    let batch = rayon::current_num_threads().max(1);
    let mut scenes = Vec::with_capacity(n);
    let mut samples = Vec::with_capacity(config.samples);
    let mut moments = [Moments::default(); 4];
    for first in (0..n).step_by(batch) {
        let done: Vec<Result<_>> = (first..n.min(first + batch))
            .into_par_iter()
            .map(|s| write_scene(out, config, seed, s, splits[s]))
            .collect();
        for r in done {
            let (info, infos, m) = r?;
            scenes.push(info);
            samples.extend(infos);
            moments.iter_mut().zip(&m).for_each(|(a, b)| a.merge(b));
        }
        progress(samples.len(), config.samples);
    }
    let [variance, red, green, blue] = moments.map(|m| {
        let s = m.mean_std();
        (s.mean, s.std)
    });
    Normalisation { variance, red, green, blue }.write(&out.join("data_mean_std.mat"))?;
    let manifest = Manifest {
        format: FORMAT.to_string(),
        code_version: crate::io::code_version(),
        seed,
        config: config.clone(),
        site_orientation_deg: scene::site_orientation(seed).to_degrees(),
        classes: Cover::ALL
            .iter()
            .map(|&c| ClassInfo {
                id: c as usize,
                name: c.name().to_string(),
                obstacle: c.is_obstacle(),
                cost: c.params(&config.classes).cost,
            })
            .collect(),
        scenes,
        samples,
    };
    crate::io::write_json_atomic(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_by_scene_with_every_split_present() {
        for (samples, per) in [(30, 10), (200, 25), (1000, 25), (1000, 7)] {
            let c = GeneratorConfig { samples, samples_per_scene: per, ..GeneratorConfig::default() };
            let s = scene_splits(&c, 9);
            assert_eq!(s.len(), c.scene_count());
            for split in Split::ALL {
                assert!(s.contains(&split), "{split:?} missing for {samples}/{per}");
            }
            let train = s.iter().filter(|&&x| x == Split::Train).count() as f64 / s.len() as f64;
            assert!(s.len() < 10 || (train - 0.7).abs() < 0.1, "train fraction {train}");
            assert_eq!(s, scene_splits(&c, 9));
            assert!(s.len() < 10 || s != scene_splits(&c, 10));
        }
    }

    #[test]
    fn normalisation_is_over_the_normalised_channels_only() {
        let mut m = [Moments::default(); 4];
        let mut feat = vec![0f32; 5 * 4];
        for (k, v) in [1.0, 2.0, 3.0, 4.0].iter().enumerate() {
            feat[channel::HEIGHT * 4 + k] = 100.0;
            feat[channel::VARIANCE * 4 + k] = *v;
            feat[channel::BLUE * 4 + k] = 10.0;
        }
        add_feat(&mut m, &feat, 4);
        let s = m.map(|m| m.mean_std());
        assert!((s[0].mean - 2.5).abs() < 1e-12 && (s[0].std - 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!((s[3].mean, s[3].std), (10.0, 0.0));
        assert_eq!(m[1].count(), 4);
    }
}
