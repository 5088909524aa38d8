//! The code version of artefact metadata: `KINIRL_SOURCE_HASH`, the fingerprint of what is
//! compiled (everything under `src/`, `Cargo.toml`, `Cargo.lock` and this script; see
//! `src/fingerprint.rs`), and, beside it, `KINIRL_GIT_REV`, the git commit of the checkout
//! (`-dirty` when those files differ from it). Reruns whenever one of them changes, or git's
//! `HEAD`, index or the current branch's ref moves (found with `git rev-parse --git-path`, so a
//! worktree, whose `.git` is a file, works too).
use std::path::Path;
use std::process::Command;

#[allow(dead_code)]
#[path = "src/fingerprint.rs"]
mod fingerprint;

/// The compiled paths besides `src/` (which is scanned as a directory).
const SOURCES: [&str; 4] = ["src", "Cargo.toml", "Cargo.lock", "build.rs"];

fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = fingerprint::crate_sources(root).unwrap_or_else(|(p, e)| panic!("reading {}: {e}", p.display()));
    let hash = fingerprint::of_files(root, &files).unwrap_or_else(|(p, e)| panic!("reading {}: {e}", p.display()));
    println!("cargo:rustc-env=KINIRL_SOURCE_HASH={hash}");
    let rev = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_default();
    let mut status = vec!["status", "--porcelain", "--untracked-files=no", "--"];
    status.extend(SOURCES);
    let dirty = git(&status).is_some_and(|s| !s.is_empty());
    let rev = if dirty && !rev.is_empty() { format!("{rev}-dirty") } else { rev };
    println!("cargo:rustc-env=KINIRL_GIT_REV={rev}");
    for p in SOURCES {
        println!("cargo:rerun-if-changed={p}");
    }
    let branch = git(&["symbolic-ref", "-q", "HEAD"]);
    let mut watched = vec!["HEAD".to_string(), "index".into(), "packed-refs".into()];
    watched.extend(branch);
    for name in watched {
        // Only existing files: a missing one would make every build rerun this script.
        if let Some(p) = git(&["rev-parse", "--git-path", &name]).filter(|p| Path::new(p).is_file()) {
            println!("cargo:rerun-if-changed={p}");
        }
    }
}
