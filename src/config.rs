//! The resolved configuration of one run: every number that training and evaluation use, as
//! named, documented fields with defaults. An experiment file (see [`crate::experiment`])
//! holds the same sections; `kinirl train` and `kinirl evaluate` take them as JSON too. Unknown
//! keys are errors.
//!
//! | section | what it sets |
//! | --- | --- |
//! | `features` | the feature pipeline (NaN policy, κ sign rule, dropped kinematic groups) |
//! | `mdp` | discount, backup, sweep order, tolerances, softmax temperature schedule |
//! | `network` | widths, dilations and channel counts (the kind comes from the method) |
//! | `train` | steps, batch, optimizer, learning rate, weight decay, initialisation, validation |
//! | `augment` | rotation, trajectory-type balancing, the authors' `more_kinematic` |
//! | `evaluate` | split, sampled paths, K, EKF settings |

use crate::baselines::ekf::EkfConfig;
use crate::data::augment::Rotation;
use crate::data::features::FeatureConfig;
use crate::data::schema::Split;
use crate::error::{Error, Result};
use crate::mdp::{Backup, SoftmaxSchedule, Sweep, ValueIterationConfig};
use crate::nn::optim::OptimizerConfig;
use crate::nn::{InitScheme, NetworkConfig};
use crate::transfer::RealSamples;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The MDP used in training and evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MdpConfig {
    /// Discount γ (default 0.9, the authors').
    pub discount: f64,
    /// `authors` (hard max; the policy counts r(s') twice, as the published model) or `soft`
    /// (Ziebart's log-sum-exp backup). Default `authors`.
    pub backup: Backup,
    /// Sweep order (default `synchronous`; `gauss_seidel` is the authors' loop — both reach the
    /// same values within the tolerance, synchronous sweeps vectorise).
    pub sweep: Sweep,
    /// Value-iteration tolerance in training and validation (default 0.01; the authors' training
    /// script uses 0.1).
    pub tolerance: f64,
    /// Value-iteration tolerance in evaluation (default 1e-4).
    pub eval_tolerance: f64,
    /// Sweep cap (default 1000); hitting it is counted and logged.
    pub max_iterations: usize,
    /// Softmax temperature β over training; evaluation uses the final β (default constant 20).
    pub softmax: SoftmaxSchedule,
}

impl Default for MdpConfig {
    fn default() -> Self {
        MdpConfig {
            discount: 0.9,
            backup: Backup::Authors,
            sweep: Sweep::Synchronous,
            tolerance: 0.01,
            eval_tolerance: 1e-4,
            max_iterations: 1000,
            softmax: SoftmaxSchedule::default(),
        }
    }
}

impl MdpConfig {
    /// Value iteration with the training tolerance.
    pub fn train_vi(&self) -> ValueIterationConfig {
        self.vi(self.tolerance)
    }

    /// Value iteration with the evaluation tolerance.
    pub fn eval_vi(&self) -> ValueIterationConfig {
        self.vi(self.eval_tolerance)
    }

    fn vi(&self, tolerance: f64) -> ValueIterationConfig {
        ValueIterationConfig {
            discount: self.discount,
            tolerance,
            max_iterations: self.max_iterations,
            sweep: self.sweep,
            backup: self.backup,
        }
    }

    /// β used in evaluation: the schedule's value after annealing.
    pub fn eval_beta(&self) -> f64 {
        self.softmax.beta_at(u64::MAX)
    }
}

/// Which optimizer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// Adam with L2 weight decay (the authors').
    Adam,
    /// SGD with momentum.
    Sgd,
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// Optimizer steps (default 1000; the authors' best checkpoint is from step 940).
    pub steps: u64,
    /// Demonstrations per step (default 16).
    pub batch_size: usize,
    /// `adam` (default) or `sgd`.
    pub optimizer: OptimizerKind,
    /// Learning rate (default 5e-4, the authors').
    pub lr: f64,
    /// L2 weight decay (default 1e-4, the authors').
    pub weight_decay: f64,
    /// Adam β₁ (default 0.9).
    pub beta1: f64,
    /// Adam β₂ (default 0.999).
    pub beta2: f64,
    /// Adam ε (default 1e-8).
    pub eps: f64,
    /// SGD momentum (default 0.9).
    pub momentum: f64,
    /// Initialisation (default `authors`).
    pub init: InitScheme,
    /// Validate and checkpoint every this many steps, and at the end (default 50).
    pub validate_every: u64,
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            steps: 1000,
            batch_size: 16,
            optimizer: OptimizerKind::Adam,
            lr: 5e-4,
            weight_decay: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            momentum: 0.9,
            init: InitScheme::Authors,
            validate_every: 50,
        }
    }
}

impl TrainSettings {
    /// The optimizer these settings describe.
    pub fn optimizer_config(&self) -> OptimizerConfig {
        match self.optimizer {
            OptimizerKind::Adam => OptimizerConfig::Adam {
                lr: self.lr,
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                weight_decay: self.weight_decay,
            },
            OptimizerKind::Sgd => {
                OptimizerConfig::Sgd { lr: self.lr, momentum: self.momentum, weight_decay: self.weight_decay }
            }
        }
    }
}

