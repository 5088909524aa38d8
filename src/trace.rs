//! Trace mode: everything one training step computed, written to disk for inspection and
//! teaching (see `docs/TUTORIAL.md`).
//!
//! For each traced step, `trace/step-NNNNNN/` receives, for the batch's first sample:
//! the ten input channels, the reward map, value-iteration result, the policy (one plane per
//! action), the expected and demonstrated visitation and their difference (the gradient seed)
//! and the stage-one feature maps, as JSON arrays and PNG heatmaps; its past and future paths
//! (`sample.json`); per-layer activation statistics; per-parameter gradient norms, weight norms
//! and the size of the optimizer's update; and `tape.txt` (and `tape.json`), the tape of the
//! step — every op with its inputs, shape, value norm and gradient norm. At the end of a traced
//! run, `trace/index.html` shows every traced step in one self-contained page
//! ([`crate::viewer`]).

use crate::autograd::{Grads, Tape, Var};
use crate::error::{Error, Result};
use crate::irl::IrlSample;
use crate::mdp::{Cell, Grid, ACTION_NAMES};
use crate::tensor::Tensor;
use crate::viz::{heatmap, Image, Scale};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which steps are traced.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TraceConfig {
    /// Trace every this many steps (none by default).
    pub every: Option<u64>,
    /// Trace these steps.
    pub steps: Vec<u64>,
}

impl TraceConfig {
    /// Whether `step` is traced.
    pub fn traces(&self, step: u64) -> bool {
        self.steps.contains(&step) || self.every.is_some_and(|e| e > 0 && step.is_multiple_of(e))
    }

    /// The directory of a traced step.
    pub fn dir(out: &Path, step: u64) -> PathBuf {
        out.join("trace").join(format!("step-{step:06}"))
    }
}

/// Writes `trace/index.html`, the viewer of every step of the run in `out` traced so far, when
/// tracing was asked for and any step was traced.
pub fn write_viewer(out: &Path, cfg: &TraceConfig) -> Result<()> {
    if *cfg == TraceConfig::default() || !out.join("trace").is_dir() {
        return Ok(());
    }
    crate::viewer::write_trace_viewer(out)
}

/// Writes a map as `<name>.json` and `<name>.png` (upscaled ×4).
pub fn write_map(dir: &Path, name: &str, values: &[f64], g: Grid, scale: Scale) -> Result<()> {
    crate::io::write_json_atomic(&dir.join(format!("{name}.json")), &g.rows_json(values))?;
    heatmap(values, g.rows, g.cols, scale).upscale(4).save_png(&dir.join(format!("{name}.png")))
}

/// Statistics of one activation tensor.
#[derive(Clone, Debug, Serialize)]
pub struct ActivationStats {
    /// Node on the tape.
    pub node: usize,
    /// Shape.
    pub shape: Vec<usize>,
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Share of exact zeros (dead ReLUs).
    pub zero_fraction: f64,
}

fn stats(node: usize, t: &Tensor<f32>) -> ActivationStats {
    let n = t.len().max(1) as f64;
    let mean = t.data().iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = t.data().iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    let zeros = t.data().iter().filter(|&&v| v == 0.0).count() as f64 / n;
    ActivationStats { node, shape: t.shape().to_vec(), mean, std: var.sqrt(), zero_fraction: zeros }
}

/// Everything a traced step hands over.
pub struct StepTrace<'a> {
    /// Step number.
    pub step: u64,
    /// The step's tape.
    pub tape: &'a Tape<f32>,
    /// All gradients of the step (kept for every node).
    pub grads: &'a Grads<f32>,
    /// The network input node.
    pub input: Var,
    /// The stage-one features node.
    pub features: Var,
    /// The output node.
    pub output: Var,
    /// The first sample's IRL quantities (IRL methods).
    pub irl: Option<&'a IrlSample>,
    /// Parameter names.
    pub names: &'a [String],
    /// Parameters before the optimizer step.
    pub before: &'a [Tensor<f32>],
    /// Parameters after it.
    pub after: &'a [Tensor<f32>],
    /// Parameter nodes on the tape.
    pub params: &'a [Var],
    /// The first sample's file.
    pub source: &'a str,
    /// The first sample's (augmented) past path.
    pub past: &'a [Cell],
    /// Its (augmented) future path, the demonstration.
    pub future: &'a [Cell],
}

/// The first `channels` planes of a batch's first sample (NCHW).
fn first_sample_planes(t: &Tensor<f32>, channels: usize, g: Grid) -> Vec<Vec<f64>> {
    t.data().chunks(g.len()).take(channels).map(|plane| plane.iter().map(|&v| v as f64).collect()).collect()
}

