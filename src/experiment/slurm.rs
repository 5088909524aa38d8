//! `kinirl sweep slurm`: a ready submission of an experiment to a Slurm cluster, as one bash
//! script that submits three jobs —
//!
//! 1. *prepare* (`kinirl sweep prepare`): checks the plan and generates the dataset when it is
//!    missing, once, so that the shards neither race to generate it nor each spend the time;
//! 2. the *shards*, a job array `0-(N−1)` after it (`--dependency=afterok`), task `i` running
//!    `kinirl sweep run EXP --shard i/N`;
//! 3. *collect* (`kinirl sweep collect`) after every task of the array succeeded
//!    (`--dependency=afterok` on the array job: all of its tasks).
//!
//! The jobs run the binary that wrote the script (its absolute path) in the directory it was
//! written from, since the experiment's relative paths (dataset, output) are relative to it; so
//! the binary, the experiment file, the dataset and the output directory must be on a
//! filesystem the nodes share. Every job first checks that the binary runs on its node and
//! fails with a message saying so otherwise (exit status 127). A job whose dependency can no
//! longer be satisfied (a failed shard) is cancelled (`--kill-on-invalid-dep=yes`) instead of
//! pending forever. Submitting again is safe: finished runs are skipped and interrupted ones
//! resume from their last checkpoint. Job logs go to `<output>/slurm/`.

use super::Experiment;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The arguments of `kinirl sweep slurm`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlurmOptions {
    /// Array tasks, each running one shard of the plan (`--shards`).
    pub shards: usize,
    /// CPUs of each job (`--cpus-per-task`), also its worker threads.
    pub cpus_per_task: usize,
    /// Time limit of each job, `[D-]HH:MM:SS` (`--time`); the partition's default when absent.
    pub time: Option<String>,
    /// Partition (`--partition`); the cluster's default when absent.
    pub partition: Option<String>,
}

impl SlurmOptions {
    /// Checks the options against a plan of `runs` runs, naming the offending argument.
    fn validate(&self, runs: usize) -> Result<()> {
        if self.shards == 0 {
            return Err(Error::invalid("--shards", "0: at least one shard is needed"));
        }
        if self.shards > runs {
            return Err(Error::invalid(
                "--shards",
                format!("{}: the plan has only {runs} runs, so at most {runs} shards have work", self.shards),
            ));
        }
        if self.cpus_per_task == 0 {
            return Err(Error::invalid("--cpus-per-task", "0: a job needs at least one CPU"));
        }
        if let Some(t) = &self.time {
            check_time(t)?;
        }
        if let Some(p) = &self.partition {
            let ok = |c: char| c.is_ascii_alphanumeric() || "_-.,".contains(c);
            if p.is_empty() || !p.chars().all(ok) {
                return Err(Error::invalid(
                    "--partition",
                    format!("`{p}` is not a partition name (letters, digits, `_`, `-`, `.`; a list joined by `,`)"),
                ));
            }
        }
        Ok(())
    }
}

/// Checks a Slurm time limit written `HH:MM:SS` or `D-HH:MM:SS` (hours of any length, minutes
/// and seconds below 60, not zero — Slurm reads zero as no limit).
fn check_time(t: &str) -> Result<()> {
    let bad = |why: &str| Error::invalid("--time", format!("`{t}` {why}"));
    let (days, hms) = match t.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, t),
    };
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let fields: Vec<&str> = hms.split(':').collect();
    let [h, m, s] = fields[..] else { return Err(bad("is not HH:MM:SS or D-HH:MM:SS")) };
    if !days.is_none_or(digits) || !digits(h) || ![m, s].iter().all(|f| f.len() == 2 && digits(f)) {
        return Err(bad("is not HH:MM:SS or D-HH:MM:SS"));
    }
    let value = |s: &str| s.parse::<u64>().map_err(|_| bad("is too large"));
    if value(m)? >= 60 || value(s)? >= 60 {
        return Err(bad("has minutes or seconds of 60 or more"));
    }
    if days.map(value).transpose()?.unwrap_or(0) + value(h)? + value(m)? + value(s)? == 0 {
        return Err(bad("is zero, which Slurm reads as no limit: omit --time for the partition's default"));
    }
    Ok(())
}

