//! The paper's figures as PNGs (`kinirl figures`), on the synthetic benchmark with trained
//! checkpoints and on the authors' real examples with their published weights.
//!
//! | file | the paper's figure |
//! | --- | --- |
//! | `fig1_speed.png` | Fig. 1: one junction, two speeds — the forecast of a slow versus a fast vehicle (same environment and path, the velocity channels set to [`SPEEDS`] (3 and 6 m/s) along the past heading, and the horizon to the cells covered at that speed in the future's duration, as the authors' demo sets it from the past path's length) |
//! | `fig3_inputs.png` | Fig. 3: the input channels of a sample, with the past path (red) and future (white) |
//! | `fig4_timelapse.png` | Fig. 4: reward map and forecast at successive moments of one test route |
//! | `fig5_methods.png` | Fig. 5: the methods' forecasts side by side on the same samples |
//! | `fig6_features.png` | Fig. 6: selected stage-one feature maps (the eight with the largest spread) |
//! | `fig7_kinematics.png` | Fig. 7: kinematics alone (environment channels replaced by the authors' constants) versus kinematics with the environment |
//!
//! Rows are samples; within a row the panels are, left to right, as listed in
//! `figures/README.md`. Forecasts are expected visitation maps on a log scale.
//!
//! **Figure 1 as a number**: over the junction samples, the share of forecast visitation mass
//! at least [`TURN_RADIUS`] cells from the vehicle whose bearing deviates from the current
//! heading by more than [`TURN_ANGLE_DEG`] — mass leaving on a turning branch — at the two [`SPEEDS`],
//! with the paired 95% interval of the difference.

use crate::config::RunConfig;
use crate::data::dataset::{Dataset, Item};
use crate::data::features::{input_channels, kinematics_only, Normalisation};
use crate::data::sample::{PathPolicy, Sample};
use crate::data::schema::{Situation, Split};
use crate::error::{Error, Result};
use crate::experiment::{runner, Experiment};
use crate::irl;
use crate::mdp::{svf, Grid, Policy};
use crate::method::{Method, MethodKind};
use crate::metrics::{mean_ci, MeanCi};
use crate::nn::checkpoint::load_weights;
use crate::nn::{Network, NetworkConfig};
use crate::tensor::Tensor;
use crate::viz::{draw_cells, heatmap, sample_rgb, Image, Scale};
use serde::Serialize;
use std::path::Path;

/// Minimum distance (cells) from the vehicle for mass to count in the Figure 1 number.
pub const TURN_RADIUS: f64 = 6.0;
/// Bearing deviation (degrees) beyond which mass counts as turning.
pub const TURN_ANGLE_DEG: f64 = 35.0;
/// The two speeds of Figure 1 (m/s): in the benchmark's slow and fast junction bands
/// (`stats.slow_speed_mps`, `stats.fast_speed_mps`), and slow enough that the horizon (the
/// cells covered in the future's 6 s) fits in the 80 m crop.
pub const SPEEDS: [f64; 2] = [3.0, 6.0];

const SCALE: usize = 3;

fn panel(img: Image) -> Image {
    img.upscale(SCALE)
}

fn map_panel(values: &[f64], g: Grid, scale: Scale) -> Image {
    panel(heatmap(values, g.rows, g.cols, scale))
}

/// Forecast panel: visitation on a log scale with the past path in red.
fn forecast_panel(svf: &[f64], g: Grid, past: &[(i64, i64)]) -> Image {
    let mut img = heatmap(svf, g.rows, g.cols, Scale::Log(1e-3));
    draw_cells(&mut img, past.iter().copied(), [255, 0, 0]);
    panel(img)
}

/// A network's stage-one features for one input `[10, H, W]` (Figure 6).
fn stage_one(net: &Network, input: &Tensor<f32>) -> Result<Tensor<f32>> {
    let mut tape = crate::autograd::Tape::<f32>::new();
    let params = net.record_params(&mut tape);
    let x = tape.input(Tensor::stack([input])?);
    let f = net.forward(&mut tape, x, &params)?;
    Ok(tape.value(f.features).clone())
}

