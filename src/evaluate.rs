//! Evaluation of forecasting methods on a split, as the paper's Table 1 (§4.2), and more.
//!
//! Per sample: the NLL of the demonstrated future path; the mean symmetric Hausdorff distance
//! between it and paths sampled from the method's policy (1000 by default); ADE/FDE of those
//! samples and their minimum over the first K (see [`crate::metrics`] for how they are
//! aligned). Every metric of a method comes from one prediction: for the EKF, the Hausdorff
//! distance (as in the paper), ADE and FDE are those of its mean path and the NLL that of the
//! grid policy of the same Gaussian; paths sampled from that policy are scored separately (the
//! "sampled policy" figures).
//! Beyond the paper and its peers: how well an IRL method's reward recovers the true cost
//! map of a synthetic sample ([`crate::recovery`]), and how calibrated every method's forecast
//! distribution is ([`crate::calibration`]).
//! Summaries give means with 95% intervals over samples, overall and broken down by
//! trajectory type and situation. Samples whose NLL is infinite (a zero-probability step) are
//! counted and reported, never averaged in.

use crate::baselines::ekf;
use crate::calibration::{self, Calibration, AT_80, LEVELS};
use crate::config::RunConfig;
use crate::data::dataset::{Dataset, Item};
use crate::data::features::Normalisation;
use crate::data::sample::Sample;
use crate::data::schema::Split;
use crate::error::Result;
use crate::method::{Method, MethodKind};
use crate::metrics::{self, mean_ci, MeanCi, Nll, SampledMetrics};
use crate::progress::Progress;
use crate::recovery::{self, Recovery};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One sample's scores.
#[derive(Clone, Debug, Serialize)]
pub struct SampleResult {
    /// Sample id.
    pub id: String,
    /// Its trajectory type.
    pub trajectory_type: String,
    /// Its situation, when known.
    pub situation: Option<String>,
    /// NLL of the future path.
    pub nll: Nll,
    /// The Hausdorff distance reported for this method (of [`SampleResult::reported`]).
    pub hausdorff: f64,
    /// Sampled-path metrics.
    pub sampled: SampledMetrics,
    /// The EKF's mean-path metrics.
    pub mean_path: Option<SampledMetrics>,
    /// Reward recovery against the true cost map (IRL methods on synthetic samples).
    pub recovery: Option<Recovery>,
    /// Calibration of the forecast's expected visitation over the future's horizon.
    pub calibration: Calibration,
    /// The learned reward map, kept for the split's first [`FIGURE_SAMPLES`] samples when they
    /// have a recovery score (for `reward_vs_cost.png`); not serialised.
    #[serde(skip)]
    pub reward: Option<Vec<f64>>,
}

impl SampleResult {
    /// The paths whose metrics are reported: the EKF's mean path, else the sampled paths.
    pub fn reported(&self) -> &SampledMetrics {
        self.mean_path.as_ref().unwrap_or(&self.sampled)
    }
}

/// Area of one grid cell, m² (the paper's 1 m cells).
const CELL_M2: f64 = 1.0;

/// Samples shown in `reward_vs_cost.png`.
pub const FIGURE_SAMPLES: usize = 4;

/// Samples forecast together (one network batch).
const BATCH: usize = 16;

