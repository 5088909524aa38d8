//! Fidelity to the authors' published model on their real example (issues 2 and 3): from the
//! raw `demo_input.mat`, `data_mean_std.mat` and `example_weights6.34.pth`, kinirl must
//! reproduce `golden/demo_input.json`, which was computed independently in float64 numpy from
//! the upstream code's semantics (see the reference README for its provenance).

mod common;

use kinirl::autograd::WinogradTile;
use kinirl::data::features::{input_channels, FeatureConfig, Normalisation};
use kinirl::data::sample::{PathPolicy, Sample};
use kinirl::mdp::Grid;

// Tolerances: about 10× the errors achieved (measured on this code; the golden file is float64
// numpy, kinirl computes the network in float32 and the MDP in float64), so that a regression
// of an order of magnitude fails. Achieved: κ 4.1e-8; input channels 2.6e-7 (channel 5, the
// κ map, 6.9e-8); reward 3.6e-7 (6.5e-7 with Winograd F(4×4, 3×3)); value 8.8e-7; visitation 1.15e-6; NLL 7.8e-8.
/// κ (absolute).
const KAPPA_TOL: f64 = 5e-7;
/// Every input channel (max abs).
const CHANNEL_TOL: f64 = 3e-6;
/// The network's reward (max abs).
const REWARD_TOL: f64 = 4e-6;
/// Value and both visitation maps (max abs).
const MDP_TOL: f64 = 1e-5;
/// NLL of the future path.
const NLL_TOL: f64 = 1e-6;

#[test]
fn input_channels_match_the_golden_file() {
    let Some(dir) = common::reference_dir("input_channels_match_the_golden_file") else { return };
    let golden = common::golden(&dir);
    let ex = dir.join("upstream-example");
    let sample = Sample::read(&ex.join("demo_input.mat"), PathPolicy::Error).unwrap();
    let norm = Normalisation::read(&ex.join("data_mean_std.mat")).unwrap();
    let (input, kin) = input_channels(&sample, &norm, &FeatureConfig::default()).unwrap();
    let want = common::flat(&golden["input_channels"]);
    let got: Vec<f64> = input.data().iter().map(|&v| v as f64).collect();
    let hw = 6400;
    let kappa_golden = golden["kinematics"]["kappa"].as_f64().unwrap();
    eprintln!("kappa: kinirl {} golden {kappa_golden}", kin.kappa);
    assert!((kin.kappa - kappa_golden).abs() <= KAPPA_TOL, "κ {} vs {kappa_golden}", kin.kappa);
    for c in 0..10 {
        let err = common::max_abs_diff(&got[c * hw..(c + 1) * hw], &want[c * hw..(c + 1) * hw]);
        eprintln!("channel {c}: max abs error {err:.3e}");
        assert!(err <= CHANNEL_TOL, "channel {c}: {err}");
    }
}

/// The golden file's MDP settings: γ = 0.9, synchronous sweeps to 1e-6, β = 20, authors' backup.
fn golden_vi() -> kinirl::mdp::ValueIterationConfig {
    kinirl::mdp::ValueIterationConfig {
        discount: 0.9,
        tolerance: 1e-6,
        max_iterations: 10_000,
        sweep: kinirl::mdp::Sweep::Synchronous,
        backup: kinirl::mdp::Backup::Authors,
    }
}

