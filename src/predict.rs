//! Inference on one sample (`kinirl predict`): reward map, value iteration, policy, visitation
//! forecast, and — when the sample has a future path — its NLL, move by move (the policy's
//! probability of each action at every cell the path leaves: which moves cost the NLL, and
//! where the policy wanted to go instead) and sampled Hausdorff distance; written as
//! `prediction.json` and PNG panels.

use crate::data::features::{input_channels, kinematics_only, FeatureConfig, Kinematics, Normalisation};
use crate::data::sample::{PathPolicy, Sample};
use crate::error::{Error, Result};
use crate::irl;
use crate::mdp::{self, svf, Cell, Grid, Policy, ValueIterationConfig, ValueResult, ACTION_NAMES, N_ACTIONS};
use crate::method::{self, Objective};
use crate::metrics::{self, Nll, SampledMetrics};
use crate::nn::checkpoint::load_weights;
use crate::nn::{Network, NetworkConfig};
use crate::plot::titled_row;
use crate::tensor::Tensor;
use crate::viz::{heatmap, sample_rgb, Image, Scale};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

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
    /// Replace the environment channels by the authors' flat open area
    /// ([`crate::data::features::KINEMATICS_ONLY_ENV`]): the prediction from kinematics
    /// alone, as `kinirl realism` and the transfer table score it (default false).
    pub kinematics_alone: bool,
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
            kinematics_alone: false,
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
    /// The future path's moves as the policy scores them (empty without a future).
    pub moves: Vec<Move>,
}

/// One move of the future path as the policy scores it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Move {
    /// The cell the move leaves.
    pub cell: Cell,
    /// The move taken (one of [`ACTION_NAMES`]).
    pub action: &'static str,
    /// `π(a | cell)` of every action, in the order of [`ACTION_NAMES`].
    pub prob: [f64; N_ACTIONS],
    /// `−log π` of the move taken (the path's NLL is their sum over its number of cells).
    pub nll: f64,
}

/// The moves of `path` (4-connected, checked by the NLL before) under `policy`.
fn moves(policy: &Policy, path: &[Cell]) -> Vec<Move> {
    path.windows(2)
        .map(|w| {
            let s = policy.grid.index(w[0]);
            let a = Grid::action_between(w[0], w[1]).expect("a 4-connected path");
            Move {
                cell: w[0],
                action: ACTION_NAMES[a],
                prob: std::array::from_fn(|b| policy.log_prob(b, s).exp()),
                nll: -policy.log_prob(a, s),
            }
        })
        .collect()
}

/// Runs a reward network and the MDP on one sample.
pub fn predict(net: &Network, sample: &Sample, norm: &Normalisation, cfg: &PredictConfig) -> Result<Prediction> {
    let g = sample.grid();
    if net.config.output_channels() != 1 {
        return Err(Error::invalid("predict", "needs a reward network (ours or env_only)"));
    }
    let (mut input, kinematics) = input_channels(sample, norm, &cfg.features)?;
    if cfg.kinematics_alone {
        kinematics_only(&mut input);
    }
    let batch = input.clone().reshape(&[1, input.shape()[0], g.rows, g.cols])?;
    let (out, mut solved) = method::solve(net, Objective::MaxEntIrl, &batch, &cfg.value_iteration, cfg.beta)?;
    let reward = irl::reward_map(g, out.data());
    let method::Solution { policy, value } = solved.remove(0);
    let value = value.expect("max-ent IRL solves the reward map");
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
    let moves = moves(&policy, future);
    Ok(Prediction { input, kinematics, reward, value, policy, start, svf, horizon, nll, sampled, moves })
}

impl fmt::Display for Prediction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let k = &self.kinematics;
        writeln!(f, "kappa {:.6}  vx {:.4}  vy {:.4}", k.kappa, k.vx, k.vy)?;
        write!(f, "value iteration: {} sweeps, residual {:.2e}", self.value.iterations, self.value.residual)?;
        if let (Some(nll), Some(h)) = (self.nll, self.sampled) {
            write!(
                f,
                "\nNLL {:.6} ({} transitions, {} zero-probability steps)",
                nll.value, nll.transitions, nll.zero_probability_steps
            )?;
            write!(f, "\nHausdorff {:.4} ± {:.4} over {} sampled paths", h.hausdorff_mean, h.hausdorff_std, h.samples)?;
            write!(f, "\nmove  cell        π: {}   taken  −log π", ACTION_NAMES.map(|a| format!("{a:>6}")).join(" "))?;
            for (t, m) in self.moves.iter().enumerate() {
                let prob = m.prob.map(|p| format!("{p:6.3}")).join(" ");
                write!(f, "\n{t:4}  ({:2}, {:2})       {prob}   {:>5}  {:6.3}", m.cell.0, m.cell.1, m.action, m.nll)?;
            }
        }
        Ok(())
    }
}

/// `kinirl predict`: predicts the sample file `sample` with `weights` (a kinirl checkpoint or the
/// authors' `.pth`) and the normalisation file `mean_std`, and writes `prediction.json` (settings,
/// kinematics, value iteration, metrics, and the reward, value and visitation maps) and the
/// panels `reward.png`, `value.png`, `svf.png`, `sample.png` and `overview.png` into `out`.
pub fn predict_files(
    sample: &Path,
    weights: &Path,
    mean_std: &Path,
    out: &Path,
    cfg: &PredictConfig,
    paths: PathPolicy,
) -> Result<Prediction> {
    let s = Sample::read(sample, paths)?;
    let norm = Normalisation::read(mean_std)?;
    let net = load_weights(weights, &NetworkConfig::default())?;
    let p = predict(&net, &s, &norm, cfg)?;
    let g = s.grid();
    let json = serde_json::json!({
        "sample": sample.display().to_string(),
        "weights": weights.display().to_string(),
        "config": cfg,
        "code_version": crate::io::code_version(),
        "kinematics": p.kinematics,
        "value_iteration": { "iterations": p.value.iterations, "residual": p.value.residual, "converged": p.value.converged },
        "horizon": p.horizon,
        "nll": p.nll,
        "sampled": p.sampled,
        "moves": p.moves,
        "reward": g.rows_json(&p.reward),
        "value": g.rows_json(&p.value.value),
        "svf": g.rows_json(&p.svf),
    });
    crate::io::write_json_atomic(&out.join("prediction.json"), &json)?;
    let panels = [
        ("reward.png", heatmap(&p.reward, g.rows, g.cols, Scale::Auto)),
        ("value.png", heatmap(&p.value.value, g.rows, g.cols, Scale::Auto)),
        ("svf.png", heatmap(&p.svf, g.rows, g.cols, Scale::Log(1e-3))),
        ("sample.png", sample_rgb(&s.feat, &s.past.cells, &s.future.cells)),
    ];
    for (name, img) in &panels {
        img.upscale(4).save_png(&out.join(name))?;
    }
    let all: Vec<Image> = panels.iter().map(|(_, i)| i.upscale(4)).collect();
    let titles = ["reward", "value", "visitation (log scale)", "rgb: past red, future white"];
    titled_row(&all, &titles, 8).save_png(&out.join("overview.png"))?;
    crate::viewer::write_prediction_viewer(&out.join("prediction.html"), &s, &p, cfg)?;
    Ok(p)
}