/// Scores `method` on `items`; `seed` seeds the path sampler (one stream per sample).
pub fn evaluate(
    method: &Method,
    items: &[Item],
    norm: &Normalisation,
    cfg: &RunConfig,
    seed: u64,
) -> Result<Vec<SampleResult>> {
    let ev = &cfg.evaluate;
    let mut results = Vec::with_capacity(items.len());
    for (chunk_index, chunk) in items.chunks(BATCH).enumerate() {
        let samples: Vec<&Sample> = chunk.iter().map(|it| &it.sample).collect();
        let scored = method.forecast(&samples, norm, cfg, |j, forecast| {
            let item = &chunk[j];
            let future = &item.sample.future.cells;
            let source = item.sample.source.display().to_string();
            let index = chunk_index * BATCH + j;
            let mut rng = crate::rng::stream(seed, "evaluate-samples", index as u64);
            let nll = metrics::nll_seq(&forecast.policies, future, &source)?;
            let sampled = metrics::sampled_metrics(&forecast.policies, future, ev.samples, ev.k, &mut rng)?;
            let mean_path = forecast.mean_path.map(|p| metrics::score_paths(&[p], future, 1));
            let start = *future.first().ok_or_else(|| crate::error::Error::invalid(&source, "empty future path"))?;
            let svf = crate::mdp::svf::expected_svf_seq(&forecast.policies, start, future.len())?;
            let grid = item.sample.grid();
            let calibration = calibration::calibration(&svf, future, grid, CELL_M2, &source)?;
            let recovery = match (&forecast.reward, &item.sample.cost, &item.sample.cover) {
                (Some(reward), Some(cost), Some(cover)) => {
                    Some(recovery::reward_recovery(reward, cost, cover, &source)?)
                }
                _ => None,
            };
            Ok(SampleResult {
                id: item.info.id.clone(),
                trajectory_type: item.info.trajectory_type.name().to_string(),
                situation: item.info.situation.map(|s| s.name().to_string()),
                hausdorff: mean_path.map_or(sampled.hausdorff_mean, |m| m.hausdorff_mean),
                nll,
                sampled,
                mean_path,
                reward: forecast.reward.filter(|_| index < FIGURE_SAMPLES && recovery.is_some()),
                recovery,
                calibration,
            })
        })?;
        results.extend(scored);
    }
    Ok(results)
}

/// `kinirl evaluate`: scores each method (a spec of [`Method::from_spec`]) on a split of the
/// dataset in `data` and writes `table.md`, `samples.csv` (one line per method and sample),
/// `results.json`, the reliability plot `reliability.png` and, when the split has ground-truth
/// cost maps and a method has a reward map, `reward_vs_cost.png` (the learned rewards beside
/// the true cost for the split's first [`FIGURE_SAMPLES`] samples) into `out`. Returns the
/// table.
pub fn evaluate_split(
    data: &Path,
    split: Split,
    specs: &[String],
    out: &Path,
    cfg: &RunConfig,
    seed: u64,
) -> Result<String> {
    let ds = Dataset::load(data, crate::data::sample::PathPolicy::Error)?;
    let items = ds.split(split);
    let mut reports = Vec::new();
    let mut fits = BTreeMap::new();
    let mut csv = format!(
        "method,id,trajectory_type,situation,nll,zero_probability_steps,hausdorff,ade,fde,min_ade,min_fde,\
         sampled_hausdorff,sampled_ade,sampled_fde,reward_spearman,reward_auc,{},final_log_lik\n",
        LEVELS
            .iter()
            .map(|p| format!("coverage_{0},final_inside_{0},area_m2_{0}", (p * 100.0).round()))
            .collect::<Vec<_>>()
            .join(",")
    );
    let mut curves = Vec::new();
    let shown = &items[..items.len().min(FIGURE_SAMPLES)];
    let (mut figure_methods, mut figure_rewards) = (Vec::new(), vec![Vec::new(); shown.len()]);
    let mut progress = Progress::new("evaluate", specs.len() as u64);
    for spec in specs {
        let (name, mut method) = Method::from_spec(spec)?;
        if method.kind() == MethodKind::Ekf {
            let val: Vec<&Sample> = ds.split(Split::Val).iter().map(|i| &i.sample).collect();
            let (settings, fit) = ekf::settings(&val, &cfg.evaluate.ekf)?;
            method = Method::ekf(settings);
            fits.insert(name.clone(), fit);
        }
        let mut results = evaluate(&method, items, &ds.norm, cfg, seed)?;
        for r in &results {
            let (rep, s) = (r.reported(), &r.sampled);
            let c = &r.calibration;
            let levels: Vec<String> = (0..LEVELS.len())
                .map(|i| format!("{},{},{}", c.coverage[i], u8::from(c.final_inside[i]), c.area_m2[i]))
                .collect();
            let (rho, auc) =
                r.recovery.map_or((String::new(), String::new()), |x| (x.spearman.to_string(), x.auc.to_string()));
            csv.push_str(&format!(
                "{name},{},{},{},{},{},{},{},{},{},{},{},{},{},{rho},{auc},{},{}\n",
                r.id,
                r.trajectory_type,
                r.situation.clone().unwrap_or_default(),
                r.nll.value,
                r.nll.zero_probability_steps,
                r.hausdorff,
                rep.ade,
                rep.fde,
                rep.min_ade_k,
                rep.min_fde_k,
                s.hausdorff_mean,
                s.ade,
                s.fde,
                levels.join(","),
                c.final_log_lik
            ));
        }
        let rewards = results.iter_mut().take(FIGURE_SAMPLES).map(|r| r.reward.take());
        if let Some(rewards) = rewards.collect::<Option<Vec<_>>>().filter(|r| !r.is_empty()) {
            figure_methods.push(name.clone());
            figure_rewards.iter_mut().zip(rewards).for_each(|(all, r)| all.push(r));
        }
        reports.push(MethodReport::new(&name, &results));
        curves.push((
            name.clone(),
            reports.last().map_or(Vec::new(), |r| r.overall.coverage.iter().map(|m| m.mean).collect()),
        ));
        progress.inc(1, &name);
    }
    progress.finish();
    let table = markdown(&reports, &format!("{} split of {}", split.name(), data.display()));
    crate::io::write_atomic(&out.join("table.md"), table.as_bytes())?;
    crate::io::write_atomic(&out.join("samples.csv"), csv.as_bytes())?;
    calibration::reliability_figure(&curves).save_png(&out.join("reliability.png"))?;
    if !figure_methods.is_empty() {
        let samples: Vec<recovery::FigureSample> = shown
            .iter()
            .zip(figure_rewards)
            .filter_map(|(it, rewards)| {
                let s = &it.sample;
                Some(recovery::FigureSample {
                    source: s.source.display().to_string(),
                    cost: s.cost.as_deref()?,
                    cover: s.cover.as_deref()?,
                    rewards,
                })
            })
            .collect();
        let grid = shown[0].sample.grid();
        recovery::recovery_figure(&figure_methods, &samples, grid.rows, grid.cols)?
            .save_png(&out.join("reward_vs_cost.png"))?;
    }
    let json = serde_json::json!({
        "data": data.display().to_string(), "split": split, "methods": specs, "config": cfg,
        "code_version": crate::io::code_version(), "git_commit": crate::io::git_commit(), "reports": reports,
        "ekf_fit": fits,
    });
    crate::io::write_json_atomic(&out.join("results.json"), &json)?;
    Ok(table)
}

