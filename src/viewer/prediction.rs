//! The prediction viewer: the maps of one prediction, its demonstrated and a few sampled paths,
//! its metrics and the sample's kinematics, as `prediction.html`.

use super::{input_maps, policy_maps, write_page, Frame, MapLayer, Page, PathLayer, Scale};
use crate::data::sample::Sample;
use crate::error::Result;
use crate::mdp::sample::sample_path;
use crate::predict::{PredictConfig, Prediction};
use std::path::Path;

/// Paths sampled from the policy for display (the metrics use `cfg.samples` of their own).
const SHOWN_PATHS: usize = 5;

/// Writes the page of prediction `p` of `sample` to `path`.
pub fn write_prediction_viewer(path: &Path, sample: &Sample, p: &Prediction, cfg: &PredictConfig) -> Result<()> {
    let g = sample.grid();
    let planes: Vec<Vec<f64>> = p.input.data().chunks(g.len()).map(|c| c.iter().map(|&v| v as f64).collect()).collect();
    let prob: Vec<Vec<f64>> = p.policy.prob.iter().map(|a| a.iter().map(|&v| v as f64).collect()).collect();
    let mut maps = vec![
        MapLayer::new("reward", "reward r(s)", "MDP", Scale::Linear, &p.reward),
        MapLayer::new("value", "value V(s)", "MDP", Scale::Linear, &p.value.value),
        MapLayer::new(
            "expected_svf",
            format!("expected visitation E[SVF], {} steps", p.horizon),
            "MDP",
            Scale::Log,
            &p.svf,
        ),
    ];
    maps.extend(policy_maps(&prob));
    maps.extend(input_maps(&planes));
    let mut paths = vec![PathLayer { name: "past".into(), kind: "past", cells: sample.past.cells.clone() }];
    if !sample.future.cells.is_empty() {
        paths.push(PathLayer { name: "future (true)".into(), kind: "future", cells: sample.future.cells.clone() });
    }
    let mut rng = crate::rng::stream(cfg.seed, "viewer-paths", 0);
    paths.extend((1..=SHOWN_PATHS).map(|i| PathLayer {
        name: format!("sampled {i}"),
        kind: "sampled",
        cells: sample_path(std::slice::from_ref(&p.policy), p.start, p.horizon, &mut rng),
    }));
    let mut info: Vec<(String, serde_json::Value)> = vec![
        ("sample".into(), sample.source.display().to_string().into()),
        ("κ".into(), p.kinematics.kappa.into()),
        ("vx".into(), p.kinematics.vx.into()),
        ("vy".into(), p.kinematics.vy.into()),
        ("horizon (steps)".into(), p.horizon.into()),
        ("value iteration sweeps".into(), p.value.iterations.into()),
        ("value iteration residual".into(), p.value.residual.into()),
        ("value iteration converged".into(), p.value.converged.into()),
    ];
    if let Some(nll) = &p.nll {
        info.extend([
            ("NLL of the future".into(), nll.value.into()),
            ("zero-probability steps".into(), nll.zero_probability_steps.into()),
        ]);
    }
    if let Some(m) = &p.sampled {
        info.extend([
            (format!("Hausdorff, mean of {} sampled paths", m.samples), m.hausdorff_mean.into()),
            ("Hausdorff, std".into(), m.hausdorff_std.into()),
            ("ADE".into(), m.ade.into()),
            ("FDE".into(), m.fde.into()),
            (format!("minADE@{}", m.k), m.min_ade_k.into()),
            (format!("minFDE@{}", m.k), m.min_fde_k.into()),
        ]);
    }
    let mut page = Page::new("prediction", format!("kinirl prediction of {}", sample.source.display()), g);
    page.frames.push(Frame { label: "prediction".into(), step: None, maps, paths, info, tape: None, layers: None });
    write_page(path, &page)
}
