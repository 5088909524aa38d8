//! The trace viewer: reads what [`crate::trace`] wrote for every traced step of a run, and the
//! run's `train_log.jsonl`, into `trace/index.html`.

use super::{input_maps, policy_maps, write_page, Curve, Frame, MapLayer, Page, PathLayer, Scale, PAGE_CAP_BYTES};
use crate::error::{Error, Result};
use crate::mdp::{Cell, Grid, ACTION_NAMES};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Writes `RUN/trace/index.html` from `RUN/trace/step-*/` and `RUN/train_log.jsonl`.
///
/// Every file the page needs must be there (a missing or malformed one is an error naming
/// it); IRL steps (those with `mdp.json`) add value, policy and visitation maps.
pub fn write_trace_viewer(run: &Path) -> Result<()> {
    write_capped(run, PAGE_CAP_BYTES)
}

/// [`write_trace_viewer`] with a page of at most about `cap` bytes.
fn write_capped(run: &Path, cap: usize) -> Result<()> {
    let root = run.join("trace");
    let steps = traced_steps(&root)?;
    let curve = read_curve(&run.join("train_log.jsonl"))?;
    let (first, g) = read_frame(&steps[0].1, steps[0].0)?;
    let budget = cap.saturating_sub(super::TEMPLATE.len() + super::SCRIPT.len() + super::STYLE.len());
    // Frames of one run differ only in their paths and a few numbers: 5% covers that.
    let per_frame = super::data_json(&first)?.len() * 21 / 20;
    let shown = spread(steps.len(), (budget / per_frame).max(1));
    let mut page = Page::new("trace", format!("kinirl trace of {}", run.display()), g);
    page.traced_steps = steps.iter().map(|(s, _)| *s).collect();
    page.curve = Some(curve);
    if shown.len() < steps.len() {
        let msg = format!(
            "This trace has {} steps, about {:.1} MB inlined; the page is capped at {:.1} MB and shows {} \
             evenly spaced ones. Every step's data is in trace/step-NNNNNN/; trace fewer steps \
             (--trace-steps) to see them all here.",
            steps.len(),
            (steps.len() * per_frame) as f64 / 1e6,
            cap as f64 / 1e6,
            shown.len()
        );
        eprintln!("warning: {}: {msg}", root.join("index.html").display());
        page.notice = Some(msg);
    }
    page.frames.push(first);
    for &i in &shown[1..] {
        let (frame, gi) = read_frame(&steps[i].1, steps[i].0)?;
        if gi != g {
            return Err(Error::format(
                steps[i].1.join("reward.json"),
                "grid",
                format!("{gi:?}, but step {} has {g:?}", steps[0].0),
            ));
        }
        page.frames.push(frame);
    }
    write_page(&root.join("index.html"), &page)
}

/// `k` of `n` indices, evenly spaced, always with the first and the last.
fn spread(n: usize, k: usize) -> Vec<usize> {
    if k >= n {
        return (0..n).collect();
    }
    if k <= 1 {
        return vec![0];
    }
    (0..k).map(|i| i * (n - 1) / (k - 1)).collect()
}

/// The `step-NNNNNN` directories under `root`, by step.
fn traced_steps(root: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let mut steps = Vec::new();
    for entry in std::fs::read_dir(root).map_err(|e| Error::io(root, e))? {
        let entry = entry.map_err(|e| Error::io(root, e))?;
        let name = entry.file_name();
        if let Some(step) = name.to_str().and_then(|n| n.strip_prefix("step-")).and_then(|n| n.parse().ok()) {
            steps.push((step, entry.path()));
        }
    }
    steps.sort();
    if steps.is_empty() {
        return Err(Error::format(root, "trace", "no traced step (step-NNNNNN/) to show"));
    }
    Ok(steps)
}

fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    serde_json::from_slice(&crate::io::read(path)?).map_err(|e| Error::format(path, "JSON", e.to_string()))
}

/// A map as trace writes it, `[x][y]`, flattened; `null` (a non-finite value) becomes NaN.
type Rows = Vec<Vec<Option<f64>>>;

fn flatten(rows: Rows, g: Grid, path: &Path) -> Result<Vec<f64>> {
    if rows.len() != g.rows || rows.iter().any(|r| r.len() != g.cols) {
        return Err(Error::format(path, "map", format!("expected {} rows of {} values", g.rows, g.cols)));
    }
    Ok(rows.into_iter().flatten().map(|v| v.unwrap_or(f64::NAN)).collect())
}

fn read_map(dir: &Path, name: &str, g: Grid) -> Result<Vec<f64>> {
    let path = dir.join(format!("{name}.json"));
    flatten(read_json(&path)?, g, &path)
}

