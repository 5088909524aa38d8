//! The paper's networks (Zhang et al. 2018, §3.2, Fig. 2) and their parameters.
//!
//! * **Two-stage** (ours): stage one maps the environment channels through 3 × 3 dilated convs,
//!   each preceded by reflection padding equal to its dilation and followed by ReLU
//!   (5 → 64 → 64 → 64 → F with dilations 1, 2, 5, 1); stage two concatenates the F maps with
//!   the kinematic and position channels and regresses the reward with 1 × 1 convs
//!   (F + 5 → H → H → H → 1, ReLU between).
//! * **Environment-only** (deep IRL without kinematics): stage one plus a 1 × 1 conv F → 1.
//! * **Behaviour cloning**: the two-stage network with 4 action logits.
//!
//! Parameter names follow the PyTorch state dicts of the authors' modules (`HybridDilated`,
//! `OnlyEnvDilated`): `feat_block.{1,4,7,10}` for the stage-one convs (an `nn.Sequential` of
//! pad, conv, ReLU triples), `feat_block.12` for the environment-only head, and
//! `regression_block.{0,2,4,6}` for stage two (conv, ReLU pairs).

use super::init::{init_conv, InitScheme};
use crate::autograd::{Conv2dParams, PadMode, Tape, Var, WinogradTile};
use crate::error::{Error, Result};
use crate::tensor::{Float, Tensor};
use serde::{Deserialize, Serialize};

/// Which of the paper's networks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    /// Stage one + stage two, one reward per cell (the paper's method).
    TwoStage,
    /// Stage one + a 1 × 1 conv to a reward (deep IRL without kinematics).
    EnvOnly,
    /// The two-stage network with 4 action logits per cell (behaviour cloning).
    BehaviourCloning,
}

/// Architecture of a network. Widths, dilations and channel counts are configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Which network (default `two_stage`).
    pub kind: NetworkKind,
    /// Environment channels fed to stage one: channels `0..env_channels` of the input (default 5).
    pub env_channels: usize,
    /// Kinematic and position channels fed to stage two: the next `kinematic_channels` input
    /// channels (default 5: κ, vx, vy, x, y).
    pub kinematic_channels: usize,
    /// Widths of the hidden stage-one convs (default `[64, 64, 64]`).
    pub stage_one_widths: Vec<usize>,
    /// Dilation of each stage-one conv, one more than `stage_one_widths` (default `[1, 2, 5, 1]`).
    pub dilations: Vec<usize>,
    /// Stage-one output maps F (default 25).
    pub features: usize,
    /// Stage-two hidden width H (default 64).
    pub hidden: usize,
    /// Number of H-wide stage-two layers (default 3).
    pub hidden_layers: usize,
    /// The Winograd algorithm of the wide 3×3 stage-one layers (default `f4x4`, 44% fewer
    /// multiply-adds than `f2x2` with a larger rounding error). Arithmetic, not architecture:
    /// it changes the rounding, not the model.
    pub winograd: WinogradTile,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig {
            kind: NetworkKind::TwoStage,
            env_channels: 5,
            kinematic_channels: 5,
            stage_one_widths: vec![64, 64, 64],
            dilations: vec![1, 2, 5, 1],
            features: 25,
            hidden: 64,
            hidden_layers: 3,
            winograd: WinogradTile::default(),
        }
    }
}

/// One conv layer: its PyTorch name prefix, its channels, and its kernel, dilation, padding
/// and activation (reflection padding before, ReLU after, as the authors' `nn.Sequential`s).
#[derive(Clone, Debug, PartialEq)]
pub struct ConvLayer {
    /// State-dict prefix, e.g. `feat_block.4`.
    pub name: String,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel, dilation, padding and activation.
    pub params: Conv2dParams,
}

impl NetworkConfig {
    /// Input channels the network reads.
    pub fn input_channels(&self) -> usize {
        match self.kind {
            NetworkKind::EnvOnly => self.env_channels,
            NetworkKind::TwoStage | NetworkKind::BehaviourCloning => self.env_channels + self.kinematic_channels,
        }
    }

    /// Output channels: 1 reward, or 4 action logits.
    pub fn output_channels(&self) -> usize {
        match self.kind {
            NetworkKind::BehaviourCloning => 4,
            NetworkKind::TwoStage | NetworkKind::EnvOnly => 1,
        }
    }

