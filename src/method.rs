//! Methods: the rows of the paper's Table 1 (§4.2) — deep max-ent IRL with the two-stage
//! network (ours), deep IRL without kinematics, behaviour cloning, the random policy and the
//! EKF.
//!
//! [`MethodKind`] is the one vocabulary of methods: experiment files, the command line, run
//! results and checkpoints name a method by it. A kind says what it trains
//! ([`MethodKind::training`]: the network and the [`Objective`]) and which settings its results
//! depend on ([`MethodKind::relevant_config`]). [`Method`] is a method ready to forecast — its kind
//! and, for trained methods, its network — and [`Method::forecast`] is the one path from samples
//! to policies that evaluation, the figures and the realism check use; for a reward network it
//! is network → reward map → value iteration → softmax policy ([`solve`], [`Objective::solve`]).
//!
//! Every `match` over [`MethodKind`] is exhaustive, so a new method is a new variant that the
//! compiler walks through these functions, plus the file that implements it (see
//! `ARCHITECTURE.md`, "Extending").

use crate::baselines::{bc, ekf};
use crate::config::RunConfig;
use crate::data::features::{input_channels, Normalisation};
use crate::data::sample::Sample;
use crate::error::{Error, Result};
use crate::irl;
use crate::mdp::{self, Cell, Grid, Policy, ValueIterationConfig, ValueResult};
use crate::nn::checkpoint;
use crate::nn::{Network, NetworkConfig, NetworkKind};
use crate::tensor::Tensor;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A method of the paper's comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MethodKind {
    /// Deep max-ent IRL with the two-stage network (the paper's method).
    Ours,
    /// Deep max-ent IRL with the environment-only network.
    EnvOnly,
    /// Behaviour cloning with the two-stage network ([`crate::baselines::bc`]).
    Bc,
    /// The uniform random policy.
    Random,
    /// The EKF with a kinematic bicycle model ([`crate::baselines::ekf`]).
    Ekf,
}

/// What a trained method's network outputs and learns from (how its output becomes a policy,
/// and which training step [`crate::train::step`] takes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    /// Maximum-entropy deep IRL (the paper's Alg. 1, [`crate::irl`]): the output is a reward map.
    MaxEntIrl,
    /// Behaviour cloning ([`crate::baselines::bc`]): the output is four action logits per cell.
    BehaviourCloning,
}

impl MethodKind {
    /// The network a method trains and its objective; `None` for methods without parameters.
    pub fn training(self) -> Option<(NetworkKind, Objective)> {
        match self {
            MethodKind::Ours => Some((NetworkKind::TwoStage, Objective::MaxEntIrl)),
            MethodKind::EnvOnly => Some((NetworkKind::EnvOnly, Objective::MaxEntIrl)),
            MethodKind::Bc => Some((NetworkKind::BehaviourCloning, Objective::BehaviourCloning)),
            MethodKind::Random | MethodKind::Ekf => None,
        }
    }

    /// Whether the method trains a network.
    pub fn trains(self) -> bool {
        self.training().is_some()
    }

    /// The part of a resolved run configuration (as JSON) that the method's results depend
    /// on, which its run hash covers: everything for trained methods, the evaluation settings
    /// for the EKF, and those without the EKF's for the random policy.
    pub fn relevant_config(self, config: &serde_json::Value) -> serde_json::Value {
        match self {
            MethodKind::Ours | MethodKind::EnvOnly | MethodKind::Bc => config.clone(),
            MethodKind::Ekf => config["evaluate"].clone(),
            MethodKind::Random => {
                let mut e = config["evaluate"].clone();
                e.as_object_mut().map(|o| o.remove("ekf"));
                e
            }
        }
    }

    /// The architecture the method trains: `base` with the method's network kind.
    pub fn network(self, base: &NetworkConfig) -> Result<NetworkConfig> {
        let (kind, _) = self.training().ok_or_else(|| self.untrained())?;
        Ok(NetworkConfig { kind, ..base.clone() })
    }