/// Writes the first sample's planes as `<name>.json` (`[channel][x][y]`, compact: it is large)
/// and `<name>.png` (a panel of heatmaps).
fn write_planes(dir: &Path, name: &str, t: &Tensor<f32>, channels: usize, g: Grid) -> Result<()> {
    let planes = first_sample_planes(t, channels, g);
    let json = serde_json::Value::Array(planes.iter().map(|p| g.rows_json(p)).collect());
    let path = dir.join(format!("{name}.json"));
    let text =
        serde_json::to_string(&json).map_err(|e| Error::invalid("JSON output", format!("{}: {e}", path.display())))?;
    crate::io::write_atomic(&path, text.as_bytes())?;
    let images: Vec<Image> = planes.iter().map(|p| heatmap(p, g.rows, g.cols, Scale::Auto).upscale(2)).collect();
    Image::grid(&images, 5, 4).save_png(&dir.join(format!("{name}.png")))
}

/// Writes the trace of one step into `dir`.
pub fn write_step(dir: &Path, t: &StepTrace) -> Result<()> {
    let x = t.tape.value(t.input);
    let [_, c, rows, cols] = x.dims4("trace")?;
    let g = Grid { rows, cols };
    let hw = g.len();
    write_planes(dir, "input_channels", x, c, g)?;
    let channel = |k: usize| &x.data()[k * hw..(k + 1) * hw];
    let summary: Vec<serde_json::Value> = (0..c)
        .map(|k| {
            let v = channel(k);
            let mean = v.iter().map(|&a| a as f64).sum::<f64>() / hw as f64;
            let (lo, hi) = v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &y| (a.min(y), b.max(y)));
            serde_json::json!({ "channel": k, "mean": mean, "min": lo, "max": hi })
        })
        .collect();
    crate::io::write_json_atomic(
        &dir.join("sample.json"),
        &serde_json::json!({
            "source": t.source,
            "kappa": channel(5).first(), "vx": channel(6).first(), "vy": channel(7).first(),
            "channels": summary,
            "past": t.past, "future": t.future,
        }),
    )?;
    let out = t.tape.value(t.output);
    let out_plane: Vec<f64> = out.data()[..hw].iter().map(|&v| v as f64).collect();
    write_map(dir, "reward", &out_plane, g, Scale::Auto)?;
    if let Some(s) = t.irl {
        write_map(dir, "value", &s.value.value, g, Scale::Auto)?;
        for (a, name) in ACTION_NAMES.iter().enumerate() {
            let p: Vec<f64> = s.policy.prob[a].iter().map(|&v| v as f64).collect();
            write_map(dir, &format!("policy_{name}"), &p, g, Scale::Fixed(0.0, 1.0))?;
        }
        write_map(dir, "expected_svf", &s.expected_svf, g, Scale::Log(1e-3))?;
        write_map(dir, "demo_svf", &s.demo_svf, g, Scale::Auto)?;
        write_map(dir, "svf_diff", &s.seed(), g, Scale::Auto)?;
        crate::io::write_json_atomic(
            &dir.join("mdp.json"),
            &serde_json::json!({
                "value_iteration": { "iterations": s.value.iterations, "residual": s.value.residual, "converged": s.value.converged },
                "nll": s.nll,
                "svf_gap_l1": s.svf_gap(),
                "expected_svf_mass": s.expected_svf.iter().sum::<f64>(),
                "demo_svf_mass": s.demo_svf.iter().sum::<f64>(),
            }),
        )?;
    }
    let f = t.tape.value(t.features);
    write_planes(dir, "stage_one_features", f, f.shape()[1], g)?;
    let listing = t.tape.listing(Some(t.grads));
    let mut text = format!("# tape of step {}: {} nodes\n", t.step, listing.len());
    for n in &listing {
        text.push_str(&format!("{n}\n"));
    }
    crate::io::write_atomic(&dir.join("tape.txt"), text.as_bytes())?;
    crate::io::write_json_atomic(&dir.join("tape.json"), &listing)?;
    let mut activations: BTreeMap<String, ActivationStats> = BTreeMap::new();
    for n in listing.iter().filter(|n| n.op == "conv2d") {
        let v = Var::from_index(n.id);
        activations.insert(n.label.clone(), stats(n.id, t.tape.value(v)));
    }
    let layers: Vec<serde_json::Value> = t
        .names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let grad = t.grads.get(t.params[i]).map_or(0.0, |g| g.norm());
            let update = t.before[i].max_abs_diff(&t.after[i]).unwrap_or(f64::NAN);
            let delta: f64 = t.before[i].data().iter().zip(t.after[i].data()).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt();
            serde_json::json!({ "name": name, "grad_norm": grad, "weight_norm": t.before[i].norm(), "update_norm": delta, "update_max": update })
        })
        .collect();
    crate::io::write_json_atomic(
        &dir.join("layers.json"),
        &serde_json::json!({ "activations": activations, "parameters": layers }),
    )
}