#[test]
fn value_policy_svf_nll_and_hausdorff_match_the_golden_file_from_its_reward() {
    use kinirl::mdp::{svf, value_iteration, Policy};
    let Some(dir) = common::reference_dir("value_policy_svf_nll_and_hausdorff_match") else { return };
    let golden = common::golden(&dir);
    let sample = Sample::read(&dir.join("upstream-example/demo_input.mat"), PathPolicy::Error).unwrap();
    let g = sample.grid();
    assert_eq!(g, Grid::square(80));
    let reward = common::flat(&golden["reward"]);
    let v = value_iteration(g, &reward, &golden_vi(), 20.0).unwrap();
    assert!(v.converged);
    let verr = common::max_abs_diff(&v.value, &common::flat(&golden["value"]));
    let policy = Policy::from_values(g, &reward, &v.value, 0.9, kinirl::mdp::Backup::Authors, 20.0).unwrap();
    let fut = &sample.future.cells;
    let svf_future = svf::expected_svf(&policy, fut[0], fut.len()).unwrap();
    let serr = common::max_abs_diff(&svf_future, &common::flat(&golden["svf_future"]));
    let svf_past = svf::expected_svf(&policy, (40, 40), sample.past.cells.len()).unwrap();
    let perr = common::max_abs_diff(&svf_past, &common::flat(&golden["svf_center_past_len"]));
    let nll = kinirl::metrics::nll(&policy, fut, "demo_input.mat").unwrap();
    let nll_golden = golden["nll_future"].as_f64().unwrap();
    let uniform = kinirl::metrics::nll(&Policy::uniform(g), fut, "demo_input.mat").unwrap();
    let mut rng = kinirl::rng::stream(0, "fidelity-hausdorff", 0);
    let h = kinirl::metrics::sampled_metrics(std::slice::from_ref(&policy), fut, 1000, 20, &mut rng).unwrap();
    let h_golden = golden["hausdorff_mean_10000_samples"].as_f64().unwrap();
    eprintln!(
        "value err {verr:.3e} ({} sweeps), svf_future err {serr:.3e}, svf_center err {perr:.3e}, \
         nll {} vs {nll_golden}, uniform {} vs {}, hausdorff {} vs {h_golden}",
        v.iterations, nll.value, uniform.value, golden["nll_future_uniform_policy"], h.hausdorff_mean
    );
    assert!(verr <= MDP_TOL, "value {verr}");
    assert!(serr <= MDP_TOL, "svf_future {serr}");
    assert!(perr <= MDP_TOL, "svf_center_past_len {perr}");
    assert!((nll.value - nll_golden).abs() <= NLL_TOL, "nll {} vs {nll_golden}", nll.value);
    assert!((uniform.value - golden["nll_future_uniform_policy"].as_f64().unwrap()).abs() < 1e-9);
    assert!((h.hausdorff_mean - h_golden).abs() <= 0.1, "hausdorff {} vs {h_golden}", h.hausdorff_mean);
}

/// Issue 2's fidelity check: the imported authors' network applied to the golden
/// `input_channels` reproduces the golden `reward` (max abs error ≤ [`REWARD_TOL`]), and the whole
/// pipeline from the raw files reproduces the golden reward, value, SVF and NLL.
#[test]
fn authors_network_reproduces_the_golden_reward() {
    use kinirl::nn::checkpoint::load_weights;
    use kinirl::nn::NetworkConfig;
    let Some(dir) = common::reference_dir("authors_network_reproduces_the_golden_reward") else { return };
    let golden = common::golden(&dir);
    let input: Vec<f32> = common::flat(&golden["input_channels"]).iter().map(|&v| v as f32).collect();
    let input = kinirl::Tensor::from_vec(&[1, 10, 80, 80], input).unwrap();
    for (winograd, tol) in [(WinogradTile::F2x2, REWARD_TOL), (WinogradTile::F4x4, REWARD_TOL)] {
        let config = NetworkConfig { winograd, ..NetworkConfig::default() };
        let net = load_weights(&dir.join("upstream-example/example_weights6.34.pth"), &config).unwrap();
        let reward: Vec<f64> = net.predict(&input).unwrap().data().iter().map(|&v| v as f64).collect();
        let err = common::max_abs_diff(&reward, &common::flat(&golden["reward"]));
        eprintln!("reward from golden input, Winograd {winograd:?}: max abs error {err:.3e}");
        assert!(err <= tol, "reward error {err} with {winograd:?}");
    }
}

