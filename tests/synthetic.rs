//! The synthetic benchmark through its public API: a small generated set must show the
//! phenomena the paper relies on, valid paths, realistic channel statistics, the authors' file
//! layout, and byte-identical output whatever the thread count.

mod common;

use kinirl::data::mat::MatFile;
use kinirl::data::schema::{Manifest, Situation, Split, TrajectoryType};
use kinirl::data::synthetic::stats::REAL_MEAN_STD;
use kinirl::data::synthetic::{dataset_stats, generate, write_preview, DatasetStats, GeneratorConfig};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A fresh directory under cargo's per-target scratch space.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("synthetic-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small(samples: usize, per_scene: usize) -> GeneratorConfig {
    GeneratorConfig { samples, samples_per_scene: per_scene, ..GeneratorConfig::default() }
}

/// One 300-sample set (12 scenes) shared by the tests that only read it.
fn shared() -> &'static (PathBuf, Manifest, DatasetStats) {
    static SET: OnceLock<(PathBuf, Manifest, DatasetStats)> = OnceLock::new();
    SET.get_or_init(|| {
        let dir = scratch("shared");
        let manifest = generate(&dir, &small(300, 25), 11, &|_, _| {}).expect("generate");
        let stats = dataset_stats(&dir).expect("dataset_stats");
        println!("{stats}");
        (dir, manifest, stats)
    })
}

#[test]
fn every_path_is_valid_against_the_stored_cover() {
    let (_, _, s) = shared();
    assert_eq!(s.paths.checked, 300);
    assert_eq!(s.paths.violations(), 0, "{:?}", s.paths.listed);
}

#[test]
fn slow_drivers_turn_at_junctions_and_fast_drivers_keep_straight() {
    let (_, _, s) = shared();
    let (slow, fast) = (s.junction_slow, s.junction_fast);
    assert!(slow.samples >= 10 && fast.samples >= 10, "too few junction samples: {slow:?} {fast:?}");
    assert!(slow.rate() >= 0.4, "P(turn | slow) = {}", slow.rate());
    assert!(fast.rate() <= 0.15, "P(turn | fast) = {}", fast.rate());
}

#[test]
fn trajectory_types_and_headings_are_imbalanced_and_clearings_are_common() {
    let (_, _, s) = shared();
    assert!(s.trajectory_fraction(TrajectoryType::Straight) >= 0.5);
    assert!(s.trajectory_fraction(TrajectoryType::LargeCurve) >= 0.05, "some large curves to balance");
    assert!(s.situation_fraction(Situation::Clearing) >= 0.15, "{:?}", s.situations);
    assert!(s.situation_fraction(Situation::Junction) >= 0.1, "{:?}", s.situations);
    assert_eq!(s.heading_histogram.iter().sum::<usize>(), 300);
    assert!(s.heading_max_min_ratio >= 2.5, "{:?}", s.heading_histogram);
    assert!(s.heading_kl_uniform >= 0.05, "{}", s.heading_kl_uniform);
    assert!(s.drivers.len() >= 6, "{:?}", s.drivers);
}

#[test]
fn channel_statistics_are_close_to_the_real_data() {
    let (_, _, s) = shared();
    for (c, real) in s.channels.iter().zip(REAL_MEAN_STD) {
        assert_eq!(c.name, real.0);
        // The stored normalisation is the train split's, recomputed from the files.
        assert!((c.stored.mean - c.train.mean).abs() <= 1e-4 * c.train.mean.abs().max(1.0), "{c:?}");
        assert!((c.stored.std - c.train.std).abs() <= 1e-4 * c.train.std.max(1.0), "{c:?}");
        assert!((c.train.mean / real.1 - 1.0).abs() < 0.2, "{} mean {} vs real {}", c.name, c.train.mean, real.1);
        assert!((c.train.std / real.2 - 1.0).abs() < 0.25, "{} std {} vs real {}", c.name, c.train.std, real.2);
    }
    // Bright, smooth trail against darker, rougher surroundings, as in the real demo crop.
    assert!(s.trail.variance.mean < 0.1 && s.off_trail.variance.mean > 0.5);
    for k in 0..3 {
        assert!(
            s.trail.rgb[k] > 170.0 && s.trail.rgb[k] > s.off_trail.rgb[k] + 50.0,
            "{:?} {:?}",
            s.trail,
            s.off_trail
        );
    }
    let obstacles: f64 =
        s.cover_fractions.iter().filter(|(n, _)| ["bush", "tree", "rock"].contains(&n.as_str())).map(|c| c.1).sum();
    assert!((0.05..0.5).contains(&obstacles), "{:?}", s.cover_fractions);
}