/// Means and intervals of one group of samples.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    /// Samples in the group.
    pub samples: usize,
    /// NLL over samples with a finite NLL.
    pub nll: MeanCi,
    /// Samples whose NLL is infinite (a zero-probability step).
    pub infinite_nll: usize,
    /// The reported Hausdorff distance.
    pub hausdorff: MeanCi,
    /// Mean ADE of the reported paths ([`SampleResult::reported`]).
    pub ade: MeanCi,
    /// Mean FDE of the reported paths.
    pub fde: MeanCi,
    /// Minimum ADE over K samples.
    pub min_ade: MeanCi,
    /// Minimum FDE over K samples.
    pub min_fde: MeanCi,
    /// The paths sampled from the method's policy, for a method whose reported paths are
    /// others (the EKF's mean path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampled_policy: Option<PathSummary>,
    /// Spearman's ρ between reward and −cost (IRL methods on synthetic samples; none else).
    #[serde(default)]
    pub reward_spearman: MeanCi,
    /// AUC of the reward for traversable vs obstacle cells.
    #[serde(default)]
    pub reward_auc: MeanCi,
    /// Per level of [`LEVELS`], the share of future points inside the forecast's p-region.
    #[serde(default)]
    pub coverage: Vec<MeanCi>,
    /// Per level, the share of samples whose final cell is inside it.
    #[serde(default)]
    pub final_coverage: Vec<MeanCi>,
    /// Per level, the region's area, m².
    #[serde(default)]
    pub area_m2: Vec<MeanCi>,
    /// Log-likelihood of the final cell under the normalised visitation (finite values).
    #[serde(default)]
    pub final_log_lik: MeanCi,
    /// Samples whose final cell the forecast gave no mass (left out of `final_log_lik`).
    #[serde(default)]
    pub final_zero_mass: usize,
}

/// Means and intervals of the path metrics of one group of samples.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PathSummary {
    /// Hausdorff distance.
    pub hausdorff: MeanCi,
    /// ADE.
    pub ade: MeanCi,
    /// FDE.
    pub fde: MeanCi,
}