/// `kinirl predict` on the raw files (the authors' `demo_input.mat`, weights and normalisation,
/// and `extra` arguments) into a fresh directory: its standard output and `prediction.json`.
fn predict_demo(dir: &std::path::Path, extra: &[&str]) -> (String, serde_json::Value) {
    let ex = dir.join("upstream-example");
    let out = std::env::temp_dir().join(format!("kinirl-predict-{}-{}", std::process::id(), extra.len()));
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_kinirl"))
        .args(["predict", "--sample"])
        .arg(ex.join("demo_input.mat"))
        .arg("--weights")
        .arg(ex.join("example_weights6.34.pth"))
        .arg("--mean-std")
        .arg(ex.join("data_mean_std.mat"))
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in ["prediction.json", "reward.png", "value.png", "svf.png", "sample.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let json = serde_json::from_slice(&std::fs::read(out.join("prediction.json")).unwrap()).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    (String::from_utf8_lossy(&run.stdout).to_string(), json)
}

/// The NLL `kinirl predict` printed.
fn printed_nll(text: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix("NLL "))
        .and_then(|l| l.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap()
}

/// `kinirl predict` on the raw files prints the golden NLL, and the future path move by move.
#[test]
fn predict_prints_the_golden_nll() {
    let Some(dir) = common::reference_dir("predict_prints_the_golden_nll") else { return };
    let (text, json) = predict_demo(&dir, &[]);
    let golden = common::golden(&dir)["nll_future"].as_f64().unwrap();
    let printed = printed_nll(&text);
    assert!((printed - golden).abs() < 1e-6, "printed {printed}, golden {golden}");
    // Move by move: one per transition of the future path, each a distribution over the four
    // actions, whose −log π of the move taken add up to the NLL (a sum over the path's cells).
    let moves = json["moves"].as_array().unwrap();
    assert_eq!(moves.len() as u64, json["nll"]["transitions"].as_u64().unwrap());
    let mut sum = 0.0;
    for m in moves {
        let prob: Vec<f64> = m["prob"].as_array().unwrap().iter().map(|p| p.as_f64().unwrap()).collect();
        assert!((prob.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{m}");
        let taken = kinirl::mdp::ACTION_NAMES.iter().position(|a| m["action"] == *a).unwrap();
        let nll = m["nll"].as_f64().unwrap();
        assert!((nll + prob[taken].ln()).abs() < 1e-9, "{m}");
        sum += nll;
    }
    let points = json["nll"]["points"].as_f64().unwrap();
    assert!((sum / points - golden).abs() < 1e-6, "moves add up to {}, golden {golden}", sum / points);
    assert_eq!(text.lines().filter(|l| l.trim_start().starts_with(char::is_numeric)).count(), moves.len(), "{text}");
}

/// `kinirl predict --kinematics-alone` scores the sample as the transfer table's "kinematics
/// alone" row does (that row's value iteration stops at its looser evaluation tolerance).
#[test]
fn predict_from_kinematics_alone_agrees_with_the_transfer_reference() {
    let Some(dir) = common::reference_dir("predict_from_kinematics_alone") else { return };
    let (text, json) = predict_demo(&dir, &["--kinematics-alone"]);
    assert_eq!(json["config"]["kinematics_alone"], true);
    let cfg = kinirl::config::RunConfig::default();
    let t = kinirl::transfer::authors_reference(&dir.join("upstream-example"), &cfg, 0).unwrap();
    let demo = t.kinematics_only.iter().find(|s| s.sample == "demo_input").unwrap();
    let printed = printed_nll(&text);
    assert!((printed - demo.nll).abs() < 1e-3, "printed {printed}, transfer table {}", demo.nll);
    let full = common::golden(&dir)["nll_future"].as_f64().unwrap();
    assert!(printed - full > 0.03, "kinematics alone {printed} against every channel {full}");
}

/// Without the reference data a fidelity test says so loudly and passes outside CI, and fails
/// under `CI=true` (this test binary, rerun on one test with the folder pointed elsewhere).
#[test]
fn missing_reference_data_fails_under_ci_only() {
    let run = |ci: &str| {
        std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "input_channels_match_the_golden_file", "--nocapture"])
            .env("KINIRL_REFERENCE_DIR", std::env::temp_dir().join("kinirl-no-reference-here"))
            .env("CI", ci)
            .output()
            .unwrap()
    };
    let outside = run("false");
    let text = String::from_utf8_lossy(&outside.stderr);
    assert!(outside.status.success() && text.contains("REFERENCE DATA MISSING"), "{text}");
    let under_ci = run("true");
    let text = format!("{}{}", String::from_utf8_lossy(&under_ci.stdout), String::from_utf8_lossy(&under_ci.stderr));
    assert!(!under_ci.status.success() && text.contains("CI must provide it"), "{text}");
}