/// The share of a dataset's samples whose path runs to the map's border.
fn share_at_edge(dir: &Path) -> f64 {
    let ds = kinirl::data::dataset::Dataset::load(dir, kinirl::data::sample::PathPolicy::Error).unwrap();
    let items: Vec<_> = [Split::Train, Split::Val, Split::Test].iter().flat_map(|&s| ds.split(s)).collect();
    items.iter().filter(|i| i.sample.path_at_edge()).count() as f64 / items.len() as f64
}

#[test]
fn whole_paths_drops_the_samples_the_crop_cuts() {
    // Drivers 1.5 times the default speeds (up to 10 m/s): a 6 s future no longer fits.
    let mut config = small(300, 25);
    config.drivers.iter_mut().for_each(|d| d.speed_mps *= 1.5);
    let set = |whole_paths: bool, name: &str| {
        let mut config = config.clone();
        config.sampling.whole_paths = whole_paths;
        let dir = scratch(name);
        generate(&dir, &config, 11, &|_, _| {}).expect("generate");
        dir
    };
    let (cut_dir, whole_dir) = (set(false, "fast-cut-paths"), set(true, "fast-whole-paths"));
    let (cut, kept) = (share_at_edge(&cut_dir), share_at_edge(&whole_dir));
    // Cut paths end on the border; a whole path touches it only by chance.
    assert!(cut > 0.1 && kept < 0.06, "paths at the edge: {cut} with cut paths, {kept} with whole_paths");
    let fast = |d: &Path| dataset_stats(d).unwrap().speed.mean;
    assert!(fast(&whole_dir) < fast(&cut_dir), "the cut samples are the fast ones");
}

#[test]
fn splits_are_by_scene_and_the_manifest_describes_every_file() {
    let (dir, m, s) = shared();
    assert_eq!(s.scenes_in_two_splits, 0);
    assert!(s.scenes_per_split.iter().all(|&n| n >= 1), "{:?}", s.scenes_per_split);
    assert_eq!(s.scenes_per_split.iter().sum::<usize>(), 12);
    assert_eq!(m.seed, 11);
    assert_eq!(m.config, small(300, 25));
    assert_eq!(m.code_version, kinirl::io::code_version());
    let read = Manifest::read(dir).unwrap();
    assert_eq!(read.config, m.config);
    let ids = |m: &Manifest| m.samples.iter().map(|s| (s.id.clone(), s.file.clone(), s.split)).collect::<Vec<_>>();
    assert_eq!(ids(&read), ids(m));
    for info in &m.samples {
        let scene = &m.scenes[info.scene];
        assert_eq!(scene.split, info.split.name());
        assert!(info.file.starts_with(info.split.name()) && dir.join(&info.file).is_file());
        assert_eq!(info.junction.is_some(), info.situation == Situation::Junction);
        assert!(info.future_len <= 79 && info.future_len >= 10);
    }
    let train = m.samples.iter().filter(|i| i.split == Split::Train).count();
    assert_eq!(train, s.samples_per_split[0]);
}

