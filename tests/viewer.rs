//! The viewer (issue 16) in a real browser: a traced run's `trace/index.html` and a prediction's
//! `prediction.html`, made by the command line, opened from `file://` in headless Chromium
//! with no network. Each page runs its self-test (`#selftest&x=…&y=…`: hover and pin a cell,
//! move the step slider, press ←, toggle the paths) and writes what it saw into the DOM, which
//! `--dump-dom` hands back; these tests compare it with the JSON files trace and predict wrote.
//!
//! Chromium is Debian's `chromium` (or `KINIRL_CHROMIUM`). Without it the browser tests fail
//! under CI (`CI=true`) and are skipped, loudly, elsewhere.

use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_kinirl");

/// The traced steps of the fixture run.
const STEPS: [u64; 2] = [1, 3];

fn kinirl(args: &[&str]) {
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(out.status.success(), "kinirl {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
}

/// A small dataset, a 3-step run traced at steps 1 and 3, and a prediction with its weights.
fn fixture() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("kinirl-viewer-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let s = |p: &Path| p.to_str().unwrap().to_string();
        let data = dir.join("data");
        kinirl(&["generate", "--out", &s(&data), "--samples", "60"]);
        let cfg = dir.join("run.json");
        std::fs::write(&cfg, r#"{"train": {"steps": 3, "batch_size": 2, "validate_every": 3}}"#).unwrap();
        let steps = STEPS.map(|s| s.to_string()).join(",");
        kinirl(&[
            "train",
            "--data",
            &s(&data),
            "--out",
            &s(&dir.join("run")),
            "--config",
            &s(&cfg),
            "--trace-steps",
            &steps,
        ]);
        let sample = first_file(&data.join("test"), "mat");
        let pcfg = dir.join("predict.json");
        std::fs::write(&pcfg, r#"{"samples": 100}"#).unwrap();
        kinirl(&[
            "predict",
            "--sample",
            &s(&sample),
            "--weights",
            &s(&dir.join("run/best.safetensors")),
            "--mean-std",
            &s(&data.join("data_mean_std.mat")),
            "--out",
            &s(&dir.join("prediction")),
            "--config",
            &s(&pcfg),
        ]);
        dir
    })
}

fn first_file(dir: &Path, ext: &str) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    files.sort();
    files.into_iter().next().unwrap_or_else(|| panic!("no .{ext} file in {}", dir.display()))
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Chromium, or `None` (after saying so) when it is missing outside CI.
fn chromium() -> Option<String> {
    let bin = std::env::var("KINIRL_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    if Command::new(&bin).arg("--version").output().is_ok_and(|o| o.status.success()) {
        return Some(bin);
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "`{bin}` is not installed, so the viewer was not tested in a browser: CI must install it (.ci/run)"
    );
    // Written to the process's stderr, past the test harness's capture, so that it is seen.
    let _ = writeln!(
        std::io::stderr(),
        "\n*** CHROMIUM MISSING: `{bin}` not found; the viewer's browser test checked NOTHING. \
         Install it (apt-get install -y chromium) or set KINIRL_CHROMIUM. ***\n"
    );
    None
}

/// Opens `page#selftest&x=…&y=…` headless and returns the self-test's JSON. Fails on any console
/// output of the page (Chromium logs console messages, uncaught errors included, to stderr).
fn selftest(browser: &str, page: &Path, cell: (i64, i64)) -> Value {
    let work = page.with_extension(format!("chromium-{}", cell.0 * 1000 + cell.1));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let url = format!(
        "file://{}{}&x={}&y={}",
        page.canonicalize().unwrap().display(),
        kinirl::viewer::SELFTEST,
        cell.0,
        cell.1
    );
    let (dom_path, log_path) = (work.join("dom.html"), work.join("stderr.txt"));
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", work.join("profile").display()))
        .args(["--dump-dom", &url])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&dom_path).unwrap())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(180) {
            child.kill().unwrap();
            panic!("chromium did not finish {url} in 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = std::fs::read_to_string(&log_path).unwrap();
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "the page wrote to the console:\n{}", console.join("\n"));
    let dom = std::fs::read_to_string(&dom_path).unwrap();
    let start =
        dom.find("<pre id=\"selftest-result\">").unwrap_or_else(|| panic!("no self-test result in the DOM of {url}"));
    let body = &dom[start + "<pre id=\"selftest-result\">".len()..];
    let text = &body[..body.find("</pre>").unwrap()];
    let text = text.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&amp;", "&");
    let result: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("self-test result {text}: {e}"));
    std::fs::remove_dir_all(&work).unwrap();
    assert_eq!(result["errors"], serde_json::json!([]), "JavaScript errors");
    assert_eq!(result["resources"], serde_json::json!([]), "the page loaded resources");
    result
}