impl Summary {
    /// Summarises sample results.
    pub fn of(results: &[&SampleResult]) -> Summary {
        let pick = |f: &dyn Fn(&SampleResult) -> f64| mean_ci(&results.iter().map(|r| f(r)).collect::<Vec<_>>());
        let finite: Vec<f64> = results.iter().map(|r| r.nll.value).filter(|v| v.is_finite()).collect();
        let sampled_policy = results.iter().any(|r| r.mean_path.is_some()).then(|| PathSummary {
            hausdorff: pick(&|r| r.sampled.hausdorff_mean),
            ade: pick(&|r| r.sampled.ade),
            fde: pick(&|r| r.sampled.fde),
        });
        let defined = |f: &dyn Fn(&SampleResult) -> Option<f64>| {
            mean_ci(&results.iter().filter_map(|r| f(r)).filter(|v| v.is_finite()).collect::<Vec<_>>())
        };
        let per_level = |f: &dyn Fn(&Calibration, usize) -> f64| {
            (0..LEVELS.len()).map(|i| pick(&|r| f(&r.calibration, i))).collect::<Vec<_>>()
        };
        let final_ll: Vec<f64> =
            results.iter().map(|r| r.calibration.final_log_lik).filter(|v| v.is_finite()).collect();
        Summary {
            samples: results.len(),
            nll: mean_ci(&finite),
            infinite_nll: results.len() - finite.len(),
            hausdorff: pick(&|r| r.hausdorff),
            ade: pick(&|r| r.reported().ade),
            fde: pick(&|r| r.reported().fde),
            min_ade: pick(&|r| r.reported().min_ade_k),
            min_fde: pick(&|r| r.reported().min_fde_k),
            sampled_policy,
            reward_spearman: defined(&|r| r.recovery.map(|x| x.spearman)),
            reward_auc: defined(&|r| r.recovery.map(|x| x.auc)),
            coverage: per_level(&|c, i| c.coverage[i]),
            final_coverage: per_level(&|c, i| f64::from(u8::from(c.final_inside[i]))),
            area_m2: per_level(&|c, i| c.area_m2[i]),
            final_log_lik: mean_ci(&final_ll),
            final_zero_mass: results.len() - final_ll.len(),
        }
    }
}

/// A method's summary overall and by group.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodReport {
    /// Method name.
    pub method: String,
    /// All samples.
    pub overall: Summary,
    /// By trajectory type.
    pub by_trajectory_type: BTreeMap<String, Summary>,
    /// By situation.
    pub by_situation: BTreeMap<String, Summary>,
}

impl MethodReport {
    /// Builds the report of one method's results.
    pub fn new(method: &str, results: &[SampleResult]) -> MethodReport {
        let all: Vec<&SampleResult> = results.iter().collect();
        let group = |key: &dyn Fn(&SampleResult) -> Option<String>| {
            let mut m: BTreeMap<String, Vec<&SampleResult>> = BTreeMap::new();
            for r in results {
                if let Some(k) = key(r) {
                    m.entry(k).or_default().push(r);
                }
            }
            m.into_iter().map(|(k, v)| (k, Summary::of(&v))).collect()
        };
        MethodReport {
            method: method.to_string(),
            overall: Summary::of(&all),
            by_trajectory_type: group(&|r| Some(r.trajectory_type.clone())),
            by_situation: group(&|r| r.situation.clone()),
        }
    }
}