#[test]
fn sample_files_follow_the_authors_layout() {
    let (dir, m, _) = shared();
    let info = &m.samples[0];
    let mat = MatFile::read(&dir.join(&info.file)).unwrap();
    let feat = mat.get_shaped("feat", &[5, 80, 80]).unwrap();
    assert!(matches!(feat.data, kinirl::data::mat::MatData::F32(_)));
    let past = mat.get_shaped("past_traj", &[info.past_len, 4]).unwrap();
    let future = mat.get_shaped("future_traj", &[info.future_len, 4]).unwrap();
    assert!(matches!(past.data, kinirl::data::mat::MatData::F64(_)));
    let (p, f) = (past.to_f64_vec(), future.to_f64_vec());
    assert_eq!(&f[..2], &[40.0, 40.0]);
    assert!(p.chunks(4).chain(f.chunks(4)).all(|r| r[3] == 0.0 && r[2] > 1.4e9));
    let span = f[(info.future_len - 1) * 4 + 2] - f[2];
    assert!(span > 0.5 && span <= 6.0, "future spans {span} s");
    let height = &feat.to_f32_vec()[..6400];
    assert!(height.iter().all(|&h| (250.0..500.0).contains(&h)), "absolute elevations");
    let cover = mat.get_shaped("cover", &[80, 80]).unwrap().to_f32_vec();
    let cost = mat.get_shaped("cost", &[80, 80]).unwrap().to_f32_vec();
    // Each cell costs its class's cost, or on a worn track across a clearing a cost between
    // its class's and the trail's.
    let trail = m.classes[0].cost as f32;
    for (c, k) in cover.iter().zip(&cost) {
        let class = &m.classes[*c as usize];
        let own = class.cost as f32;
        assert!(*k == own || (trail.min(own) <= *k && *k <= trail.max(own)), "cost {k} of a {} cell", class.name);
        assert_eq!(class.obstacle, *k >= 1000.0);
    }
    let norm = MatFile::read(&dir.join("data_mean_std.mat")).unwrap();
    for name in
        ["variance_mean", "variance_std", "red_mean", "red_std", "green_mean", "green_std", "blue_mean", "blue_std"]
    {
        norm.get_shaped(name, &[1, 1]).unwrap();
    }
}

#[test]
fn samples_have_the_same_variables_as_the_real_demo() {
    let Some(reference) = kinirl::io::reference_dir("samples_have_the_same_variables_as_the_real_demo") else { return };
    let real = MatFile::read(&reference.join("upstream-example/demo_input.mat")).unwrap();
    let (dir, m, _) = shared();
    let ours = MatFile::read(&dir.join(&m.samples[0].file)).unwrap();
    for name in ["feat", "past_traj", "future_traj"] {
        let (r, o) = (real.get(name).unwrap(), ours.get(name).unwrap());
        assert_eq!(std::mem::discriminant(&r.data), std::mem::discriminant(&o.data), "{name}");
        assert_eq!(r.dims.len(), o.dims.len());
        assert_eq!(r.dims[r.dims.len() - 1], o.dims[o.dims.len() - 1], "{name}");
    }
    let f = real.get("future_traj").unwrap().to_f64_vec();
    assert_eq!(&f[..2], &ours.get("future_traj").unwrap().to_f64_vec()[..2]);
    let real_norm = MatFile::read(&reference.join("upstream-example/data_mean_std.mat")).unwrap();
    let ours_norm = MatFile::read(&dir.join("data_mean_std.mat")).unwrap();
    for v in &real_norm.vars {
        let o = ours_norm.get(&v.name).unwrap();
        assert_eq!(
            (&o.dims, std::mem::discriminant(&o.data)),
            (&v.dims, std::mem::discriminant(&v.data)),
            "{}",
            v.name
        );
    }
    // Our stand-in for the real normalisation is what the real file says.
    for (name, mean, std) in REAL_MEAN_STD {
        let get = |s: &str| f64::from(real_norm.get(&format!("{name}_{s}")).unwrap().to_f32_vec()[0]);
        assert!((get("mean") - mean).abs() < 1e-4 && (get("std") - std).abs() < 1e-4, "{name}");
    }
}

fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn output_is_byte_identical_across_thread_counts_and_seeds_differ() {
    let config = small(40, 10);
    let run = |threads: usize, seed: u64, name: &str| {
        let dir = scratch(name);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| generate(&dir, &config, seed, &|_, _| {})).unwrap();
        let f = files(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        f
    };
    let one = run(1, 5, "threads-1");
    let two = run(2, 5, "threads-2");
    assert_eq!(one.len(), 40 + 2);
    assert!(one == two, "the bytes depend on the thread count");
    let other = run(2, 6, "seed-6");
    let differing = one.iter().zip(&other).filter(|(a, b)| a != b).count();
    assert!(differing >= 40, "only {differing} files differ with another seed");
}