/// The reward map and policy of the reward method `ours` for one input `[10, H, W]`.
fn reward_policy(ours: &Method, input: &Tensor<f32>, cfg: &RunConfig) -> Result<(Vec<f64>, Policy)> {
    let g = Grid { rows: input.shape()[1], cols: input.shape()[2] };
    let (out, mut policies) = ours.run(&Tensor::stack([input])?, cfg)?;
    Ok((irl::reward_map(g, out.data()), policies.remove(0)))
}

/// A method's forecast (expected visitation over the future's length) for one sample.
fn forecast(method: &Method, sample: &Sample, norm: &Normalisation, cfg: &RunConfig) -> Result<Vec<f64>> {
    let fut = &sample.future.cells;
    let mut svf =
        method.forecast(&[sample], norm, cfg, |_, f| svf::expected_svf_seq(&f.policies, fut[0], fut.len()))?;
    Ok(svf.remove(0))
}

/// The input with the velocity channels set to `speed` (m/s) along the past heading.
fn with_speed(input: &Tensor<f32>, sample: &Sample, speed: f64) -> Tensor<f32> {
    let mut x = input.clone();
    let hw = input.shape()[1] * input.shape()[2];
    let (vx, vy) = (x.data()[6 * hw] as f64, x.data()[7 * hw] as f64);
    let norm = vx.hypot(vy);
    let duration = match (sample.past.times.first(), sample.past.times.last()) {
        (Some(a), Some(b)) if b > a => b - a,
        _ => 5.5,
    };
    // Displacement over the past window in cells, normalised by half the grid as the features.
    let half = input.shape()[1] as f64 / 2.0;
    let scale = if norm > 0.0 { speed * duration / half / norm } else { 0.0 };
    let (nvx, nvy) = ((vx * scale) as f32, (vy * scale) as f32);
    x.data_mut()[6 * hw..7 * hw].iter_mut().for_each(|v| *v = nvx);
    x.data_mut()[7 * hw..8 * hw].iter_mut().for_each(|v| *v = nvy);
    x
}

/// Share of visitation mass beyond [`TURN_RADIUS`] whose bearing deviates from `heading` by more
/// than [`TURN_ANGLE_DEG`].
fn turning_share(svf: &[f64], g: Grid, start: (i64, i64), heading: f64) -> f64 {
    let (mut turn, mut total) = (0.0, 0.0);
    for (s, &m) in svf.iter().enumerate() {
        let (x, y) = g.cell(s);
        let (dx, dy) = ((x - start.0) as f64, (y - start.1) as f64);
        if dx.hypot(dy) < TURN_RADIUS {
            continue;
        }
        let mut dev = (dy.atan2(dx) - heading).to_degrees().abs() % 360.0;
        if dev > 180.0 {
            dev = 360.0 - dev;
        }
        total += m;
        if dev > TURN_ANGLE_DEG {
            turn += m;
        }
    }
    if total > 0.0 {
        turn / total
    } else {
        0.0
    }
}

/// Figure 1 as a number.
#[derive(Clone, Debug, Serialize)]
pub struct SpeedEffect {
    /// Junction samples used.
    pub samples: usize,
    /// Turning share at `SPEEDS[0]`.
    pub slow: MeanCi,
    /// Turning share at `SPEEDS[1]`.
    pub fast: MeanCi,
    /// Paired difference slow − fast.
    pub difference: MeanCi,
    /// Whether the paper's claim (slow > fast) holds with the interval above zero.
    pub claim_holds: bool,
}

