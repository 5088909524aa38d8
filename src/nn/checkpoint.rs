//! Checkpoints: named tensors in safetensors, with JSON metadata.
//!
//! A model file holds exactly the network's state dict (PyTorch can read it with
//! `safetensors.torch.load_file` and `load_state_dict`) plus, under the safetensors
//! `__metadata__` key `kinirl`, a JSON [`CheckpointMeta`]: the architecture, the step, the
//! resolved run configuration, the seed and the code version. The optimizer state for resuming
//! lives in a sibling file (`<name>.optim.safetensors`) stamped with the same step. Writes are
//! atomic; a truncated or corrupt file is an error naming the file, never a panic.
//!
//! [`load_weights`] also accepts the authors' legacy `.pth` files (see
//! [`super::torch_import`]), so that every command taking weights takes either.

use super::network::{Network, NetworkConfig};
use super::optim::Optimizer;
use super::InitScheme;
use crate::error::{Error, Result};
use crate::tensor::Tensor;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What a checkpoint records besides its tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// The architecture.
    pub network: NetworkConfig,
    /// Training steps taken when it was written.
    pub step: u64,
    /// The run's seed.
    pub seed: u64,
    /// `crate::io::code_version()` of the writer.
    pub code_version: String,
    /// The resolved run configuration (free-form JSON).
    pub config: serde_json::Value,
}

const META_KEY: &str = "kinirl";

/// Tensors with their names, in file order.
pub type NamedTensors = Vec<(String, Tensor<f32>)>;

fn to_bytes(tensors: &[(String, Tensor<f32>)], meta: &str) -> Result<Vec<u8>> {
    let raw: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(n, t)| {
            let bytes = t.data().iter().flat_map(|x| x.to_le_bytes()).collect();
            (n.clone(), bytes, t.shape().to_vec())
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = raw
        .iter()
        .map(|(n, b, s)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| Error::invalid(format!("tensor `{n}`"), e.to_string()))
        })
        .collect::<Result<_>>()?;
    let info = HashMap::from([(META_KEY.to_string(), meta.to_string())]);
    safetensors::serialize(views, Some(info)).map_err(|e| Error::invalid("safetensors serialisation", e.to_string()))
}

/// Reads all tensors and the `kinirl` metadata string of a safetensors file.
pub fn read_safetensors(path: &Path) -> Result<(NamedTensors, Option<String>)> {
    parse_safetensors(path, &crate::io::read(path)?)
}

/// Parses the bytes of a safetensors file (`path` names it in errors): its tensors and its
/// `kinirl` metadata string.
pub fn parse_safetensors(path: &Path, bytes: &[u8]) -> Result<(NamedTensors, Option<String>)> {
    let corrupt = |d: String| Error::format(path, "safetensors data", d);
    let st =
        SafeTensors::deserialize(bytes).map_err(|e| corrupt(format!("{e} (truncated or not a safetensors file?)")))?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| corrupt(e.to_string()))?;
    let meta = header.metadata().as_ref().and_then(|m| m.get(META_KEY).cloned());
    let mut names: Vec<String> = st.names().iter().map(|s| s.to_string()).collect();
    names.sort();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let view = st.tensor(&name).map_err(|e| corrupt(format!("tensor `{name}`: {e}")))?;
        if view.dtype() != Dtype::F32 {
            return Err(Error::format(
                path,
                format!("tensor `{name}`"),
                format!("dtype {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> =
            view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        out.push((name.clone(), Tensor::from_vec(view.shape(), data)?));
    }
    Ok((out, meta))
}

fn parse_meta(path: &Path, meta: Option<String>) -> Result<CheckpointMeta> {
    let text = meta.ok_or_else(|| Error::format(path, "__metadata__.kinirl", "missing: not a kinirl checkpoint"))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, "__metadata__.kinirl", e.to_string()))
}

/// Writes a model checkpoint atomically.
pub fn save_model(path: &Path, net: &Network, meta: &CheckpointMeta) -> Result<()> {
    let json = serde_json::to_string(meta).map_err(|e| Error::invalid("checkpoint metadata", e.to_string()))?;
    crate::io::write_atomic(path, &to_bytes(&net.state(), &json)?)
}

/// Reads a model checkpoint written by [`save_model`].
pub fn load_model(path: &Path) -> Result<(Network, CheckpointMeta)> {
    parse_model(path, &crate::io::read(path)?)
}

/// Parses the bytes of a model checkpoint (`path` names it in errors).
pub fn parse_model(path: &Path, bytes: &[u8]) -> Result<(Network, CheckpointMeta)> {
    let (tensors, meta) = parse_safetensors(path, bytes)?;
    let meta = parse_meta(path, meta)?;
    let mut net = Network::new(meta.network.clone(), InitScheme::Authors, 0)?;
    net.load_state(&tensors, &path.display().to_string())?;
    Ok((net, meta))
}

/// The optimizer file that belongs to a model checkpoint.
pub fn optimizer_path(model: &Path) -> PathBuf {
    let stem = model.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    model.with_file_name(format!("{stem}.optim.safetensors"))
}

