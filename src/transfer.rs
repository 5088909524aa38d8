//! Transfer to real data: a model trained on the synthetic benchmark, applied unchanged — with
//! the benchmark's own normalisation, as it was trained — to real demonstrations in the
//! authors' layout (by default their two published examples, `upstream-example/` of the
//! reference folder), beside the authors' own model on the same samples with and without its
//! environment channels (their normalisation; "without" replaces channels 0–4 by the flat open
//! area of their Fig. 7, [`crate::data::features::kinematics_only`]).
//!
//! Trained models are scored both ways too, so that a table shows whether a model's reading of
//! the real environment helps it or leads it astray.
//!
//! Per real sample: the NLL of its future path and the mean Hausdorff distance of paths sampled
//! from the forecast policy, with the run's evaluation settings (value iteration, β, number of
//! paths). The real samples are a check of the benchmark, never training data: nothing is
//! fitted to them.

use crate::config::RunConfig;
use crate::data::features::{input_channels, kinematics_only, Normalisation};
use crate::data::real::{self, NORMALISATION_FILE};
use crate::data::sample::Sample;
use crate::error::{Error, Result};
use crate::method::Method;
use crate::metrics::{self, mean_ci, MeanCi};
use crate::nn::checkpoint::load_weights;
use crate::nn::NetworkConfig;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which real samples trained methods are scored on after their test evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RealSamples {
    /// The authors' published examples in the reference folder (`upstream-example/`); when the
    /// folder is missing this is said loudly and transfer is skipped.
    #[default]
    Reference,
    /// No transfer evaluation.
    Off,
    /// Every `.mat` sample of a directory in the authors' layout.
    Dir(PathBuf),
}

impl RealSamples {
    /// The directory of the samples, `None` when off or when the reference folder is missing.
    pub fn dir(&self) -> Option<PathBuf> {
        match self {
            RealSamples::Reference => crate::io::reference_dir("transfer").map(|d| d.join("upstream-example")),
            RealSamples::Off => None,
            RealSamples::Dir(d) => Some(d.clone()),
        }
    }
}

/// What the network sees of a real sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// Every channel as recorded.
    Observed,
    /// Channels 0–4 replaced by the authors' flat open area (kinematics alone).
    KinematicsOnly,
}

/// One real sample's scores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleScore {
    /// The sample's file stem.
    pub sample: String,
    /// NLL of its future path.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub nll: f64,
    /// Mean Hausdorff distance of sampled paths to its future path, cells.
    pub hausdorff: f64,
}

/// Scores a trained `method` on `samples` normalised with `norm`; `seed` seeds the path sampler
/// (one stream per sample).
pub fn score(
    method: &Method,
    samples: &[Sample],
    norm: &Normalisation,
    cfg: &RunConfig,
    input: Input,
    seed: u64,
) -> Result<Vec<SampleScore>> {
    samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let (mut x, _) = input_channels(s, norm, &cfg.features)?;
            if input == Input::KinematicsOnly {
                kinematics_only(&mut x);
            }
            let (_, policies) = method.run(&Tensor::stack([&x])?, cfg)?;
            let source = s.source.display().to_string();
            let future = &s.future.cells;
            let nll = metrics::nll(&policies[0], future, &source)?.value;
            let mut rng = crate::rng::stream(seed, "transfer-samples", i as u64);
            let sampled = metrics::sampled_metrics(&policies, future, cfg.evaluate.samples, cfg.evaluate.k, &mut rng)?;
            let sample = s.source.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or(source);
            Ok(SampleScore { sample, nll, hausdorff: sampled.hausdorff_mean })
        })
        .collect()
}

/// The authors' model on the real samples of `dir`, with and without its environment channels.
#[derive(Clone, Debug, Serialize)]
pub struct AuthorsReference {
    /// With every channel.
    pub with_environment: Vec<SampleScore>,
    /// Kinematics alone.
    pub kinematics_only: Vec<SampleScore>,
}

/// Scores the authors' published model (from the reference folder) on the samples of `dir`,
/// normalised with `dir`'s own `data_mean_std.mat`.
pub fn authors_reference(dir: &Path, cfg: &RunConfig, seed: u64) -> Result<AuthorsReference> {
    let method = Method::trained(load_weights(&crate::io::authors_weights("transfer")?, &NetworkConfig::default())?);
    let samples = real::load_samples(dir)?;
    let norm = Normalisation::read(&dir.join(NORMALISATION_FILE))?;
    Ok(AuthorsReference {
        with_environment: score(&method, &samples, &norm, cfg, Input::Observed, seed)?,
        kinematics_only: score(&method, &samples, &norm, cfg, Input::KinematicsOnly, seed)?,
    })
}

/// A row of the transfer table: a method at a sweep point, with one score list per seed.
#[derive(Clone, Debug, Serialize)]
pub struct TransferRow {
    /// The row's label (method, and sweep point when there is one).
    pub label: String,
    /// Per real sample: NLL and Hausdorff distance, mean ± 95% interval over seeds.
    pub per_sample: Vec<(String, MeanCi, MeanCi)>,
    /// The scores the means are of: each seed's, in the order given.
    pub per_seed: Vec<(u64, Vec<SampleScore>)>,
}