fn speed_pair(ours: &Method, sample: &Sample, norm: &Normalisation, cfg: &RunConfig) -> Result<(Vec<Vec<f64>>, f64)> {
    let (input, _) = input_channels(sample, norm, &cfg.features)?;
    let hw = input.shape()[1] * input.shape()[2];
    let heading = (input.data()[7 * hw] as f64).atan2(input.data()[6 * hw] as f64);
    let fut = &sample.future;
    let duration = match (fut.times.first(), fut.times.last()) {
        (Some(a), Some(b)) if b > a => b - a,
        _ => 6.0,
    };
    let svfs = SPEEDS
        .iter()
        .map(|&v| {
            let (_, p) = reward_policy(ours, &with_speed(&input, sample, v), cfg)?;
            svf::expected_svf(&p, fut.cells[0], (v * duration).round() as usize + 1)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((svfs, heading))
}

/// Figure 1 as a number over the given samples.
pub fn speed_effect(ours: &Method, samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<SpeedEffect> {
    let mut slow = Vec::new();
    let mut fast = Vec::new();
    for s in samples {
        let (svfs, heading) = speed_pair(ours, s, norm, cfg)?;
        slow.push(turning_share(&svfs[0], s.grid(), s.future.cells[0], heading));
        fast.push(turning_share(&svfs[1], s.grid(), s.future.cells[0], heading));
    }
    let diff: Vec<f64> = slow.iter().zip(&fast).map(|(a, b)| a - b).collect();
    let d = mean_ci(&diff);
    Ok(SpeedEffect {
        samples: samples.len(),
        slow: mean_ci(&slow),
        fast: mean_ci(&fast),
        claim_holds: d.mean - d.ci95 > 0.0,
        difference: d,
    })
}

/// Rows of Figure 1: RGB with paths, forecasts at the two [`SPEEDS`].
fn fig1(ours: &Method, samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        let g = s.grid();
        let (svfs, _) = speed_pair(ours, s, norm, cfg)?;
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, &s.future.cells)));
        for v in &svfs {
            panels.push(forecast_panel(v, g, &s.past.cells));
        }
    }
    Ok(Image::grid(&panels, 3, 6))
}

/// Figure 3: RGB with paths, then the ten network input channels.
fn fig3(samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        let g = s.grid();
        let (input, _) = input_channels(s, norm, &cfg.features)?;
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, &s.future.cells)));
        for c in 0..input.shape()[0] {
            let plane: Vec<f64> = input.data()[c * g.len()..(c + 1) * g.len()].iter().map(|&v| v as f64).collect();
            let mut img = heatmap(&plane, g.rows, g.cols, Scale::Auto);
            if c < 2 {
                draw_cells(&mut img, s.past.cells.iter().copied(), [255, 0, 0]);
                draw_cells(&mut img, s.future.cells.iter().copied(), [255, 255, 255]);
            }
            panels.push(panel(img));
        }
    }
    Ok(Image::grid(&panels, 11, 6))
}

/// Figure 6: RGB, then the eight stage-one maps with the largest spread.
fn fig6(ours: &Method, samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        let g = s.grid();
        let (input, _) = input_channels(s, norm, &cfg.features)?;
        let feats = stage_one(ours.network()?, &input)?;
        let maps: Vec<Vec<f64>> = feats.data().chunks(g.len()).map(|c| c.iter().map(|&v| v as f64).collect()).collect();
        let mut order: Vec<usize> = (0..maps.len()).collect();
        let spread = |m: &Vec<f64>| {
            let mean = m.iter().sum::<f64>() / m.len() as f64;
            m.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
        };
        order.sort_by(|&a, &b| spread(&maps[b]).total_cmp(&spread(&maps[a])));
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, &s.future.cells)));
        for &k in order.iter().take(8) {
            panels.push(map_panel(&maps[k], g, Scale::Auto));
        }
    }
    Ok(Image::grid(&panels, 9, 6))
}

/// Figure 7: RGB; reward and forecast with the environment; reward and forecast from
/// kinematics alone.
fn fig7(ours: &Method, samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        let g = s.grid();
        let fut = &s.future.cells;
        let (input, _) = input_channels(s, norm, &cfg.features)?;
        let mut kin = input.clone();
        kinematics_only(&mut kin);
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, &s.future.cells)));
        for x in [&input, &kin] {
            let (reward, p) = reward_policy(ours, x, cfg)?;
            panels.push(map_panel(&reward, g, Scale::Auto));
            panels.push(forecast_panel(&svf::expected_svf(&p, fut[0], fut.len())?, g, &s.past.cells));
        }
    }
    Ok(Image::grid(&panels, 5, 6))
}