    /// The method whose network has this kind (each network kind is trained by one method).
    pub fn of_network(kind: NetworkKind) -> MethodKind {
        match kind {
            NetworkKind::TwoStage => MethodKind::Ours,
            NetworkKind::EnvOnly => MethodKind::EnvOnly,
            NetworkKind::BehaviourCloning => MethodKind::Bc,
        }
    }

    /// The name in experiment files and on the command line (`ours`, `env_only`, …).
    pub fn name(self) -> String {
        serde_json::to_value(self).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
    }

    fn untrained(self) -> Error {
        Error::invalid(format!("method `{}`", self.name()), "trains no network")
    }
}

impl std::str::FromStr for MethodKind {
    type Err = Error;

    fn from_str(name: &str) -> Result<MethodKind> {
        serde_json::from_value(serde_json::Value::String(name.to_string()))
            .map_err(|e| Error::invalid("method", format!("{e}")))
    }
}

/// The policy of one sample's network output.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The policy.
    pub policy: Policy,
    /// Value iteration's result on the reward map (max-ent IRL only).
    pub value: Option<ValueResult>,
}

impl Objective {
    /// One sample's policy from its network output `[C, H, W]`: for max-ent IRL, value
    /// iteration on the reward map and the softmax policy (Alg. 1, steps 2–3); for behaviour
    /// cloning, the softmax of the action logits. `vi` and `beta` are used by IRL only.
    pub fn solve(self, grid: Grid, output: &[f32], vi: &ValueIterationConfig, beta: f64) -> Result<Solution> {
        match self {
            Objective::MaxEntIrl => {
                let (value, policy) = mdp::solve(grid, &irl::reward_map(grid, output), vi, beta)?;
                Ok(Solution { policy, value: Some(value) })
            }
            Objective::BehaviourCloning => Ok(Solution { policy: bc::policy(grid, output)?, value: None }),
        }
    }
}

/// What a method forecasts for one sample.
#[derive(Clone, Debug)]
pub struct Forecast {
    /// The policy of each future step; a stationary method has one.
    pub policies: Vec<Policy>,
    /// The method's single forecast path, when it has one (the EKF's mean path, whose
    /// Hausdorff distance the paper reports for the EKF).
    pub mean_path: Option<Vec<Cell>>,
    /// The reward map the policy was solved on (max-ent IRL methods), row-major.
    pub reward: Option<Vec<f64>>,
}

impl Forecast {
    fn stationary(policy: Policy) -> Forecast {
        Forecast { policies: vec![policy], mean_path: None, reward: None }
    }
}

/// A method ready to forecast: its kind and, for trained methods, its network; for the EKF,
/// optionally its settings (fitted on the validation split, see [`ekf::fit`]).
#[derive(Clone, Debug)]
pub struct Method {
    kind: MethodKind,
    net: Option<Network>,
    ekf: Option<ekf::EkfConfig>,
}

impl Method {
    /// A method without parameters (random, EKF); the EKF then uses the run configuration's
    /// `evaluate.ekf` settings as they are.
    pub fn untrained(kind: MethodKind) -> Result<Method> {
        match kind.training() {
            None => Ok(Method { kind, net: None, ekf: None }),
            Some(_) => {
                Err(Error::invalid(format!("method `{}`", kind.name()), "needs a trained network (a checkpoint)"))
            }
        }
    }

    /// A trained network, as the method its kind belongs to.
    pub fn trained(net: Network) -> Method {
        Method { kind: MethodKind::of_network(net.config.kind), net: Some(net), ekf: None }
    }

    /// The EKF with these settings (e.g. fitted ones, see [`ekf::settings`]), whatever the run
    /// configuration's.
    pub fn ekf(settings: ekf::EkfConfig) -> Method {
        Method { kind: MethodKind::Ekf, net: None, ekf: Some(settings) }
    }

    /// The method of a kinirl checkpoint.
    pub fn load(checkpoint: &Path) -> Result<Method> {
        Ok(Method::trained(checkpoint::load_model(checkpoint)?.0))
    }