impl TransferRow {
    /// Aggregates the scores of several seeds (each over the same real samples).
    pub fn over_seeds(label: &str, seeds: &[(u64, &[SampleScore])]) -> Result<TransferRow> {
        let (_, first) = seeds.first().ok_or_else(|| Error::invalid("transfer", format!("no scores for {label}")))?;
        let per_sample = first
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let pick = |f: &dyn Fn(&SampleScore) -> f64| -> Result<MeanCi> {
                    let v: Vec<f64> = seeds
                        .iter()
                        .map(|(_, run)| {
                            run.get(i).filter(|r| r.sample == s.sample).map(f).ok_or_else(|| {
                                Error::invalid("transfer", format!("{label}: runs scored different real samples"))
                            })
                        })
                        .collect::<Result<_>>()?;
                    Ok(mean_ci(&v))
                };
                Ok((s.sample.clone(), pick(&|r| r.nll)?, pick(&|r| r.hausdorff)?))
            })
            .collect::<Result<_>>()?;
        let per_seed = seeds.iter().map(|(seed, run)| (*seed, run.to_vec())).collect();
        Ok(TransferRow { label: label.to_string(), per_sample, per_seed })
    }
}

/// The transfer table in markdown: one column pair (NLL, Hausdorff) per real sample; the
/// authors' model first when it was scored. Rows of several seeds are followed by each
/// seed's scores, so that a check on every seed (such as issue 12's floor) can be read off.
pub fn markdown(dir: &Path, rows: &[TransferRow], reference: Option<&AuthorsReference>) -> Result<String> {
    let mut all = Vec::new();
    if let Some(r) = reference {
        all.push(TransferRow::over_seeds("Authors' model (real training data)", &[(0, &r.with_environment)])?);
        all.push(TransferRow::over_seeds("Authors' model, kinematics alone", &[(0, &r.kinematics_only)])?);
    }
    all.extend(rows.iter().cloned());
    let Some(first) = all.first() else { return Ok(String::new()) };
    let mut s = format!(
        "\n## Transfer to real samples ({})\n\nTrained on this benchmark, applied with its normalisation; NLL and Hausdorff \
         distance per real sample, mean ± 95% interval over seeds.\n\n| Method |",
        dir.display()
    );
    let header: String =
        first.per_sample.iter().map(|(name, _, _)| format!(" {name} NLL | {name} Hausdorff |")).collect();
    let rule = "---|---|".repeat(first.per_sample.len());
    s.push_str(&format!("{header}\n|---|{rule}\n"));
    for r in &all {
        s.push_str(&format!("| {} |", r.label));
        for (_, nll, h) in &r.per_sample {
            s.push_str(&format!(" {} | {} |", nll.display(3), h.display(2)));
        }
        s.push('\n');
    }
    let several: Vec<&TransferRow> = all.iter().filter(|r| r.per_seed.len() > 1).collect();
    if !several.is_empty() {
        s.push_str(&format!("\nPer seed:\n\n| Method | seed |{header}\n|---|---|{rule}\n"));
        for r in several {
            for (seed, scores) in &r.per_seed {
                s.push_str(&format!("| {} | {seed} |", r.label));
                for score in scores {
                    s.push_str(&format!(" {:.3} | {:.2} |", score.nll, score.hausdorff));
                }
                s.push('\n');
            }
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scores(nll: [f64; 2]) -> Vec<SampleScore> {
        ["a", "b"]
            .iter()
            .zip(nll)
            .map(|(n, v)| SampleScore { sample: n.to_string(), nll: v, hausdorff: 2.0 * v })
            .collect()
    }

    #[test]
    fn rows_average_each_real_sample_over_seeds() {
        let (s0, s1) = (scores([0.5, 1.0]), scores([0.7, 1.2]));
        let row = TransferRow::over_seeds("ours", &[(3, &s0), (5, &s1)]).unwrap();
        assert_eq!(row.per_sample.len(), 2);
        assert!((row.per_sample[0].1.mean - 0.6).abs() < 1e-12 && row.per_sample[0].1.n == 2);
        assert!((row.per_sample[1].2.mean - 2.2).abs() < 1e-12);
        let single = TransferRow::over_seeds("one seed", &[(0, &s0)]).unwrap();
        let text = markdown(Path::new("real"), &[row, single], None).unwrap();
        assert!(text.contains("| ours | 0.600 ± 1.271 |") && text.contains("b Hausdorff"), "{text}");
        // Each seed's scores under the means, for the rows of several seeds only.
        assert!(text.contains("| ours | 3 | 0.500 | 1.00 | 1.000 | 2.00 |"), "{text}");
        assert!(text.contains("| ours | 5 | 0.700 | 1.40 | 1.200 | 2.40 |"), "{text}");
        assert!(!text.contains("| one seed | 0 |"), "{text}");
        let mut other = scores([0.5, 1.0]);
        other[1].sample = "c".into();
        assert!(TransferRow::over_seeds("ours", &[(0, &s0), (1, &other)])
            .unwrap_err()
            .to_string()
            .contains("different"));
    }

    #[test]
    fn real_samples_parse_as_documented() {
        let r: RealSamples = serde_json::from_str("\"off\"").unwrap();
        assert_eq!(r.dir(), None);
        let r: RealSamples = serde_json::from_str(r#"{"dir": "x/y"}"#).unwrap();
        assert_eq!(r.dir(), Some(PathBuf::from("x/y")));
        assert_eq!(serde_json::to_string(&RealSamples::default()).unwrap(), "\"reference\"");
        assert!(serde_json::from_str::<RealSamples>("\"elsewhere\"").is_err());
    }
}