/// Figure 4: for successive samples of one route, RGB, reward and forecast.
fn fig4(ours: &Method, samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        let g = s.grid();
        let (input, _) = input_channels(s, norm, &cfg.features)?;
        let (reward, p) = reward_policy(ours, &input, cfg)?;
        let fut = &s.future.cells;
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, fut)));
        panels.push(map_panel(&reward, g, Scale::Auto));
        panels.push(forecast_panel(&svf::expected_svf(&p, fut[0], fut.len())?, g, &s.past.cells));
    }
    Ok(Image::grid(&panels, 3, 6))
}

/// Figure 5: RGB, then each method's forecast.
fn fig5(methods: &[(String, Method)], samples: &[&Sample], norm: &Normalisation, cfg: &RunConfig) -> Result<Image> {
    let mut panels = Vec::new();
    for s in samples {
        panels.push(panel(sample_rgb(&s.feat, &s.past.cells, &s.future.cells)));
        for (_, m) in methods {
            panels.push(forecast_panel(&forecast(m, s, norm, cfg)?, s.grid(), &s.past.cells));
        }
    }
    Ok(Image::grid(&panels, methods.len() + 1, 6))
}

/// What `kinirl figures` wrote and measured.
#[derive(Clone, Debug, Serialize)]
pub struct FigureReport {
    /// Files written.
    pub files: Vec<String>,
    /// Figure 1 as a number, where computed.
    pub speed_effect: Option<SpeedEffect>,
    /// Panel order of each figure.
    pub panels: Vec<(String, String)>,
}

fn pick(items: &[Item], pred: impl Fn(&Item) -> bool, n: usize) -> Vec<&Sample> {
    let chosen: Vec<&Item> = items.iter().filter(|i| pred(i)).collect();
    let step = (chosen.len() / n.max(1)).max(1);
    chosen.iter().step_by(step).take(n).map(|i| &i.sample).collect()
}

