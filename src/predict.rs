//! Inference on one sample: reward map, value iteration, policy, visitation forecast, and —
//! when the sample has a future path — its NLL and sampled Hausdorff distance.

use crate::data::features::{input_channels, FeatureConfig, Kinematics, Normalisation};
use crate::data::sample::Sample;
use crate::error::Result;
use crate::mdp::{self, svf, Cell, Policy, ValueIterationConfig, ValueResult};
use crate::metrics::{self, Nll, SampledMetrics};
use crate::nn::Network;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Settings of a prediction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictConfig {
    /// The feature pipeline.
    pub features: FeatureConfig,
    /// Value iteration (default: as the golden file — synchronous sweeps to 1e-6, γ = 0.9).
    pub value_iteration: ValueIterationConfig,
    /// Softmax temperature β (default 20, the authors').
    pub beta: f64,
    /// Paths sampled for the Hausdorff distance (default 1000).
    pub samples: usize,
    /// K for the min-over-K displacement metrics (default 20).
    pub k: usize,
    /// Seed of the path sampler (default 0).
    pub seed: u64,
}

impl Default for PredictConfig {
    fn default() -> Self {
        PredictConfig {
            features: FeatureConfig::default(),
            value_iteration: ValueIterationConfig {
                tolerance: 1e-6,
                max_iterations: 10_000,
                sweep: mdp::Sweep::Synchronous,
                ..ValueIterationConfig::default()
            },
            beta: 20.0,
            samples: 1000,
            k: 20,
            seed: 0,
        }
    }
}

/// What a prediction produced.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// The network input, `[10, H, W]`.
    pub input: Tensor<f32>,
    /// The kinematic summary of the past path.
    pub kinematics: Kinematics,
    /// Reward per cell.
    pub reward: Vec<f64>,
    /// Value iteration's result.
    pub value: ValueResult,
    /// The policy.
    pub policy: Policy,
    /// The vehicle's cell, where the visitation starts: the future's first cell, or the centre.
    pub start: Cell,
    /// Expected visitation over `horizon` steps from `start`.
    pub svf: Vec<f64>,
    /// Horizon of `svf`: the future path's length, or the past path's when there is no future.
    pub horizon: usize,
    /// NLL of the future path.
    pub nll: Option<Nll>,
    /// Sampled-path metrics against the future path.
    pub sampled: Option<SampledMetrics>,
}

/// Runs the network and the MDP on one sample.
pub fn predict(net: &Network, sample: &Sample, norm: &Normalisation, cfg: &PredictConfig) -> Result<Prediction> {
    let g = sample.grid();
    let (input, kinematics) = input_channels(sample, norm, &cfg.features)?;
    let batch = input.clone().reshape(&[1, input.shape()[0], g.rows, g.cols])?;
    let reward: Vec<f64> = net.predict(&batch)?.data().iter().map(|&v| v as f64).collect();
    let (value, policy) = mdp::solve(g, &reward, &cfg.value_iteration, cfg.beta)?;
    let future = &sample.future.cells;
    let (start, horizon) = match future.first() {
        Some(&s) => (s, future.len()),
        None => ((g.rows as i64 / 2, g.cols as i64 / 2), sample.past.cells.len()),
    };
    let svf = svf::expected_svf(&policy, start, horizon)?;
    let source = sample.source.display().to_string();
    let (nll, sampled) = if future.is_empty() {
        (None, None)
    } else {
        let mut rng = crate::rng::stream(cfg.seed, "predict-samples", 0);
        (
            Some(metrics::nll(&policy, future, &source)?),
            Some(metrics::sampled_metrics(std::slice::from_ref(&policy), future, cfg.samples, cfg.k, &mut rng)?),
        )
    };
    Ok(Prediction { input, kinematics, reward, value, policy, start, svf, horizon, nll, sampled })
}
