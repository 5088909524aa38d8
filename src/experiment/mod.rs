//! Experiments: a JSON file in `experiments/` that names a dataset, the methods, the run
//! configuration, the seeds and a sweep, and expands into train-and-evaluate runs.
//!
//! The file is parsed strictly — an unknown key or a wrong type is an error naming the file and
//! the JSON path — in two stages: the raw [`Experiment`] mirrors the JSON; [`Experiment::plan`]
//! expands it into fully resolved [`RunPlan`]s, one per sweep point, seed and method. A sweep
//! is a Cartesian product over dotted keys into the run configuration, for example
//!
//! ```json
//! "sweep": { "train.lr": [1e-4, 5e-4], "augment.rotation": ["none", "rot90", "any"], "seed": [0, 1, 2] }
//! ```
//!
//! Keys address the sections of [`crate::config::RunConfig`] (`features`, `mdp`, `network`,
//! `train`, `augment`, `evaluate`) or `seed`. Each run's identity is a hash of what it depends
//! on (the method, the dataset — a generated one by its settings and seed, an existing one by
//! the content fingerprint of its files, never by its path — the seed, and the configuration
//! sections the method uses), so
//! runs that do not depend on a swept key are shared across sweep points, and a run whose
//! result exists for the same hash is skipped: an interrupted sweep resumes where it stopped.
//!
//! Every field, with its default, is listed in `docs/EXPERIMENTS.md`.

pub mod claim;
pub mod runner;
pub mod slurm;
pub mod table;

use crate::config::{from_json_value, RunConfig};
use crate::data::synthetic::GeneratorConfig;
use crate::error::{Error, Result};
use crate::method::MethodKind;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One row of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodSpec {
    /// Row label, e.g. "Deep IRL w/o kinematics".
    pub name: String,
    /// Which method.
    pub kind: MethodKind,
}

/// Where the data comes from: an existing dataset directory, or the synthetic generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    /// An existing dataset directory (a synthetic one with `manifest.json`, or `train/`, `val/`,
    /// `test/` folders of `.mat` samples with `data_mean_std.mat`).
    #[serde(default)]
    pub path: Option<PathBuf>,
    /// Generator settings: the dataset is generated into `dir` when it is missing.
    #[serde(default)]
    pub generate: Option<GeneratorConfig>,
    /// Generator seed (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Where a generated dataset lives (default `data/<experiment name>`).
    #[serde(default)]
    pub dir: Option<PathBuf>,
}

/// An experiment file, as written.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Name (default: the file's stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Output directory (default `runs/<name>`).
    #[serde(default)]
    pub output: Option<PathBuf>,
    /// The data.
    pub dataset: DatasetSpec,
    /// The methods, in table order.
    pub methods: Vec<MethodSpec>,
    /// The method (its `name`) every other is compared with in the tables, paired on the same
    /// test samples (default: the last).
    #[serde(default)]
    pub reference: Option<String>,
    /// Seeds (default `[0]`); a `seed` sweep key overrides them.
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    /// Dotted keys and their values; the Cartesian product is run.
    #[serde(default)]
    pub sweep: BTreeMap<String, Vec<Value>>,
    /// The feature pipeline (see `RunConfig`).
    #[serde(default)]
    pub features: Value,
    /// The MDP.
    #[serde(default)]
    pub mdp: Value,
    /// Network architecture.
    #[serde(default)]
    pub network: Value,
    /// Training.
    #[serde(default)]
    pub train: Value,
    /// Augmentation.
    #[serde(default)]
    pub augment: Value,
    /// Evaluation.
    #[serde(default)]
    pub evaluate: Value,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// The sections of the run configuration, as sweep keys may address them.
const SECTIONS: [&str; 6] = ["features", "mdp", "network", "train", "augment", "evaluate"];

/// The most runs (sweep points × seeds × methods) an experiment may plan: a guard against a
/// Cartesian product that would not fit in memory.
const MAX_RUNS: usize = 10_000;