/// `kinirl figures`: the figures on an experiment's synthetic data with its trained methods
/// (under `out/synthetic/`, with the configuration of its `ours` run) and on the authors' two
/// examples with their weights (under `out/authors/`; `reference` defaults to the reference
/// folder when it is there, see [`crate::io::find_reference_dir`]), with `README.md` (the panels
/// of each figure) and `figures.json`. Returns Figure 1 as sentences.
pub fn write_figures(experiment: Option<&Path>, reference: Option<&Path>, out: &Path) -> Result<Vec<String>> {
    let reference = reference.map(Path::to_path_buf).or_else(crate::io::find_reference_dir);
    if experiment.is_none() && reference.is_none() {
        return Err(Error::invalid("figures", "give --experiment, --reference, or both"));
    }
    let mut lines = Vec::new();
    let mut summary = serde_json::Map::new();
    let mut legend = String::from("# Figures\n\nPanels of each row, left to right:\n\n");
    if let Some(path) = experiment {
        let (exp, name) = Experiment::read(path)?;
        let data = Dataset::load(&exp.dataset_dir(&name), PathPolicy::Error)?;
        let finished = runner::finished_methods(&exp, &name, path)?;
        let cfg = finished
            .iter()
            .find(|f| f.spec.kind == MethodKind::Ours)
            .map(|f| f.run.config.clone())
            .ok_or_else(|| Error::invalid("figures", "the experiment has no `ours` method"))?;
        let methods: Vec<(String, Method)> = finished.into_iter().map(|f| (f.spec.name, f.method)).collect();
        let report = synthetic(&out.join("synthetic"), &data, &methods, &cfg)?;
        legend.push_str("## synthetic/\n\n");
        for (f, p) in &report.panels {
            legend.push_str(&format!("- `{f}`: {p}\n"));
        }
        if let Some(e) = &report.speed_effect {
            lines.push(format!(
                "Figure 1 (synthetic, {} junction samples): turning share {:.3} ± {:.3} at {} m/s, {:.3} ± {:.3} at {} m/s; difference {:.3} ± {:.3} ({})",
                e.samples, e.slow.mean, e.slow.ci95, SPEEDS[0], e.fast.mean, e.fast.ci95, SPEEDS[1], e.difference.mean, e.difference.ci95,
                if e.claim_holds { "slow > fast: the paper's claim holds" } else { "the paper's claim is not supported" }
            ));
        }
        summary.insert("synthetic".into(), json(&report)?);
    }
    if let Some(r) = reference {
        let ex = r.join("upstream-example");
        let samples = ["demo_input.mat", "example_input_narrow_trail.mat"]
            .iter()
            .map(|f| Sample::read(&ex.join(f), PathPolicy::Error))
            .collect::<Result<Vec<_>>>()?;
        let norm = Normalisation::read(&ex.join("data_mean_std.mat"))?;
        let ours = Method::trained(load_weights(&ex.join("example_weights6.34.pth"), &NetworkConfig::default())?);
        let report = authors(&out.join("authors"), &samples, &norm, &ours, &RunConfig::default())?;
        legend.push_str("\n## authors/ (the authors' two examples, their weights)\n\n");
        for (f, p) in report.panels.iter().filter(|(f, _)| report.files.contains(f)) {
            legend.push_str(&format!("- `{f}`: {p}\n"));
        }
        if let Some(e) = &report.speed_effect {
            lines.push(format!(
                "Figure 1 (authors' model, their 2 samples): turning share {:.3} at {} m/s, {:.3} at {} m/s",
                e.slow.mean, SPEEDS[0], e.fast.mean, SPEEDS[1]
            ));
        }
        summary.insert("authors".into(), json(&report)?);
    }
    crate::io::write_atomic(&out.join("README.md"), legend.as_bytes())?;
    crate::io::write_json_atomic(&out.join("figures.json"), &summary)?;
    Ok(lines)
}

fn json(report: &FigureReport) -> Result<serde_json::Value> {
    serde_json::to_value(report).map_err(|e| Error::invalid("figure report", e.to_string()))
}

/// All figures on a synthetic dataset's test split. `methods` are shown in Figure 5; the first
/// `ours` among them (the two-stage IRL network) is used for Figures 1, 4, 6 and 7.
pub fn synthetic(out: &Path, data: &Dataset, methods: &[(String, Method)], cfg: &RunConfig) -> Result<FigureReport> {
    let ours = methods
        .iter()
        .map(|(_, m)| m)
        .find(|m| m.kind() == MethodKind::Ours)
        .ok_or_else(|| Error::invalid("figures", "the experiment has no `ours` method"))?;
    let test = data.split(Split::Test);
    if test.is_empty() {
        return Err(Error::invalid("figures", "the test split is empty"));
    }
    let norm = &data.norm;
    let junction = |i: &Item| i.info.situation == Some(Situation::Junction);
    let junctions: Vec<&Sample> = test.iter().filter(|i| junction(i)).map(|i| &i.sample).collect();
    let effect = speed_effect(ours, &junctions, norm, cfg)?;
    let mut files = Vec::new();
    let mut save = |name: &str, img: Image| -> Result<()> {
        img.save_png(&out.join(name))?;
        files.push(name.to_string());
        Ok(())
    };
    save("fig1_speed.png", fig1(ours, &pick(test, junction, 4), norm, cfg)?)?;
    let varied: Vec<&Sample> = [Situation::Trail, Situation::Junction, Situation::Clearing]
        .iter()
        .filter_map(|sit| pick(test, |i| i.info.situation == Some(*sit), 1).into_iter().next())
        .collect();
    save("fig3_inputs.png", fig3(&varied, norm, cfg)?)?;
    // The longest route of the test split, four moments along it.
    let route = data.manifest.as_ref().and_then(|m| {
        let mut by_route: std::collections::BTreeMap<(usize, usize), Vec<(f64, &str)>> = Default::default();
        for s in m.samples.iter().filter(|s| s.split == Split::Test) {
            by_route.entry((s.scene, s.route)).or_default().push((s.t0_unix, s.id.as_str()));
        }
        by_route.into_values().max_by_key(|v| v.len())
    });
    let timelapse: Vec<&Sample> = match route {
        Some(mut r) => {
            r.sort_by(|a, b| a.0.total_cmp(&b.0));
            let step = (r.len() / 4).max(1);
            r.iter()
                .step_by(step)
                .take(4)
                .filter_map(|(_, id)| test.iter().find(|i| i.info.id == *id).map(|i| &i.sample))
                .collect()
        }
        None => test.iter().take(4).map(|i| &i.sample).collect(),
    };
    save("fig4_timelapse.png", fig4(ours, &timelapse, norm, cfg)?)?;
    save("fig5_methods.png", fig5(methods, &varied, norm, cfg)?)?;
    save("fig6_features.png", fig6(ours, &varied, norm, cfg)?)?;
    save("fig7_kinematics.png", fig7(ours, &varied, norm, cfg)?)?;
    let names: Vec<&str> = methods.iter().map(|(n, _)| n.as_str()).collect();
    Ok(FigureReport { files, speed_effect: Some(effect), panels: panel_legend(&names) })
}