/// The value a map's JSON holds at `(x, y)`: `map[x][y]`.
fn at(map: &Value, (x, y): (i64, i64)) -> f64 {
    map[x as usize][y as usize].as_f64().unwrap_or(f64::NAN)
}

/// Asserts the page shows `expected` for `name` (inlined as f32, shown to 5 significant digits).
fn assert_shows(snapshot: &Value, name: &str, expected: f64) {
    let text = snapshot["values"][name].as_str().unwrap_or_else(|| panic!("no readout for `{name}`: {snapshot}"));
    let shown: f64 = text.parse().unwrap_or_else(|_| panic!("`{name}` shows `{text}`"));
    assert!(
        (shown - expected).abs() <= 1e-4 * expected.abs() + 1e-30,
        "{name} at {} of {}: the page shows {text}, the JSON holds {expected}",
        snapshot["cell"],
        snapshot["label"]
    );
}

/// Every map of a traced step at `cell`, against the step's JSON files.
fn assert_shows_step(snapshot: &Value, step_dir: &Path, cell: (i64, i64)) {
    let mut checked = 0;
    for name in [
        "reward",
        "value",
        "expected_svf",
        "demo_svf",
        "svf_diff",
        "policy_right",
        "policy_up",
        "policy_left",
        "policy_down",
    ] {
        assert_shows(snapshot, name, at(&json(&step_dir.join(format!("{name}.json"))), cell));
        checked += 1;
    }
    for (file, prefix) in [("input_channels", "input"), ("stage_one_features", "feature")] {
        for (k, plane) in json(&step_dir.join(format!("{file}.json"))).as_array().unwrap().iter().enumerate() {
            assert_shows(snapshot, &format!("{prefix}_{k}"), at(plane, cell));
            checked += 1;
        }
    }
    assert_eq!(checked, 9 + 10 + 25, "every map of the step was compared");
}

#[test]
fn the_trace_viewer_shows_the_traced_values_and_follows_a_pinned_cell_across_steps() {
    let run = fixture().join("run");
    let page = run.join("trace/index.html");
    let step = |s: u64| run.join(format!("trace/step-{s:06}"));
    let Some(browser) = chromium() else { return };
    // A cell on the first step's demonstrated future, where the seed is not zero.
    let future = &json(&step(STEPS[0]).join("sample.json"))["future"];
    let cell = (future[1][0].as_i64().unwrap(), future[1][1].as_i64().unwrap());
    let r = selftest(&browser, &page, cell);
    assert_eq!((r["kind"].as_str(), r["frames"].as_u64(), r["maps"].as_u64()), (Some("trace"), Some(2), Some(44)));
    assert!(r["heat_colours"].as_u64().unwrap() > 20, "the main canvas is drawn: {}", r["heat_colours"]);
    assert_eq!(r["thumbnails_painted"], r["maps"], "every map's thumbnail is drawn");
    assert!(r["charts"].as_u64().unwrap() >= 6, "training curve and layer charts: {}", r["charts"]);
    assert_eq!(
        r["tape_rows"].as_u64(),
        Some(json(&step(STEPS[0]).join("tape.json")).as_array().unwrap().len() as u64 + 1)
    );
    // Hovering shows every map's value at the cell, and the four policy probabilities.
    let expected_cell = serde_json::json!([cell.0, cell.1]);
    assert_eq!((&r["hover"]["label"], &r["hover"]["cell"]), (&serde_json::json!("step 1"), &expected_cell));
    assert_shows_step(&r["hover"], &step(STEPS[0]), cell);
    assert_eq!(r["hover"]["policy"].as_str().unwrap().matches(" · ").count(), 3, "{}", r["hover"]["policy"]);
    assert!(at(&json(&step(STEPS[0]).join("demo_svf.json")), cell) > 0.0, "the cell is on the demonstration");
    // Clicking pins it; the slider moves to the last step and the pinned cell follows.
    assert!(r["pinned"]["cell_text"].as_str().unwrap().contains("pinned"), "{}", r["pinned"]);
    assert_eq!(
        (&r["after_slider"]["label"], &r["after_slider"]["cell"]),
        (&serde_json::json!("step 3"), &expected_cell)
    );
    assert_shows_step(&r["after_slider"], &step(STEPS[1]), cell);
    assert_ne!(
        r["after_slider"]["values"]["reward"], r["hover"]["values"]["reward"],
        "the slider changed the step shown"
    );
    // ← goes back a step.
    assert_eq!(r["after_key"]["label"], "step 1");
    assert!(
        r["overlay_pixels"].as_u64() > r["overlay_pixels_without_paths"].as_u64(),
        "paths and arrows are drawn and toggle off"
    );
}