/// `s` as one single-quoted shell word.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// A path as one shell word; it must be UTF-8 (the script is text), `what` names it otherwise.
fn quote_path(p: &Path, what: &str) -> Result<String> {
    p.to_str().map(quote).ok_or_else(|| Error::invalid(what, format!("{} is not UTF-8", p.display())))
}

/// Everything the script is made of, resolved to absolute paths.
#[derive(Clone, Debug)]
pub struct Submission {
    /// The experiment's name (the job names' middle part).
    pub name: String,
    /// The `kinirl` binary the jobs run.
    pub binary: PathBuf,
    /// The directory the jobs run in (the experiment's relative paths start there).
    pub workdir: PathBuf,
    /// The experiment file.
    pub experiment: PathBuf,
    /// The experiment's output directory (job logs go to its `slurm/`).
    pub output: PathBuf,
    /// Runs in the plan.
    pub runs: usize,
}

impl Submission {
    /// The submission of experiment file `path` by this process: its own binary, run in the
    /// current directory.
    pub fn of_this_process(path: &Path) -> Result<Submission> {
        let (exp, name) = Experiment::read(path)?;
        let runs = exp.plan(path)?.len();
        let binary = std::env::current_exe().map_err(|e| Error::io("the running kinirl binary", e))?;
        let workdir = std::env::current_dir().map_err(|e| Error::io("the current directory", e))?;
        Ok(Submission {
            experiment: workdir.join(path),
            output: workdir.join(exp.output(&name)),
            name,
            binary,
            workdir,
            runs,
        })
    }