    /// Checks the configuration and lays out the stage-one and stage-two layers.
    pub fn layers(&self) -> Result<(Vec<ConvLayer>, Vec<ConvLayer>)> {
        let bad = |d: String| Error::invalid("network configuration", d);
        if self.dilations.len() != self.stage_one_widths.len() + 1 {
            return Err(bad(format!(
                "dilations has {} entries but needs one per stage-one conv ({})",
                self.dilations.len(),
                self.stage_one_widths.len() + 1
            )));
        }
        let sizes = [self.env_channels, self.features, self.hidden];
        if sizes.contains(&0) || self.dilations.contains(&0) || self.stage_one_widths.contains(&0) {
            return Err(bad("channel counts, widths and dilations must be ≥ 1".into()));
        }
        let mut chans = vec![self.env_channels];
        chans.extend(&self.stage_one_widths);
        chans.push(self.features);
        let stage_one: Vec<ConvLayer> = self
            .dilations
            .iter()
            .enumerate()
            .map(|(i, &d)| ConvLayer {
                name: format!("feat_block.{}", 3 * i + 1),
                cin: chans[i],
                cout: chans[i + 1],
                params: Conv2dParams {
                    kernel: 3,
                    dilation: d,
                    pad: d,
                    pad_mode: PadMode::Reflect,
                    relu: true,
                    winograd: self.winograd,
                },
            })
            .collect();
        let one_by_one = |name: String, cin, cout, relu| ConvLayer {
            name,
            cin,
            cout,
            params: Conv2dParams { relu, ..Conv2dParams::plain(1, 1) },
        };
        let stage_two = match self.kind {
            NetworkKind::EnvOnly => {
                vec![one_by_one(format!("feat_block.{}", 3 * stage_one.len()), self.features, 1, false)]
            }
            NetworkKind::TwoStage | NetworkKind::BehaviourCloning => {
                let mut widths = vec![self.features + self.kinematic_channels];
                widths.extend(std::iter::repeat_n(self.hidden, self.hidden_layers));
                widths.push(self.output_channels());
                (0..widths.len() - 1)
                    .map(|i| {
                        let last = i == widths.len() - 2;
                        one_by_one(format!("regression_block.{}", 2 * i), widths[i], widths[i + 1], !last)
                    })
                    .collect()
            }
        };
        Ok((stage_one, stage_two))
    }
}

/// A network: its configuration and its parameters, in state-dict order.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// The architecture.
    pub config: NetworkConfig,
    /// Stage-one layers.
    pub stage_one: Vec<ConvLayer>,
    /// Stage-two layers (for the environment-only network, its 1 × 1 head).
    pub stage_two: Vec<ConvLayer>,
    /// Parameter names (`<layer>.weight`, `<layer>.bias`), in state-dict order.
    pub names: Vec<String>,
    /// Parameter values, aligned with `names`.
    pub params: Vec<Tensor<f32>>,
}

/// What a forward pass produced.
#[derive(Clone, Copy, Debug)]
pub struct Forward {
    /// The output map: rewards `[N, 1, H, W]` or logits `[N, 4, H, W]`.
    pub output: Var,
    /// Stage-one feature maps `[N, F, H, W]` (Figure 6).
    pub features: Var,
}

impl Network {
    /// A freshly initialised network (see [`InitScheme`]), seeded.
    pub fn new(config: NetworkConfig, scheme: InitScheme, seed: u64) -> Result<Self> {
        let (stage_one, stage_two) = config.layers()?;
        let mut names = Vec::new();
        let mut params = Vec::new();
        for (i, layer) in stage_one.iter().chain(&stage_two).enumerate() {
            // The authors' `init_weights()` draws every conv of `feat_block` from Kaiming-normal:
            // stage one, and the environment-only network's head (`feat_block.12`).
            let kaiming = scheme == InitScheme::Kaiming || layer.name.starts_with("feat_block.");
            let (w, b) = init_conv(layer, kaiming, seed, i as u64);
            names.push(format!("{}.weight", layer.name));
            params.push(w);
            names.push(format!("{}.bias", layer.name));
            params.push(b);
        }
        Ok(Network { config, stage_one, stage_two, names, params })
    }