#[test]
fn the_prediction_viewer_shows_the_predicted_maps_metrics_and_togglable_sampled_paths() {
    let dir = fixture().join("prediction");
    let Some(browser) = chromium() else { return };
    let p = json(&dir.join("prediction.json"));
    let cell = (40, 41);
    let r = selftest(&browser, &dir.join("prediction.html"), cell);
    assert_eq!((r["kind"].as_str(), r["frames"].as_u64(), r["maps"].as_u64()), (Some("prediction"), Some(1), Some(17)));
    assert!(r["heat_colours"].as_u64().unwrap() > 20, "the main canvas is drawn: {}", r["heat_colours"]);
    assert_eq!(r["thumbnails_painted"], r["maps"]);
    for (name, key) in [("reward", "reward"), ("value", "value"), ("expected_svf", "svf")] {
        assert_shows(&r["hover"], name, at(&p[key], cell));
    }
    let nll = p["nll"]["value"].as_f64().unwrap();
    let shown = r["info"]["NLL of the future"].as_str().unwrap().parse::<f64>().unwrap();
    assert!((shown - nll).abs() <= 1e-4 * nll, "NLL shown {shown}, predicted {nll}");
    let hausdorff = r["info"].as_object().unwrap().keys().find(|k| k.starts_with("Hausdorff, mean")).cloned();
    assert_eq!(hausdorff.as_deref(), Some("Hausdorff, mean of 100 sampled paths"));
    let toggles: Vec<&str> = r["path_toggles"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert_eq!(toggles, ["past", "future (true)", "sampled 1", "sampled 2", "sampled 3", "sampled 4", "sampled 5"]);
    assert!(
        r["overlay_pixels"].as_u64() > r["overlay_pixels_without_paths"].as_u64(),
        "paths are drawn and toggle off"
    );
}

#[test]
fn the_pages_are_self_contained_and_a_missing_trace_file_is_named() {
    let dir = fixture();
    for page in [dir.join("run/trace/index.html"), dir.join("prediction/prediction.html")] {
        let html = std::fs::read_to_string(&page).unwrap();
        assert!(html.contains("<script type=\"application/json\" id=\"viewer-data\">"), "{}", page.display());
        for fetch in ["<script src", "<link", "<img", "<iframe", "url(", "@import", "fetch(", "XMLHttpRequest"] {
            assert!(!html.contains(fetch), "{} would load `{fetch}`", page.display());
        }
        assert!(html.contains("Content-Security-Policy\" content=\"default-src 'none'"));
    }
    // A copy of the run without one step's tape: the error names the file.
    let copy = dir.join("run-missing-tape");
    let _ = std::fs::remove_dir_all(&copy);
    let step = copy.join("trace/step-000001");
    std::fs::create_dir_all(&step).unwrap();
    std::fs::copy(dir.join("run/train_log.jsonl"), copy.join("train_log.jsonl")).unwrap();
    for f in std::fs::read_dir(dir.join("run/trace/step-000001")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, step.join(f.file_name().unwrap())).unwrap();
    }
    kinirl::viewer::write_trace_viewer(&copy).unwrap();
    std::fs::remove_file(step.join("tape.json")).unwrap();
    let e = kinirl::viewer::write_trace_viewer(&copy).unwrap_err().to_string();
    assert!(e.contains("step-000001/tape.json"), "{e}");
    std::fs::write(step.join("tape.json"), "[{").unwrap();
    let e = kinirl::viewer::write_trace_viewer(&copy).unwrap_err().to_string();
    assert!(e.contains("tape.json") && e.contains("JSON"), "{e}");
}