/// Augmentation and sampling of training data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Rotation augmentation: `none` (default), `rot90` or `any`.
    pub rotation: Rotation,
    /// Resample trajectory types to equal shares per epoch (default false).
    pub balance: bool,
    /// Probability of the authors' `more_kinematic` replacement of the environment channels by
    /// the constants of a flat open area. Default 0.3, the authors' training script (0 until
    /// 2026-12-24; 0 turns it off). On the 3000-sample benchmark the transfer check held its
    /// floor on five seeds of eight of seed 7's benchmark with it and on three without
    /// (`experiments/probe_samples3000_default_s7.json`, docs/REALISM_LOG.md).
    pub more_kinematic: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig { rotation: Rotation::default(), balance: false, more_kinematic: 0.3 }
    }
}

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluateSettings {
    /// Split to report (default `test`).
    pub split: Split,
    /// Paths sampled per sample for the Hausdorff distance (default 1000, as the paper).
    pub samples: usize,
    /// K of the min-over-K metrics (default 20).
    pub k: usize,
    /// EKF settings.
    pub ekf: EkfConfig,
    /// Real samples trained methods are also scored on ([`crate::transfer`]; default the
    /// authors' examples in the reference folder).
    pub transfer: RealSamples,
}

impl Default for EvaluateSettings {
    fn default() -> Self {
        EvaluateSettings {
            split: Split::Test,
            samples: 1000,
            k: 20,
            ekf: EkfConfig::default(),
            transfer: RealSamples::default(),
        }
    }
}

/// Everything one run uses.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The feature pipeline.
    pub features: FeatureConfig,
    /// The MDP.
    pub mdp: MdpConfig,
    /// The network's architecture (its kind is set by the method).
    pub network: NetworkConfig,
    /// Training.
    pub train: TrainSettings,
    /// Augmentation.
    pub augment: AugmentConfig,
    /// Evaluation.
    pub evaluate: EvaluateSettings,
}

impl RunConfig {
    /// Checks every section's domains.
    pub fn validate(&self) -> Result<()> {
        let t = &self.train;
        if t.batch_size == 0 || t.steps == 0 || t.validate_every == 0 {
            return Err(Error::invalid("train", "steps, batch_size and validate_every must be ≥ 1"));
        }
        if !(t.lr > 0.0 && t.lr.is_finite()) || t.weight_decay < 0.0 {
            return Err(Error::invalid(
                "train",
                format!("lr {} must be positive and weight_decay {} ≥ 0", t.lr, t.weight_decay),
            ));
        }
        if !(0.0..=1.0).contains(&self.augment.more_kinematic) {
            return Err(Error::invalid("augment.more_kinematic", "a probability in [0, 1]"));
        }
        if self.evaluate.samples == 0 {
            return Err(Error::invalid("evaluate.samples", "at least one sampled path"));
        }
        self.mdp.train_vi().validate()?;
        self.mdp.eval_vi().validate()?;
        self.mdp.softmax.validate()?;
        self.network.layers().map(|_| ())
    }
}

/// Parses JSON strictly into `T`: an unknown key or a wrong type is an error naming `path`
/// and the JSON path of the offending value.
pub fn from_json_value<T: serde::de::DeserializeOwned>(value: serde_json::Value, path: &Path) -> Result<T> {
    serde_path_to_error::deserialize(value).map_err(|e| Error::Config {
        path: path.to_path_buf(),
        json_path: e.path().to_string(),
        detail: e.inner().to_string(),
    })
}

/// Reads a JSON file strictly into `T` (see [`from_json_value`]).
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    parse_json(path, &crate::io::read(path)?)
}

/// Parses JSON bytes strictly into `T` (see [`from_json_value`]); `path` names them in errors.
pub fn parse_json<T: serde::de::DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<T> {
    let value: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| Error::Config {
        path: path.to_path_buf(),
        json_path: "(syntax)".into(),
        detail: e.to_string(),
    })?;
    from_json_value(value, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_and_wrong_types_name_the_json_path() {
        let p = Path::new("exp.json");
        let e = from_json_value::<RunConfig>(serde_json::json!({"train": {"lr": 1e-3, "lrr": 2}}), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("exp.json") && e.contains("train") && e.contains("lrr"), "{e}");
        let e = from_json_value::<RunConfig>(serde_json::json!({"mdp": {"softmax": {"start": "hot"}}}), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mdp.softmax.start"), "{e}");
        let ok: RunConfig = from_json_value(serde_json::json!({"augment": {"rotation": "rot90"}}), p).unwrap();
        assert_eq!(ok.augment.rotation, Rotation::Rot90);
        assert_eq!(ok.train.lr, 5e-4);
    }

    #[test]
    fn defaults_are_the_authors_settings_and_validate() {
        let c = RunConfig::default();
        c.validate().unwrap();
        assert_eq!(c.train.optimizer_config(), OptimizerConfig::default());
        assert_eq!(c.mdp.eval_beta(), 20.0);
        let bad =
            RunConfig { augment: AugmentConfig { more_kinematic: 2.0, ..Default::default() }, ..Default::default() };
        assert!(bad.validate().is_err());
    }
}