/// Figures 1, 3, 6 and 7 on the authors' real examples with their published weights.
pub fn authors(
    out: &Path,
    samples: &[Sample],
    norm: &Normalisation,
    ours: &Method,
    cfg: &RunConfig,
) -> Result<FigureReport> {
    let refs: Vec<&Sample> = samples.iter().collect();
    let mut files = Vec::new();
    for (name, img) in [
        ("fig1_speed.png", fig1(ours, &refs, norm, cfg)?),
        ("fig3_inputs.png", fig3(&refs, norm, cfg)?),
        ("fig6_features.png", fig6(ours, &refs, norm, cfg)?),
        ("fig7_kinematics.png", fig7(ours, &refs, norm, cfg)?),
    ] {
        img.save_png(&out.join(name))?;
        files.push(name.to_string());
    }
    Ok(FigureReport { files, speed_effect: Some(speed_effect(ours, &refs, norm, cfg)?), panels: panel_legend(&[]) })
}

fn panel_legend(methods: &[&str]) -> Vec<(String, String)> {
    let l = |a: &str, b: &str| (a.to_string(), b.to_string());
    vec![
        l(
            "fig1_speed.png",
            &format!(
                "RGB with past (red) and future (white) | forecast at {} m/s | forecast at {} m/s",
                SPEEDS[0], SPEEDS[1]
            ),
        ),
        l(
            "fig3_inputs.png",
            "RGB with paths | max height | height variance | red | green | blue | κ | vx | vy | x | y",
        ),
        l("fig4_timelapse.png", "one row per moment along a route: RGB with paths | reward | forecast"),
        l("fig5_methods.png", &format!("RGB with paths | {}", methods.join(" | "))),
        l("fig6_features.png", "RGB with paths | the eight stage-one maps with the largest spread"),
        l(
            "fig7_kinematics.png",
            "RGB with paths | reward | forecast (with environment) | reward | forecast (kinematics alone)",
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turning_share_separates_straight_and_turning_mass() {
        let g = Grid::square(21);
        let mut svf = vec![0.0; g.len()];
        // Heading +x (down the rows): mass straight ahead and mass off to the side.
        svf[g.index((20, 10))] = 3.0;
        svf[g.index((10, 20))] = 1.0;
        svf[g.index((11, 10))] = 100.0; // too close to count
        let share = turning_share(&svf, g, (10, 10), 0.0);
        assert!((share - 0.25).abs() < 1e-12, "{share}");
    }
}
