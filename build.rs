//! Records the commit the binary is built from (`CSSC_COMMIT`, with `-dirty` when the tracked
//! files differ from it), so training manifests name the code that produced the weights.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let o = Command::new("git").args(args).output().ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
        .is_some_and(|s| s.lines().any(|l| !l.contains("weights/")));
    let tag = if dirty {
        format!("{commit}-dirty")
    } else {
        commit
    };
    println!("cargo:rustc-env=CSSC_COMMIT={tag}");
    for p in [".git/HEAD", ".git/index", "src", "shaders"] {
        println!("cargo:rerun-if-changed={p}");
    }
}