/// One fully resolved run.
#[derive(Clone, Debug, Serialize)]
pub struct RunPlan {
    /// `<method kind>-<hash>`: the run's directory name.
    pub id: String,
    /// The method.
    pub method: MethodSpec,
    /// The sweep point: the value of every sweep key.
    pub point: BTreeMap<String, Value>,
    /// Seed.
    pub seed: u64,
    /// The resolved configuration.
    pub config: RunConfig,
    /// Hash of everything the run depends on.
    pub hash: String,
}

/// A stable hash of a canonical JSON string (serde_json orders object keys).
fn hash_of(v: &Value) -> String {
    crate::fingerprint::of_bytes(v.to_string().as_bytes())
}

fn set_dotted(root: &mut Value, key: &str, value: Value) {
    let mut node = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        if !node.is_object() {
            *node = Value::Object(Default::default());
        }
        let obj = node.as_object_mut().expect("made an object");
        if i + 1 == parts.len() {
            obj.insert(part.to_string(), value);
            return;
        }
        node = obj.entry(part.to_string()).or_insert_with(|| Value::Object(Default::default()));
    }
}

impl Experiment {
    /// Reads an experiment file strictly.
    pub fn read(path: &Path) -> Result<(Experiment, String)> {
        Experiment::parse(path, &crate::io::read(path)?)
    }

    /// Parses the bytes of an experiment file strictly (`path` names it in errors and gives
    /// the default name).
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<(Experiment, String)> {
        let exp: Experiment = crate::config::parse_json(path, bytes)?;
        let name = exp
            .name
            .clone()
            .unwrap_or_else(|| path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default());
        Ok((exp, name))
    }

    /// The output directory.
    pub fn output(&self, name: &str) -> PathBuf {
        self.output.clone().unwrap_or_else(|| PathBuf::from("runs").join(name))
    }

    /// Where the dataset is (or will be generated).
    pub fn dataset_dir(&self, name: &str) -> PathBuf {
        self.dataset
            .path
            .clone()
            .or_else(|| self.dataset.dir.clone())
            .unwrap_or_else(|| PathBuf::from("data").join(name))
    }

    /// The method every other is compared with: the one `reference` names, or the last.
    pub fn reference(&self) -> Option<&MethodSpec> {
        match &self.reference {
            Some(name) => self.methods.iter().find(|m| &m.name == name),
            None => self.methods.last(),
        }
    }

    /// What a run's hash knows of its data: a generated dataset's settings and seed (the
    /// generator is deterministic, and a dataset of other code is refused, see
    /// [`runner::ensure_dataset`]), or the content fingerprint of an existing dataset's files
    /// ([`crate::data::dataset::fingerprint`]).
    fn dataset_id(&self, path: &Path) -> Result<Value> {
        match (&self.dataset.path, &self.dataset.generate) {
            (Some(dir), None) => Ok(serde_json::json!({ "fingerprint": crate::data::dataset::fingerprint(dir)? })),
            (None, Some(gen)) => Ok(serde_json::json!({ "generate": gen, "seed": self.dataset.seed })),
            _ => Err(Error::Config {
                path: path.to_path_buf(),
                json_path: "dataset".into(),
                detail: "give exactly one of `path` and `generate`".into(),
            }),
        }
    }

    /// The run configuration sections as JSON.
    fn sections(&self) -> Value {
        let mut v = serde_json::Map::new();
        for (k, s) in
            SECTIONS.iter().zip([&self.features, &self.mdp, &self.network, &self.train, &self.augment, &self.evaluate])
        {
            if !s.is_null() {
                v.insert(k.to_string(), s.clone());
            }
        }
        Value::Object(v)
    }