/// Writes the optimizer state beside a model checkpoint (call before [`save_model`] so that a
/// model file is never newer than its optimizer state).
pub fn save_optimizer(model: &Path, opt: &Optimizer, names: &[String], meta: &CheckpointMeta) -> Result<()> {
    let json = serde_json::to_string(meta).map_err(|e| Error::invalid("checkpoint metadata", e.to_string()))?;
    crate::io::write_atomic(&optimizer_path(model), &to_bytes(&opt.state_tensors(names), &json)?)
}

/// Restores the optimizer state of a model checkpoint; the two files must carry the same step.
pub fn load_optimizer(model: &Path, opt: &mut Optimizer, names: &[String], step: u64) -> Result<()> {
    let path = optimizer_path(model);
    let (tensors, meta) = read_safetensors(&path)?;
    let meta = parse_meta(&path, meta)?;
    if meta.step != step {
        return Err(Error::format(
            &path,
            "__metadata__.kinirl.step",
            format!("optimizer state is from step {}, the model from step {step}", meta.step),
        ));
    }
    opt.load_state_tensors(names, &tensors, step, &path.display().to_string())
}

/// Loads weights from a kinirl checkpoint or from the authors' legacy `.pth`, which holds no
/// architecture: `config` says which network its tensors belong to.
pub fn load_weights(path: &Path, config: &NetworkConfig) -> Result<Network> {
    let bytes = crate::io::read(path)?;
    if bytes.starts_with(&[0x80]) || bytes.starts_with(b"PK") {
        let ckpt = super::torch_import::parse_torch_legacy(path, &bytes)?;
        let mut net = Network::new(config.clone(), InitScheme::Authors, 0)?;
        net.load_state(&ckpt.tensors, &path.display().to_string())?;
        return Ok(net);
    }
    Ok(load_model(path)?.0)
}

/// Converts the authors' legacy `.pth` checkpoint `input` to a kinirl checkpoint `output`
/// (the paper's network; the file's scalars, such as its `step`, recorded in the metadata).
pub fn import_torch(input: &Path, output: &Path) -> Result<Network> {
    let net = load_weights(input, &NetworkConfig::default())?;
    let ckpt = super::torch_import::read_torch_legacy(input)?;
    let meta = CheckpointMeta {
        network: net.config.clone(),
        step: ckpt.scalars.get("step").copied().unwrap_or(0.0) as u64,
        seed: 0,
        code_version: crate::io::code_version(),
        config: serde_json::json!({ "imported_from": input.display().to_string(), "scalars": ckpt.scalars }),
    };
    save_model(output, &net, &meta)?;
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(net: &Network, step: u64) -> CheckpointMeta {
        CheckpointMeta {
            network: net.config.clone(),
            step,
            seed: 3,
            code_version: crate::io::code_version(),
            config: serde_json::json!({"lr": 5e-4}),
        }
    }

    #[test]
    fn model_and_optimizer_round_trip() {
        let dir = std::env::temp_dir().join(format!("kinirl-ckpt-{}", std::process::id()));
        let path = dir.join("m.safetensors");
        let net = Network::new(NetworkConfig::default(), InitScheme::Authors, 5).unwrap();
        let mut opt = Optimizer::new(Default::default(), &net.params);
        let mut params = net.params.clone();
        let grads: Vec<Tensor<f32>> = params.iter().map(|p| Tensor::full(p.shape(), 0.01)).collect();
        opt.step(&mut params, &grads).unwrap();
        save_optimizer(&path, &opt, &net.names, &meta(&net, 1)).unwrap();
        save_model(&path, &net, &meta(&net, 1)).unwrap();
        let (back, m) = load_model(&path).unwrap();
        assert_eq!(back, net);
        assert_eq!(m, meta(&net, 1));
        let mut fresh = Optimizer::new(Default::default(), &net.params);
        load_optimizer(&path, &mut fresh, &net.names, 1).unwrap();
        assert_eq!(fresh, opt);
        assert!(load_optimizer(&path, &mut fresh, &net.names, 2).unwrap_err().to_string().contains("step 1"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn truncated_and_corrupt_files_are_clear_errors() {
        let dir = std::env::temp_dir().join(format!("kinirl-ckpt-bad-{}", std::process::id()));
        let path = dir.join("m.safetensors");
        let cfg = NetworkConfig { stage_one_widths: vec![2, 2, 2], features: 2, hidden: 2, ..Default::default() };
        let net = Network::new(cfg, InitScheme::Authors, 5).unwrap();
        save_model(&path, &net, &meta(&net, 0)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let bad = dir.join("bad.safetensors");
        for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&bad, &bytes[..cut]).unwrap();
            let e = load_model(&bad).unwrap_err().to_string();
            assert!(e.contains("bad.safetensors"), "cut {cut}: {e}");
        }
        let mut flipped = bytes.clone();
        flipped[10] = b'}';
        std::fs::write(&bad, &flipped).unwrap();
        assert!(load_model(&bad).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