    /// A method named on the command line: `NAME=CHECKPOINT` (a kinirl checkpoint, shown as
    /// NAME) or the kind of a method without parameters (`random`, `ekf`, shown as given).
    pub fn from_spec(spec: &str) -> Result<(String, Method)> {
        match spec.split_once('=') {
            Some((name, checkpoint)) => Ok((name.to_string(), Method::load(Path::new(checkpoint))?)),
            None => {
                let kind: MethodKind = spec.parse().map_err(|_| {
                    Error::invalid("method", format!("unknown method `{spec}`: use random, ekf or NAME=CHECKPOINT"))
                })?;
                Ok((spec.to_string(), Method::untrained(kind)?))
            }
        }
    }

    /// Which method.
    pub fn kind(&self) -> MethodKind {
        self.kind
    }

    /// The network of a trained method.
    pub fn network(&self) -> Result<&Network> {
        self.net.as_ref().ok_or_else(|| self.kind.untrained())
    }

    /// The network's outputs for a batch of inputs `[N, C, H, W]` (reward maps or action logits)
    /// and each sample's policy, with the evaluation's value iteration and β.
    pub fn run(&self, input: &Tensor<f32>, cfg: &RunConfig) -> Result<(Tensor<f32>, Vec<Policy>)> {
        let (_, objective) = self.kind.training().ok_or_else(|| self.kind.untrained())?;
        let (out, solved) = solve(self.network()?, objective, input, &cfg.mdp.eval_vi(), cfg.mdp.eval_beta())?;
        Ok((out, solved.into_iter().map(|s| s.policy).collect()))
    }

    /// Forecasts `samples` and hands each forecast to `score(index, forecast)`, in parallel;
    /// returns the scores in order. A network runs on the whole batch at once.
    pub fn forecast<R: Send>(
        &self,
        samples: &[&Sample],
        norm: &Normalisation,
        cfg: &RunConfig,
        score: impl Fn(usize, Forecast) -> Result<R> + Sync,
    ) -> Result<Vec<R>> {
        match self.kind {
            MethodKind::Ours | MethodKind::EnvOnly | MethodKind::Bc => {
                let inputs: Vec<Tensor<f32>> = samples
                    .par_iter()
                    .map(|s| input_channels(s, norm, &cfg.features).map(|(x, _)| x))
                    .collect::<Result<_>>()?;
                let (out, policies) = self.run(&Tensor::stack(&inputs)?, cfg)?;
                let per = out.len() / samples.len().max(1);
                let irl = self.kind.training().is_some_and(|(_, o)| o == Objective::MaxEntIrl);
                policies
                    .into_par_iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let output = &out.data()[i * per..(i + 1) * per];
                        let reward = irl.then(|| irl::reward_map(samples[i].grid(), output));
                        score(i, Forecast { reward, ..Forecast::stationary(p) })
                    })
                    .collect()
            }
            MethodKind::Random => samples
                .par_iter()
                .enumerate()
                .map(|(i, s)| score(i, Forecast::stationary(Policy::uniform(s.grid()))))
                .collect(),
            MethodKind::Ekf => samples
                .par_iter()
                .enumerate()
                .map(|(i, s)| {
                    let f = ekf::forecast(s, self.ekf.as_ref().unwrap_or(&cfg.evaluate.ekf))?;
                    score(i, Forecast { policies: f.policies, mean_path: Some(f.mean_path), reward: None })
                })
                .collect(),
        }
    }
}

/// The outputs of `net` for a batch of inputs `[N, C, H, W]` and each sample's policy under
/// `objective` (see [`Objective::solve`]; `vi` and `beta` for max-ent IRL), in parallel: the
/// one path from network inputs to policies.
pub fn solve(
    net: &Network,
    objective: Objective,
    input: &Tensor<f32>,
    vi: &ValueIterationConfig,
    beta: f64,
) -> Result<(Tensor<f32>, Vec<Solution>)> {
    let [n, _, rows, cols] = input.dims4("method::solve")?;
    let g = Grid { rows, cols };
    let out = net.predict(input)?;
    let per = out.len() / n.max(1);
    let solved = (0..n)
        .into_par_iter()
        .map(|i| objective.solve(g, &out.data()[i * per..(i + 1) * per], vi, beta))
        .collect::<Result<_>>()?;
    Ok((out, solved))
}