fn read_planes(dir: &Path, name: &str, g: Grid) -> Result<Vec<Vec<f64>>> {
    let path = dir.join(format!("{name}.json"));
    read_json::<Vec<Rows>>(&path)?.into_iter().map(|p| flatten(p, g, &path)).collect()
}

/// What the viewer takes from `sample.json`.
#[derive(Deserialize)]
struct SampleFile {
    source: String,
    kappa: Option<f64>,
    vx: Option<f64>,
    vy: Option<f64>,
    past: Vec<Cell>,
    future: Vec<Cell>,
}

/// One traced step, and its grid.
fn read_frame(dir: &Path, step: u64) -> Result<(Frame, Grid)> {
    let reward_path = dir.join("reward.json");
    let rows: Rows = read_json(&reward_path)?;
    let g = Grid { rows: rows.len(), cols: rows.first().map_or(0, Vec::len) };
    let reward = flatten(rows, g, &reward_path)?;
    let sample: SampleFile = read_json(&dir.join("sample.json"))?;
    let mut info: Vec<(String, serde_json::Value)> = vec![("first sample of the batch".into(), sample.source.into())];
    let mut maps = vec![MapLayer::new("reward", "reward r(s)", "MDP", Scale::Linear, &reward)];
    let mdp_path = dir.join("mdp.json");
    if mdp_path.is_file() {
        let mdp: serde_json::Value = read_json(&mdp_path)?;
        let map = |name: &str| read_map(dir, name, g);
        maps.push(MapLayer::new("value", "value V(s)", "MDP", Scale::Linear, &map("value")?));
        maps.push(MapLayer::new(
            "expected_svf",
            "expected visitation E[SVF]",
            "MDP",
            Scale::Log,
            &map("expected_svf")?,
        ));
        maps.push(MapLayer::new(
            "demo_svf",
            "demonstrated visitation SVF_demo",
            "MDP",
            Scale::Linear,
            &map("demo_svf")?,
        ));
        maps.push(MapLayer::new("svf_diff", "seed E[SVF] − SVF_demo", "MDP", Scale::Diverging, &map("svf_diff")?));
        let prob = ACTION_NAMES.iter().map(|a| map(&format!("policy_{a}"))).collect::<Result<Vec<_>>>()?;
        maps.extend(policy_maps(&prob));
        let vi = &mdp["value_iteration"];
        info.extend([
            ("NLL of the demonstration".into(), mdp["nll"]["value"].clone()),
            ("zero-probability steps".into(), mdp["nll"]["zero_probability_steps"].clone()),
            ("SVF gap Σ|E[SVF] − SVF_demo|".into(), mdp["svf_gap_l1"].clone()),
            ("E[SVF] mass".into(), mdp["expected_svf_mass"].clone()),
            ("SVF_demo mass".into(), mdp["demo_svf_mass"].clone()),
            ("value iteration sweeps".into(), vi["iterations"].clone()),
            ("value iteration residual".into(), vi["residual"].clone()),
            ("value iteration converged".into(), vi["converged"].clone()),
        ]);
    }
    info.extend([("κ".into(), sample.kappa.into()), ("vx".into(), sample.vx.into()), ("vy".into(), sample.vy.into())]);
    maps.extend(input_maps(&read_planes(dir, "input_channels", g)?));
    let features = read_planes(dir, "stage_one_features", g)?;
    maps.extend(features.iter().enumerate().map(|(k, f)| {
        MapLayer::new(format!("feature_{k}"), format!("feature {k}"), "stage-one features", Scale::Linear, f)
    }));
    let paths = vec![
        PathLayer { name: "past (demonstrated)".into(), kind: "past", cells: sample.past },
        PathLayer { name: "future (demonstrated)".into(), kind: "future", cells: sample.future },
    ];
    let frame = Frame {
        label: format!("step {step}"),
        step: Some(step),
        maps,
        paths,
        info,
        tape: Some(read_json(&dir.join("tape.json"))?),
        layers: Some(read_json(&dir.join("layers.json"))?),
    };
    Ok((frame, g))
}

/// One line of `train_log.jsonl`, as far as the curve needs it.
#[derive(Deserialize)]
struct LogLine {
    step: u64,
    nll: Option<f64>,
    val_nll: Option<f64>,
    grad_norm: Option<f64>,
}