    /// The bash script that submits the three jobs (see the module documentation).
    pub fn script(&self, opts: &SlurmOptions) -> Result<String> {
        opts.validate(self.runs)?;
        let kinirl = quote_path(&self.binary, "kinirl binary")?;
        let workdir = quote_path(&self.workdir, "working directory")?;
        let experiment = quote_path(&self.experiment, "experiment file")?;
        let logs = quote_path(&self.output.join("slurm"), "output directory")?;
        let n = opts.shards;
        let mut sbatch = format!("--cpus-per-task={} --kill-on-invalid-dep=yes", opts.cpus_per_task);
        for (flag, value) in [("time", &opts.time), ("partition", &opts.partition)] {
            if let Some(v) = value {
                sbatch.push_str(&format!(" --{flag}={v}"));
            }
        }
        let job = |what: &str, command: &str| {
            format!(
                "#!/bin/bash\n\
                 # kinirl: {what}.\n\
                 set -euo pipefail\n\
                 kinirl={kinirl}\n\
                 if ! \"$kinirl\" --version >/dev/null 2>&1; then\n  \
                 echo \"error: the kinirl binary $kinirl does not run on node $(hostname): it must be on a filesystem the nodes share\" >&2\n  \
                 exit 127\n\
                 fi\n\
                 cd {workdir}\n\
                 exec \"$kinirl\" --threads \"${{SLURM_CPUS_PER_TASK:-1}}\" {command}\n"
            )
        };
        let prepare =
            job("check the plan, generate the dataset if it is missing", &format!("sweep prepare {experiment}"));
        let shard = job(
            &format!("shard $SLURM_ARRAY_TASK_ID of {n}"),
            &format!("sweep run {experiment} --shard \"$SLURM_ARRAY_TASK_ID/{n}\""),
        );
        let collect = job("the tables from the shards' results", &format!("sweep collect {experiment}"));
        let name = |job: &str| quote(&format!("kinirl-{}-{job}", self.name));
        let version = crate::io::code_version();
        Ok(format!(
            r#"#!/bin/bash
# Submits experiment `{exp_name}` to Slurm in {n} shards ({runs} runs): `bash THIS_FILE`.
# Written by `kinirl sweep slurm` (kinirl {version}).
# Three jobs: prepare (checks the plan and generates the dataset once), a job array of {n}
# tasks after it (task i runs shard i/{n}), and collect after every task succeeded, which
# writes the tables. A job whose dependency fails is cancelled. Submitting again is safe:
# finished runs are skipped and interrupted ones resume from their last checkpoint. The
# binary, the experiment file, the dataset and the output directory must be on a filesystem
# the nodes share.
set -euo pipefail
kinirl={kinirl}
workdir={workdir}
experiment={experiment}
logs={logs}
command -v sbatch >/dev/null || {{ echo "error: sbatch not found: submit from a Slurm login node" >&2; exit 1; }}
"$kinirl" --version >/dev/null || {{ echo "error: the kinirl binary $kinirl does not run here" >&2; exit 127; }}
[ -f "$experiment" ] || {{ echo "error: the experiment file $experiment does not exist" >&2; exit 1; }}
cd "$workdir"
mkdir -p "$logs"
opts=({sbatch})

prepare=$(sbatch --parsable "${{opts[@]}}" --job-name={prepare_name} --output="$logs/prepare-%j.out" <<'JOB'
{prepare}JOB
)
prepare=${{prepare%%;*}}
echo "submitted prepare job $prepare"

shards=$(sbatch --parsable "${{opts[@]}}" --job-name={shard_name} --array=0-{last} \
  --dependency=afterok:"$prepare" --output="$logs/shard-%A_%a.out" <<'JOB'
{shard}JOB
)
shards=${{shards%%;*}}
echo "submitted shard array job $shards (tasks 0-{last}) after job $prepare"

collect=$(sbatch --parsable "${{opts[@]}}" --job-name={collect_name} \
  --dependency=afterok:"$shards" --output="$logs/collect-%j.out" <<'JOB'
{collect}JOB
)
collect=${{collect%%;*}}
echo "submitted collect job $collect after array job $shards"
echo "logs in $logs; the tables will be in $(dirname "$logs")/table.md"
"#,
            exp_name = self.name,
            runs = self.runs,
            last = n - 1,
            prepare_name = name("prepare"),
            shard_name = name("shard"),
            collect_name = name("collect"),
        ))
    }
}