#[test]
fn generation_refuses_a_non_empty_directory_and_bad_configs() {
    let dir = scratch("refuse");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("keep.txt"), b"mine").unwrap();
    let e = generate(&dir, &small(30, 10), 0, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("not empty"), "{e}");
    assert_eq!(std::fs::read(dir.join("keep.txt")).unwrap(), b"mine");
    let mut bad = small(30, 10);
    bad.sampling.min_future_cells = 100;
    assert!(generate(&scratch("bad"), &bad, 0, &|_, _| {}).is_err());
    let mut bad = small(30, 10);
    bad.driving.junction_turn_speed_mps = Some(0.0);
    let e = generate(&scratch("bad-turn-speed"), &bad, 0, &|_, _| {}).unwrap_err().to_string();
    assert!(e.contains("junction_turn_speed_mps"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn preview_draws_scenes_and_sample_crops() {
    let dir = scratch("preview");
    let mut config = small(30, 10);
    config.preview.scenes = 1;
    config.preview.samples = 4;
    let calls = std::cell::Cell::new(0);
    generate(&dir, &config, 2, &|done, total| {
        assert!(done <= total && total == 30);
        calls.set(calls.get() + 1);
    })
    .unwrap();
    assert!(calls.get() >= 1);
    let written = write_preview(&dir).unwrap();
    let names: Vec<String> = written.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["scene_0000.png", "samples.png"]);
    for p in &written {
        assert_eq!(&std::fs::read(p).unwrap()[1..4], b"PNG");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
#[ignore = "generates the default set (3000 samples, ~540 MB); run with --ignored --nocapture to time it"]
fn default_set_generation_time_and_stats() {
    let dir = scratch("default");
    let start = std::time::Instant::now();
    generate(&dir, &GeneratorConfig::default(), 0, &|_, _| {}).unwrap();
    let elapsed = start.elapsed();
    let stats = dataset_stats(&dir).unwrap();
    println!("generated {} samples in {elapsed:?} on {} threads", stats.samples, rayon::current_num_threads());
    println!("{stats}");
    assert!(elapsed.as_secs() < 120, "slower than the 2-minute floor");
    assert_eq!(stats.paths.violations(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn realism_groups_partition_the_samples_and_agree_with_them() {
    let Some(reference) = common::reference_dir("realism of the synthetic set") else { return };
    let (dir, _, _) = shared();
    let ds = kinirl::data::dataset::Dataset::load(dir, kinirl::data::sample::PathPolicy::Error).unwrap();
    let weights = reference.join("upstream-example/example_weights6.34.pth");
    let net = kinirl::nn::checkpoint::load_weights(&weights, &kinirl::nn::NetworkConfig::default()).unwrap();
    let items = ds.split(Split::Test);
    let cfg = kinirl::config::RunConfig::default();
    let bands = kinirl::data::synthetic::config::StatsConfig::default();
    let r = kinirl::realism::realism(&kinirl::method::Method::trained(net), items, &ds.norm, &cfg, &bands).unwrap();
    println!("{r}");
    assert_eq!((r.samples, r.per_sample.len()), (items.len(), items.len()));
    // The authors' model forecasts our paths far better than a uniform policy.
    assert!(r.full.mean < r.uniform_nll.mean - 0.2, "{r}");
    let diffs: std::collections::HashMap<&str, f64> =
        r.per_sample.iter().map(|s| (s.id.as_str(), s.kinematics_alone() - s.full)).collect();
    for (by, groups) in [
        ("situation", &r.by_situation),
        ("trajectory type", &r.by_trajectory_type),
        ("speed", &r.by_speed),
        ("edge", &r.by_edge),
    ] {
        assert_eq!(
            groups.iter().map(|g| g.samples).sum::<usize>(),
            items.len(),
            "{by}: the groups cover every sample once"
        );
        // Each group's paired difference is the mean over its own samples.
        for g in groups.iter() {
            let members: Vec<f64> = items
                .iter()
                .filter(|i| match by {
                    "situation" => i.info.situation.map(|s| s.name()) == Some(g.name.as_str()),
                    "trajectory type" => i.info.trajectory_type.name() == g.name,
                    "edge" => i.sample.path_at_edge() == (g.name == "path at its edge"),
                    _ => {
                        let v = i.info.speed_mps.unwrap();
                        let band = if v <= 3.5 {
                            "v ≤ 3.5 m/s"
                        } else if v < 5.5 {
                            "3.5 < v < 5.5 m/s"
                        } else {
                            "v ≥ 5.5 m/s"
                        };
                        band == g.name
                    }
                })
                .map(|i| diffs[i.info.id.as_str()])
                .collect();
            assert_eq!(members.len(), g.samples, "{by} {}", g.name);
            let mean = members.iter().sum::<f64>() / members.len() as f64;
            assert!((mean - g.minus_full.mean).abs() < 1e-9, "{by} {}: {mean} vs {}", g.name, g.minus_full.mean);
        }
    }
    // The move groups hold every demonstrated move once, and their gains add up to the
    // per-sample NLL differences (NLL = −Σ log π / points).
    let moves: usize = items.iter().map(|i| i.sample.future.cells.len() - 1).sum();
    assert_eq!(r.by_border.iter().map(|m| m.moves).sum::<usize>(), moves);
    // A band without moves is left out rather than reported with a NaN mean.
    assert!(r.by_border.iter().all(|m| m.moves > 0 && m.gain.mean.is_finite()), "{:?}", r.by_border);
    let total: f64 = r.by_border.iter().map(|m| m.gain.mean * m.moves as f64).sum();
    let expected: f64 = items.iter().map(|i| diffs[i.info.id.as_str()] * i.sample.future.cells.len() as f64).sum();
    assert!((total - expected).abs() < 1e-6 * expected.abs().max(1.0), "{total} vs {expected}");
    let bands: Vec<&str> = r.by_speed.iter().map(|g| g.name.as_str()).collect();
    assert!(bands.windows(2).all(|w| w[0] != "v ≥ 5.5 m/s" && w[1] != "v ≤ 3.5 m/s"), "slow to fast: {bands:?}");
}

/// `kinirl realism --samples` on the authors' real samples with their model and their own
/// normalisation gives, sample by sample, the NLLs the transfer table's reference rows print.
#[test]
fn realism_of_real_samples_agrees_with_the_transfer_reference() {
    let Some(reference) = common::reference_dir("realism of the real samples") else { return };
    let dir = reference.join("upstream-example");
    let r = kinirl::realism::realism_of_samples(&dir, &dir.join("data_mean_std.mat"), None).unwrap();
    let cfg = kinirl::config::RunConfig::default();
    let t = kinirl::transfer::authors_reference(&dir, &cfg, 0).unwrap();
    assert_eq!(r.per_sample.len(), 2);
    // Each variant's per-sample NLLs are the ones its mean is taken over.
    for (v, variant) in r.variants.iter().enumerate() {
        let mean = r.per_sample.iter().map(|s| s.variants[v]).sum::<f64>() / 2.0;
        assert!((mean - variant.nll.mean).abs() < 1e-12, "{}: {mean} against {}", variant.name, variant.nll.mean);
    }
    let blue = r.variants.iter().position(|v| v.name.contains("blue")).expect("a blue swap");
    for (s, (with, without)) in r.per_sample.iter().zip(t.with_environment.iter().zip(&t.kinematics_only)) {
        let (id, full, kin) = (&s.id, s.full, s.kinematics_alone());
        assert_eq!((id, id), (&with.sample, &without.sample));
        // Blue held at its constant costs the authors' model more than every environment
        // channel replaced at once, on its own real data (README, Realism): the swap's cost on a
        // benchmark reads against this, not against zero.
        assert!(s.variants[blue] > kin, "{id}: blue swapped {} against kinematics alone {kin}", s.variants[blue]);
        assert!(
            (full - with.nll).abs() < 1e-9 && (kin - without.nll).abs() < 1e-9,
            "{id}: {full} {kin} against {} {}",
            with.nll,
            without.nll
        );
        // On real data the authors' model does better with its environment.
        assert!(kin > full, "{id}");
    }
}