fn read_curve(path: &Path) -> Result<Curve> {
    let text = String::from_utf8_lossy(&crate::io::read(path)?).into_owned();
    let mut curve = Curve::default();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let l: LogLine =
            serde_json::from_str(line).map_err(|e| Error::format(path, format!("line {}", i + 1), e.to_string()))?;
        curve.step.push(l.step);
        curve.nll.push(l.nll);
        curve.val_nll.push(l.val_nll);
        curve.grad_norm.push(l.grad_norm);
    }
    Ok(curve)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_keeps_the_ends_and_spaces_the_rest() {
        assert_eq!(spread(3, 5), vec![0, 1, 2]);
        assert_eq!(spread(10, 1), vec![0]);
        assert_eq!(spread(10, 2), vec![0, 9]);
        assert_eq!(spread(10, 4), vec![0, 3, 6, 9]);
        assert_eq!(spread(200, 30).len(), 30);
    }

    /// A 2 × 3 traced step without the IRL files, as behaviour cloning writes it.
    fn tiny_step(run: &Path, step: u64) {
        let dir = crate::trace::TraceConfig::dir(run, step);
        std::fs::create_dir_all(&dir).unwrap();
        let map = serde_json::json!([[0.0, 1.0, 2.0], [3.0, 4.0, step as f64]]);
        let write = |name: &str, v: serde_json::Value| std::fs::write(dir.join(name), v.to_string()).unwrap();
        write("reward.json", map.clone());
        write("input_channels.json", serde_json::json!(vec![map.clone(); 10]));
        write("stage_one_features.json", serde_json::json!(vec![map; 3]));
        let sample = serde_json::json!({
            "source": "s.mat", "kappa": 0.0, "vx": 0.1, "vy": 0.2, "past": [[0, 0]], "future": [[0, 1], [1, 1]],
        });
        write("sample.json", sample);
        write("tape.json", serde_json::json!([]));
        write("layers.json", serde_json::json!({"activations": {}, "parameters": []}));
    }

    fn page_data(run: &Path) -> serde_json::Value {
        let html = std::fs::read_to_string(run.join("trace/index.html")).unwrap();
        let start = html.find("id=\"viewer-data\">").unwrap() + "id=\"viewer-data\">".len();
        serde_json::from_str(&html[start..start + html[start..].find("</script>").unwrap()]).unwrap()
    }

    #[test]
    fn a_trace_over_the_cap_shows_evenly_spaced_steps_and_says_so() {
        let run = std::env::temp_dir().join(format!("kinirl-viewer-cap-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        for step in 1..=5 {
            tiny_step(&run, step);
        }
        let log: String = (1..=5).map(|s| format!("{{\"step\": {s}, \"nll\": 1.0, \"grad_norm\": 2.0}}\n")).collect();
        std::fs::write(run.join("train_log.jsonl"), log).unwrap();
        let (frame, g) = read_frame(&crate::trace::TraceConfig::dir(&run, 1), 1).unwrap();
        assert_eq!((g.rows, g.cols, frame.maps.len()), (2, 3, 1 + 10 + 3), "reward, inputs, features");
        let overhead = super::super::TEMPLATE.len() + super::super::SCRIPT.len() + super::super::STYLE.len();
        let per_frame = super::super::data_json(&frame).unwrap().len() * 21 / 20;
        write_capped(&run, overhead + 3 * per_frame).unwrap();
        let data = page_data(&run);
        let labels: Vec<&str> =
            data["frames"].as_array().unwrap().iter().map(|f| f["label"].as_str().unwrap()).collect();
        assert_eq!(labels, ["step 1", "step 3", "step 5"]);
        assert_eq!(data["traced_steps"], serde_json::json!([1, 2, 3, 4, 5]));
        let notice = data["notice"].as_str().unwrap();
        assert!(notice.contains("5 steps") && notice.contains("shows 3"), "{notice}");
        write_trace_viewer(&run).unwrap();
        let data = page_data(&run);
        assert_eq!((data["frames"].as_array().unwrap().len(), &data["notice"]), (5, &serde_json::Value::Null));
        assert_eq!(data["curve"]["grad_norm"], serde_json::json!([2.0, 2.0, 2.0, 2.0, 2.0]));
        std::fs::remove_dir_all(&run).unwrap();
    }

    #[test]
    fn a_map_of_the_wrong_shape_names_its_file() {
        let e = flatten(vec![vec![Some(1.0)]; 3], Grid { rows: 3, cols: 2 }, Path::new("t/value.json")).unwrap_err();
        assert!(e.to_string().contains("t/value.json") && e.to_string().contains("3 rows of 2"), "{e}");
        let ok = flatten(vec![vec![Some(1.0), None]], Grid { rows: 1, cols: 2 }, Path::new("m.json")).unwrap();
        assert!(ok[0] == 1.0 && ok[1].is_nan());
    }
}
