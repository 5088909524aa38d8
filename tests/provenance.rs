//! The code version follows the compiled content (issue 14): `kinirl --version` prints the
//! fingerprint of the crate's sources, `Cargo.lock` and build script as they are now, beside
//! the git commit — so an unstaged edit gets a version of its own.

use std::path::Path;
use std::process::Command;

#[test]
fn version_is_the_fingerprint_of_the_compiled_sources() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = kinirl::fingerprint::crate_sources(root).unwrap();
    assert!(files.iter().any(|f| f.ends_with("src/main.rs")) && files.iter().any(|f| f.ends_with("Cargo.lock")));
    let hash = kinirl::fingerprint::of_files(root, &files).unwrap();
    let want = format!("{}+src.{hash}", env!("CARGO_PKG_VERSION"));
    assert_eq!(kinirl::io::code_version(), want, "the build's version is not that of the sources now");
    let out = Command::new(env!("CARGO_BIN_EXE_kinirl")).arg("--version").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains(&want), "`kinirl --version` printed {text:?}, not {want}");
    assert!(text.contains(&format!("(git {})", kinirl::io::git_commit())), "{text}");
}