    /// Replaces every parameter from a list of named tensors (a state dict), which must hold
    /// exactly this network's names and shapes.
    pub fn load_state(&mut self, tensors: &[(String, Tensor<f32>)], source: &str) -> Result<()> {
        let bad = |d: String| Error::invalid(format!("weights from {source}"), d);
        for (name, t) in tensors {
            if !self.names.contains(name) {
                return Err(bad(format!("unexpected tensor `{name}` for a {:?} network", self.config.kind)));
            }
            if let Some(i) = t.first_non_finite() {
                return Err(bad(format!("tensor `{name}` has a non-finite value at flat index {i}")));
            }
        }
        for (name, slot) in self.names.iter().zip(self.params.iter_mut()) {
            let (_, t) =
                tensors.iter().find(|(n, _)| n == name).ok_or_else(|| bad(format!("missing tensor `{name}`")))?;
            if t.shape() != slot.shape() {
                return Err(bad(format!(
                    "tensor `{name}` has shape {:?}, the network expects {:?}",
                    t.shape(),
                    slot.shape()
                )));
            }
            *slot = t.clone();
        }
        Ok(())
    }

    /// The parameters as named tensors (a state dict).
    pub fn state(&self) -> Vec<(String, Tensor<f32>)> {
        self.names.iter().cloned().zip(self.params.iter().cloned()).collect()
    }

    /// Total number of scalar parameters.
    pub fn num_parameters(&self) -> usize {
        self.params.iter().map(|p| p.len()).sum()
    }

    /// Records the parameters on a tape (cast to `T`), in state-dict order.
    pub fn record_params<T: Float>(&self, tape: &mut Tape<T>) -> Vec<Var> {
        self.names.iter().zip(&self.params).map(|(n, p)| tape.param(p.cast::<T>(), n)).collect()
    }

    /// Forward pass of `input` (`[N, C, H, W]`, C ≥ the network's input channels) with the
    /// parameter nodes `params` from [`Network::record_params`].
    pub fn forward<T: Float>(&self, tape: &mut Tape<T>, input: Var, params: &[Var]) -> Result<Forward> {
        let [_, c, _, _] = tape.value(input).dims4("network forward")?;
        if c < self.config.input_channels() {
            return Err(Error::shape(
                "network forward",
                &[tape.value(input).shape()],
                format!("the network reads {} input channels", self.config.input_channels()),
            ));
        }
        let mut p = params.chunks(2);
        let mut apply = |tape: &mut Tape<T>, x: Var, layer: &ConvLayer| -> Result<Var> {
            let [w, b] = p.next().expect("two parameters per layer") else {
                unreachable!("parameters come in weight, bias pairs")
            };
            let y = tape.conv2d(x, *w, Some(*b), layer.params)?;
            tape.set_label(y, layer.name.as_str());
            Ok(y)
        };
        let mut x = tape.slice_channels(input, 0, self.config.env_channels)?;
        for layer in &self.stage_one {
            x = apply(tape, x, layer)?;
        }
        let features = x;
        let mut y = match self.config.kind {
            NetworkKind::EnvOnly => features,
            NetworkKind::TwoStage | NetworkKind::BehaviourCloning => {
                let kin = tape.slice_channels(input, self.config.env_channels, self.config.kinematic_channels)?;
                tape.concat(&[features, kin])?
            }
        };
        for layer in &self.stage_two {
            y = apply(tape, y, layer)?;
        }
        Ok(Forward { output: y, features })
    }