    /// Expands the experiment into its runs (deduplicated, in sweep order). `path` names the file
    /// in errors.
    pub fn plan(&self, path: &Path) -> Result<Vec<RunPlan>> {
        let bad = |json_path: &str, detail: String| Error::Config {
            path: path.to_path_buf(),
            json_path: json_path.into(),
            detail,
        };
        if self.methods.is_empty() {
            return Err(bad("methods", "at least one method is needed".into()));
        }
        if let Some(i) =
            (1..self.methods.len()).find(|&i| self.methods[..i].iter().any(|m| m.name == self.methods[i].name))
        {
            return Err(bad(&format!("methods[{i}].name"), format!("`{}` names two methods", self.methods[i].name)));
        }
        if let Some(name) = self.reference.as_ref().filter(|_| self.reference().is_none()) {
            return Err(bad("reference", format!("`{name}` is not the name of one of the methods")));
        }
        let dataset_id = self.dataset_id(path)?;
        for (key, values) in &self.sweep {
            let head = key.split('.').next().unwrap_or_default();
            if key != "seed" && !SECTIONS.contains(&head) {
                return Err(bad(
                    &format!("sweep.{key}"),
                    format!("sweep keys start with one of {SECTIONS:?} or are `seed`"),
                ));
            }
            if values.is_empty() {
                return Err(bad(&format!("sweep.{key}"), "an empty list of values".into()));
            }
        }
        let candidates = [self.seeds.len().max(1), self.methods.len()]
            .into_iter()
            .chain(self.sweep.values().map(Vec::len))
            .try_fold(1usize, |n, k| n.checked_mul(k));
        if candidates.is_none_or(|n| n > MAX_RUNS) {
            return Err(bad("sweep", format!("more than {MAX_RUNS} runs (sweep points × seeds × methods)")));
        }
        // The Cartesian product, keys in sorted order.
        let mut points: Vec<BTreeMap<String, Value>> = vec![BTreeMap::new()];
        for (key, values) in &self.sweep {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.insert(key.clone(), v.clone());
                        q
                    })
                })
                .collect();
        }
        // Runs in sweep order (the Cartesian product of the values as written, then seeds, then
        // methods), each once: a run that several points share appears at its first point.
        let mut runs: Vec<RunPlan> = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for point in points {
            let mut sections = self.sections();
            let mut seeds = self.seeds.clone();
            for (key, value) in &point {
                if key == "seed" {
                    seeds = vec![value.as_u64().ok_or_else(|| bad("sweep.seed", format!("{value} is not a seed")))?];
                } else {
                    set_dotted(&mut sections, key, value.clone());
                }
            }
            let config: RunConfig = from_json_value(sections, path)?;
            config.validate().map_err(|e| bad("(resolved configuration)", format!("{e} at sweep point {point:?}")))?;
            let full = serde_json::to_value(&config).expect("serialisable");
            for &seed in &seeds {
                for method in &self.methods {
                    // What the run depends on: trained methods use everything, the EKF and the
                    // random policy only the evaluation settings.
                    let relevant = method.kind.relevant_config(&full);
                    let key = serde_json::json!({ "kind": method.kind, "dataset": dataset_id, "seed": seed, "config": relevant });
                    let hash = hash_of(&key);
                    let id = format!("{}-{}", method.kind.name(), &hash[..12]);
                    // Keep only the sweep keys the run depends on in its point.
                    let point_used: BTreeMap<String, Value> = point
                        .iter()
                        .filter(|(k, _)| method.kind.trains() || k.starts_with("evaluate") || k.as_str() == "seed")
                        .map(|(k, v)| (k.clone(), v.clone()))
                        .collect();
                    if seen.insert(id.clone()) {
                        runs.push(RunPlan {
                            id,
                            method: method.clone(),
                            point: point_used,
                            seed,
                            config: config.clone(),
                            hash,
                        });
                    }
                }
            }
        }
        Ok(runs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exp(json: Value) -> Experiment {
        from_json_value(json, Path::new("e.json")).unwrap()
    }

    #[test]
    fn sweeps_expand_to_the_cartesian_product_and_share_untrained_runs() {
        let e = exp(serde_json::json!({
            "dataset": {"generate": {}},
            "methods": [{"name": "Ours", "kind": "ours"}, {"name": "EKF", "kind": "ekf"}],
            "sweep": {"train.lr": [1e-4, 5e-4], "augment.rotation": ["none", "rot90", "any"], "seed": [0, 1]}
        }));
        let plan = e.plan(Path::new("e.json")).unwrap();
        let ours = plan.iter().filter(|r| r.method.kind == MethodKind::Ours).count();
        let ekf = plan.iter().filter(|r| r.method.kind == MethodKind::Ekf).count();
        assert_eq!(ours, 2 * 3 * 2);
        assert_eq!(ekf, 2, "the EKF does not depend on lr or rotation: one run per seed");
        let lrs: std::collections::BTreeSet<String> = plan.iter().map(|r| r.config.train.lr.to_string()).collect();
        assert_eq!(lrs.len(), 2);
        // Planning is deterministic.
        let again = e.plan(Path::new("e.json")).unwrap();
        assert_eq!(plan.iter().map(|r| &r.id).collect::<Vec<_>>(), again.iter().map(|r| &r.id).collect::<Vec<_>>());
    }

    /// The tables of `docs/EXPERIMENTS.md`: per heading (without backticks), each row's keys
    /// and default cell.
    fn doc_tables(doc: &str) -> BTreeMap<String, Vec<(Vec<String>, String)>> {
        let mut tables: BTreeMap<String, Vec<(Vec<String>, String)>> = BTreeMap::new();
        let mut heading = String::new();
        for line in doc.lines() {
            if let Some(h) = line.strip_prefix("### ").or_else(|| line.strip_prefix("## ")) {
                heading = h.replace('`', "");
            } else if line.starts_with("| `") {
                let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
                let keys = cells[0].split(", ").map(|k| k.trim_matches('`').to_string()).collect();
                tables.entry(heading.clone()).or_default().push((keys, cells[1].to_string()));
            }
        }
        tables
    }

    /// Equal as JSON, numbers compared as `f64` (the docs write `20` for `20.0`).
    fn same(a: &Value, b: &Value) -> bool {
        match (a, b) {
            (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
            (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same(a, b)),
            (Value::Object(x), Value::Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
            }
            _ => a == b,
        }
    }

    /// One source of truth for defaults: every default written in the tables of
    /// `docs/EXPERIMENTS.md` is the `Default` implementation's, and every setting of the run
    /// configuration has a row.
    #[test]
    fn documented_defaults_are_the_default_impls() {
        let tables = doc_tables(include_str!("../../docs/EXPERIMENTS.md"));
        let exp = serde_json::to_value(exp(serde_json::json!({"dataset": {}, "methods": []}))).unwrap();
        let run = serde_json::to_value(RunConfig::default()).unwrap();
        let mut sections: Vec<(String, &Value, bool)> = vec![("Top level".into(), &exp, false)];
        sections.push(("dataset".into(), &exp["dataset"], false));
        for (name, section) in run.as_object().unwrap() {
            sections.push((name.clone(), section, true));
        }
        sections.push(("evaluate.ekf".into(), &run["evaluate"]["ekf"], true));
        let mut checked = 0;
        for (heading, defaults, complete) in sections {
            let rows = tables.get(&heading).unwrap_or_else(|| panic!("docs/EXPERIMENTS.md has no `{heading}` table"));
            let mut documented = std::collections::BTreeSet::new();
            for (keys, cell) in rows {
                documented.extend(keys.iter().cloned());
                let values: Vec<&str> = if keys.len() == 1 { vec![cell.as_str()] } else { cell.split(", ").collect() };
                for (key, text) in keys.iter().zip(&values) {
                    let Ok(doc) = serde_json::from_str::<Value>(text.trim_matches('`')) else { continue };
                    let want = &defaults[key.as_str()];
                    assert!(
                        same(&doc, want),
                        "docs/EXPERIMENTS.md: `{heading}.{key}` is documented as {doc}, its default is {want}"
                    );
                    checked += 1;
                }
            }
            if complete {
                for key in defaults.as_object().unwrap().keys() {
                    // The network's kind is the method's (the docs say so below the table).
                    if !(heading == "network" && key == "kind") {
                        assert!(documented.contains(key), "docs/EXPERIMENTS.md does not document `{heading}.{key}`");
                    }
                }
            }
        }
        assert!(checked >= 40, "only {checked} documented defaults were compared");
    }

    /// Every experiment file in `experiments/` parses and plans; the paper tables and the
    /// transfer checks use the authors' `more_kinematic` (0.3), and an ablation sweeps it.
    #[test]
    fn the_experiment_files_plan_with_the_authors_settings() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
        let mut planned = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let (e, name) = Experiment::read(&path).unwrap();
            let plan = e.plan(&path).unwrap();
            if name.starts_with("paper_table") || name.starts_with("transfer_check") {
                assert!(plan.iter().all(|r| r.config.augment.more_kinematic == 0.3), "{name}");
            }
            if name == "ablation_more_kinematic" {
                let ps: Vec<f64> = plan.iter().map(|r| r.config.augment.more_kinematic).collect();
                assert!(ps.contains(&0.0) && ps.contains(&0.3), "{ps:?}");
            }
            planned += 1;
        }
        assert!(planned >= 9, "only {planned} experiment files");
    }

    /// An existing dataset enters the run hash by the contents of its files, not its path: a
    /// copy elsewhere gives the same runs, one changed byte other runs.
    #[test]
    fn dataset_paths_are_hashed_by_their_contents() {
        let root = std::env::temp_dir().join(format!("kinirl-dataset-hash-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let make = |name: &str, sample: &[u8]| {
            let dir = root.join(name);
            for split in ["train", "val", "test"] {
                std::fs::create_dir_all(dir.join(split)).unwrap();
                std::fs::write(dir.join(split).join("a.mat"), sample).unwrap();
            }
            std::fs::write(dir.join("data_mean_std.mat"), b"norm").unwrap();
            std::fs::write(dir.join("notes.txt"), name).unwrap();
            dir
        };
        let ids = |dir: PathBuf| -> Vec<String> {
            let e = exp(serde_json::json!({"dataset": {"path": dir}, "methods": [{"name": "R", "kind": "random"}]}));
            e.plan(Path::new("e.json")).unwrap().into_iter().map(|r| r.id).collect()
        };
        let a = ids(make("a", b"sample"));
        assert_eq!(ids(make("copy", b"sample")), a, "a copy elsewhere is the same data");
        assert_ne!(ids(make("changed", b"samplf")), a, "changed contents are other data");
        let missing = exp(
            serde_json::json!({"dataset": {"path": root.join("none")}, "methods": [{"name": "R", "kind": "random"}]}),
        );
        assert!(missing.plan(Path::new("e.json")).is_err());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn bad_keys_name_the_file_and_path() {
        let e = exp(
            serde_json::json!({"dataset": {"generate": {}}, "methods": [{"name": "R", "kind": "random"}], "sweep": {"train.lrr": [1]}}),
        );
        let err = e.plan(Path::new("e.json")).unwrap_err().to_string();
        assert!(err.contains("e.json") && err.contains("lrr"), "{err}");
        let e = exp(
            serde_json::json!({"dataset": {"generate": {}}, "methods": [{"name": "R", "kind": "random"}], "sweep": {"dataset.seed": [1]}}),
        );
        assert!(e.plan(Path::new("e.json")).unwrap_err().to_string().contains("sweep.dataset.seed"));
        let err = from_json_value::<Experiment>(
            serde_json::json!({"dataset": {}, "methods": [], "colour": 1}),
            Path::new("e.json"),
        )
        .unwrap_err();
        assert!(err.to_string().contains("colour"), "{err}");
        let e = exp(
            serde_json::json!({"dataset": {"generate": {}}, "methods": [{"name": "R", "kind": "random"}], "train": {"steps": "many"}}),
        );
        assert!(e.plan(Path::new("e.json")).unwrap_err().to_string().contains("train.steps"));
        let e = exp(
            serde_json::json!({"dataset": {"generate": {}}, "methods": [{"name": "R", "kind": "random"}], "reference": "Q"}),
        );
        assert!(e.plan(Path::new("e.json")).unwrap_err().to_string().contains("reference"));
        let e = exp(serde_json::json!({"dataset": {"generate": {}}, "methods": [
            {"name": "R", "kind": "random"}, {"name": "R", "kind": "ekf"}]}));
        assert!(e.plan(Path::new("e.json")).unwrap_err().to_string().contains("methods[1].name"));
    }
}