/// The paper's Table 1 layout (methods × NLL and Hausdorff distance), then breakdowns.
pub fn markdown(reports: &[MethodReport], title: &str) -> String {
    let mut s = format!("## {title}\n\nMeans over test samples with 95% confidence intervals.\n\n");
    s.push_str(
        "| Method | NLL | Hausdorff distance | ADE | FDE | minADE@K | minFDE@K |\n|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        let o = &r.overall;
        let nll = o.nll.display_left_out(3, o.infinite_nll, "infinite");
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            r.method,
            nll,
            o.hausdorff.display(2),
            o.ade.display(2),
            o.fde.display(2),
            o.min_ade.display(2),
            o.min_fde.display(2)
        ));
        if let Some(p) = &o.sampled_policy {
            s.push_str(&format!(
                "| {}: {SAMPLED_POLICY} | | {} | {} | {} | | |\n",
                r.method,
                p.hausdorff.display(2),
                p.ade.display(2),
                p.fde.display(2)
            ));
        }
    }
    for (name, pick) in [
        (
            "trajectory type",
            (|r: &MethodReport| &r.by_trajectory_type) as fn(&MethodReport) -> &BTreeMap<String, Summary>,
        ),
        ("situation", |r: &MethodReport| &r.by_situation),
    ] {
        let keys: Vec<String> = reports
            .iter()
            .flat_map(|r| pick(r).keys().cloned())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        if keys.is_empty() {
            continue;
        }
        s.push_str(&format!("\n### NLL / Hausdorff by {name}\n\n| Method |"));
        for k in &keys {
            let n = reports.first().and_then(|r| pick(r).get(k)).map_or(0, |v| v.samples);
            s.push_str(&format!(" {k} (n={n}) |"));
        }
        s.push_str(&format!("\n|---|{}\n", "---|".repeat(keys.len())));
        for r in reports {
            s.push_str(&format!("| {} |", r.method));
            for k in &keys {
                match pick(r).get(k) {
                    Some(v) => s.push_str(&format!(" {} / {} |", v.nll.display(3), v.hausdorff.display(2))),
                    None => s.push_str(" — |"),
                }
            }
            s.push('\n');
        }
    }
    s.push_str(&scores_markdown(reports));
    s
}

/// The scores beyond the paper: reward recovery (IRL methods on synthetic samples; `N.A.`
/// elsewhere) and calibration, overall and the main ones by situation.
fn scores_markdown(reports: &[MethodReport]) -> String {
    let pct = |p: f64| format!("{:.0}%", p * 100.0);
    let levels = LEVELS.map(pct).join(" / ");
    let list = |v: &[MeanCi]| v.iter().map(|m| format!("{:.2}", m.mean)).collect::<Vec<_>>().join(" / ");
    let mut s = format!(
        "\n### Reward recovery and calibration\n\nρ: Spearman correlation of the reward with −cost over traversable \
         cells; AUC: the reward separating traversable cells from obstacles (see `recovery`). Coverage: the share \
         of the future's points (and of final cells) inside the smallest highest-density region holding p of the \
         forecast's expected visitation, at p = {levels}; calibrated means coverage ≈ p (see `calibration`).\n\n\
         | Method | ρ(reward, −cost) | AUC obstacles | coverage (points) | coverage (final cell) | area at 80%, m² | \
         final-cell log-likelihood |\n|---|---|---|---|---|---|---|\n"
    );
    for r in reports {
        let o = &r.overall;
        let ll = o.final_log_lik.display_left_out(2, o.final_zero_mass, "without mass");
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            r.method,
            o.reward_spearman.display_or_na(3),
            o.reward_auc.display_or_na(3),
            list(&o.coverage),
            list(&o.final_coverage),
            o.area_m2.get(AT_80).map_or("—".into(), |m| m.display(0)),
            ll
        ));
    }
    let keys: std::collections::BTreeSet<&String> = reports.iter().flat_map(|r| r.by_situation.keys()).collect();
    if !keys.is_empty() {
        s.push_str("\n### ρ / coverage of the future's points at 80% by situation\n\n| Method |");
        for k in &keys {
            s.push_str(&format!(" {k} |"));
        }
        s.push_str(&format!("\n|---|{}\n", "---|".repeat(keys.len())));
        for r in reports {
            s.push_str(&format!("| {} |", r.method));
            for k in &keys {
                match r.by_situation.get(*k) {
                    Some(v) => s.push_str(&format!(
                        " {} / {} |",
                        v.reward_spearman.display_or_na(2),
                        v.coverage.get(AT_80).map_or("—".into(), |m| m.display(2))
                    )),
                    None => s.push_str(" — |"),
                }
            }
            s.push('\n');
        }
    }
    s
}

/// The label of the figures of paths sampled from a method's policy when its reported paths
/// are others (the EKF's mean path).
pub const SAMPLED_POLICY: &str = "paths sampled from its policy";

/// Uniform-policy NLL of a path with `n` points, `log 4 · (n − 1) / n` (the paper's Random row).
pub fn uniform_nll(n: usize) -> f64 {
    4f64.ln() * (n as f64 - 1.0) / n as f64
}