/// `kinirl sweep prepare`: checks the plan and makes sure the dataset is there — generated
/// when missing, an existing directory otherwise; a generated one of other code is refused, as
/// the shards (run without `--keep-stale`) would — before the shards of a job array start.
/// Returns the dataset's directory.
pub fn prepare(path: &Path) -> Result<PathBuf> {
    let (exp, name) = Experiment::read(path)?;
    exp.plan(path)?;
    let dir = super::runner::ensure_dataset(&exp, &name, super::runner::Reuse::SameCode)?;
    if !dir.is_dir() {
        return Err(Error::invalid(format!("dataset {}", dir.display()), "the directory does not exist"));
    }
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn submission() -> Submission {
        Submission {
            name: "quick".into(),
            binary: "/opt/kin irl/target/release/kinirl".into(),
            workdir: "/home/me/it's here".into(),
            experiment: "/home/me/it's here/experiments/quick.json".into(),
            output: "/home/me/it's here/runs/quick".into(),
            runs: 5,
        }
    }

    fn opts(shards: usize) -> SlurmOptions {
        SlurmOptions { shards, cpus_per_task: 2, time: None, partition: None }
    }

    #[test]
    fn the_script_chains_prepare_the_array_and_collect() {
        let opts = SlurmOptions { time: Some("1-02:30:00".into()), partition: Some("gpu,cpu".into()), ..opts(3) };
        let s = submission().script(&opts).unwrap();
        assert!(s.starts_with("#!/bin/bash\n"), "{s}");
        assert!(s.contains("--array=0-2"), "{s}");
        assert!(s.contains("--dependency=afterok:\"$prepare\""), "{s}");
        assert!(s.contains("--dependency=afterok:\"$shards\""), "{s}");
        assert!(s.contains("opts=(--cpus-per-task=2 --kill-on-invalid-dep=yes --time=1-02:30:00 --partition=gpu,cpu)"));
        assert!(s.contains(r#"--shard "$SLURM_ARRAY_TASK_ID/3""#), "{s}");
        // The array's dependency is on the prepare job, the collect job's on the array job.
        let (prepare, rest) = s.split_once("--array=").unwrap();
        assert!(prepare.contains("sweep prepare") && !prepare.contains("afterok"));
        assert!(rest.contains("sweep run") && rest.contains("sweep collect"));
        assert!(rest.find("sweep run") < rest.find("afterok:\"$shards\""));
        // Paths are absolute and quoted as one shell word each, quotes inside escaped.
        assert!(s.contains(r"kinirl='/opt/kin irl/target/release/kinirl'"), "{s}");
        assert!(s.contains(r"cd '/home/me/it'\''s here'"), "{s}");
        assert!(s.contains(r"logs='/home/me/it'\''s here/runs/quick/slurm'"), "{s}");
        // Every job checks that the binary runs on its node first.
        assert_eq!(s.matches("does not run on node $(hostname)").count(), 3);
        assert_eq!(s.matches("exit 127").count(), 4);
        // No directives when the cluster's defaults are wanted.
        let plain = submission().script(&self::opts(1)).unwrap();
        assert!(plain.contains("--array=0-0") && !plain.contains("--time") && !plain.contains("--partition"));
    }

    #[test]
    fn bad_arguments_are_refused_naming_them() {
        let err = |o: SlurmOptions| submission().script(&o).unwrap_err().to_string();
        let e = err(opts(0));
        assert!(e.contains("--shards") && e.contains("at least one"), "{e}");
        let e = err(opts(6));
        assert!(e.contains("--shards") && e.contains("only 5 runs"), "{e}");
        let e = err(SlurmOptions { cpus_per_task: 0, ..opts(2) });
        assert!(e.contains("--cpus-per-task"), "{e}");
        for t in ["4h", "1:00", "01:60:00", "00:00:60", "1:2:3", "a-01:00:00", "01:00:00:00", "-01:00:00", ""] {
            let e = err(SlurmOptions { time: Some(t.into()), ..opts(2) });
            assert!(e.contains("--time") && e.contains(&format!("`{t}`")), "{t}: {e}");
        }
        let e = err(SlurmOptions { time: Some("0-00:00:00".into()), ..opts(2) });
        assert!(e.contains("--time") && e.contains("no limit"), "{e}");
        for p in ["", "a b", "x;rm", "p'"] {
            let e = err(SlurmOptions { partition: Some(p.into()), ..opts(2) });
            assert!(e.contains("--partition"), "{p}: {e}");
        }
        for t in ["00:30:00", "100:00:00", "7-00:00:00"] {
            submission().script(&SlurmOptions { time: Some(t.into()), ..opts(2) }).unwrap();
        }
    }

    #[test]
    fn this_process_submits_its_own_binary_from_the_current_directory() {
        let dir = std::env::temp_dir().join(format!("kinirl-slurm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("tiny.json");
        let json = r#"{"dataset": {"generate": {}}, "methods": [{"name": "R", "kind": "random"}], "seeds": [0, 1]}"#;
        std::fs::write(&file, json).unwrap();
        let sub = Submission::of_this_process(&file).unwrap();
        assert_eq!(sub.binary, std::env::current_exe().unwrap());
        assert_eq!(sub.workdir, std::env::current_dir().unwrap());
        assert_eq!((sub.name.as_str(), sub.runs), ("tiny", 2));
        assert_eq!(sub.output, sub.workdir.join("runs/tiny"));
        std::fs::write(&file, r#"{"dataset": {"generate": {}}, "methods": []}"#).unwrap();
        let e = Submission::of_this_process(&file).unwrap_err().to_string();
        assert!(e.contains("tiny.json") && e.contains("methods"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