    /// Convenience inference: the output map for `input`, in `f32`.
    pub fn predict(&self, input: &Tensor<f32>) -> Result<Tensor<f32>> {
        let mut tape = Tape::new();
        let params = self.record_params(&mut tape);
        let x = tape.input(input.clone());
        let out = self.forward(&mut tape, x, &params)?;
        Ok(tape.value(out.output).clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_network_has_the_authors_names_and_shapes() {
        let net = Network::new(NetworkConfig::default(), InitScheme::Authors, 0).unwrap();
        let shapes: Vec<(String, Vec<usize>)> =
            net.names.iter().cloned().zip(net.params.iter().map(|p| p.shape().to_vec())).collect();
        assert_eq!(shapes[0], ("feat_block.1.weight".into(), vec![64, 5, 3, 3]));
        assert_eq!(shapes[6], ("feat_block.10.weight".into(), vec![25, 64, 3, 3]));
        assert_eq!(shapes[8], ("regression_block.0.weight".into(), vec![64, 30, 1, 1]));
        assert_eq!(shapes[14], ("regression_block.6.weight".into(), vec![1, 64, 1, 1]));
        assert_eq!(shapes.len(), 16);
        let env = Network::new(
            NetworkConfig { kind: NetworkKind::EnvOnly, ..NetworkConfig::default() },
            InitScheme::Authors,
            0,
        )
        .unwrap();
        assert_eq!(env.names.last().unwrap(), "feat_block.12.bias");
        let bc = Network::new(
            NetworkConfig { kind: NetworkKind::BehaviourCloning, ..NetworkConfig::default() },
            InitScheme::Authors,
            0,
        )
        .unwrap();
        assert_eq!(bc.params[14].shape(), &[4, 64, 1, 1]);
    }

    /// As the authors' `init_weights()`, which walks `feat_block`: the environment-only head
    /// `feat_block.12` is Kaiming-normal (std √2/5 for its 25 inputs, so some weights exceed
    /// PyTorch's default bound 1/5), the two-stage network's stage two keeps the default.
    #[test]
    fn authors_init_is_kaiming_normal_in_feat_block_only() {
        let max_abs = |net: &Network, name: &str| {
            let i = net.names.iter().position(|n| n == name).unwrap();
            net.params[i].data().iter().fold(0.0f32, |m, &x| m.max(x.abs()))
        };
        let env_cfg = NetworkConfig { kind: NetworkKind::EnvOnly, ..NetworkConfig::default() };
        let env = Network::new(env_cfg, InitScheme::Authors, 0).unwrap();
        assert!(max_abs(&env, "feat_block.12.weight") > 0.2, "the head is not Kaiming-normal");
        let ours = Network::new(NetworkConfig::default(), InitScheme::Authors, 0).unwrap();
        assert!(max_abs(&ours, "regression_block.6.weight") <= 1.0 / 8.0, "stage two is not PyTorch's default");
    }

    #[test]
    fn output_keeps_the_spatial_size() {
        let cfg = NetworkConfig { stage_one_widths: vec![4, 4, 4], features: 3, hidden: 4, ..NetworkConfig::default() };
        let net = Network::new(cfg, InitScheme::Authors, 1).unwrap();
        let y = net.predict(&Tensor::full(&[2, 10, 13, 11], 0.5)).unwrap();
        assert_eq!(y.shape(), &[2, 1, 13, 11]);
    }

    /// Central finite differences in f64 for the whole two-stage network (small widths, every
    /// parameter tensor), through a weighted sum of its output.
    #[test]
    fn whole_two_stage_network_passes_a_gradient_check() {
        use crate::autograd::gradcheck::{check, CheckOptions};
        let cfg = NetworkConfig { stage_one_widths: vec![6, 5, 4], features: 3, hidden: 4, ..NetworkConfig::default() };
        let net = Network::new(cfg, InitScheme::Kaiming, 2).unwrap();
        let n = 2 * 10 * 13 * 12;
        let x =
            Tensor::<f64>::from_vec(&[2, 10, 13, 12], (0..n).map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0).collect())
                .unwrap();
        let w = Tensor::<f64>::from_vec(&[2, 1, 13, 12], (0..312).map(|i| ((i * 7 % 11) as f64 - 5.0) / 5.0).collect())
            .unwrap();
        let params: Vec<Tensor<f64>> = net.params.iter().map(|p| p.cast()).collect();
        let report = check(
            &params,
            |tape, vars| {
                let input = tape.input(x.clone());
                let out = net.forward(tape, input, vars)?.output;
                let weights = tape.input(w.clone());
                let prod = tape.mul(out, weights)?;
                Ok(tape.sum(prod))
            },
            &CheckOptions { max_per_input: 8, ..CheckOptions::default() },
        )
        .unwrap();
        assert!(report.passed(), "worst {:.3e}", report.worst());
        assert_eq!(report.worst_per_input.len(), 16);
    }

    #[test]
    fn bad_configurations_and_weights_are_rejected() {
        let cfg = NetworkConfig { dilations: vec![1, 2], ..NetworkConfig::default() };
        assert!(Network::new(cfg, InitScheme::Authors, 0).is_err());
        let mut net = Network::new(NetworkConfig::default(), InitScheme::Authors, 0).unwrap();
        let mut state = net.state();
        state[3].1 = Tensor::zeros(&[65]);
        let e = net.load_state(&state, "test").unwrap_err().to_string();
        assert!(e.contains("feat_block.4.bias") && e.contains("[65]"), "{e}");
        let mut state = net.state();
        state.pop();
        assert!(net.load_state(&state, "test").unwrap_err().to_string().contains("missing"));
        let mut state = net.state();
        state[0].1.data_mut()[7] = f32::NAN;
        assert!(net.load_state(&state, "test").unwrap_err().to_string().contains("index 7"));
    }
}
