//! Records the commit the binary is built from (`CSSC_COMMIT`, with `-dirty` when the tracked
//! files differ from it), so training manifests name the code that produced the weights; and
//! writes the kernel table (`$OUT_DIR/kernels.rs`, included by `src/gpu/kernels.rs`): every
//! `shaders/*.wgsl` family embedded, and per family a module of [`Kernel`] handles, one per
//! `@compute` entry point, so that code can only name kernels that exist.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let o = Command::new("git").args(args).output().ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

/// The `@compute` entry points of a WGSL source, in order.
fn entries(src: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in src.match_indices("@compute") {
        let rest = &src[i..];
        if let Some(f) = rest.find("fn ") {
            let name: String = rest[f + 3..]
                .trim_start()
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            out.push(name);
        }
    }
    out
}

/// `(stem, path)` of the `.wgsl` files of a folder, by name.
fn wgsl_files(dir: &Path) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = std::fs::read_dir(dir)
        .expect("the shaders folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
        .map(|p| {
            let stem = p.file_stem().unwrap().to_string_lossy().to_string();
            (stem, p.canonicalize().unwrap().display().to_string())
        })
        .collect();
    v.sort();
    v
}

fn kernel_table() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let families = wgsl_files(&root);
    let includes = wgsl_files(&root.join("include"));
    let mut out = String::new();
    let list = |files: &[(String, String)]| {
        files
            .iter()
            .map(|(n, p)| format!("    ({n:?}, include_str!({p:?})),\n"))
            .collect::<String>()
    };
    writeln!(
        out,
        "/// Every kernel family: (name, WGSL source), one per `shaders/*.wgsl`.\n\
         pub const SHADERS: &[(&str, &str)] = &[\n{}];\n",
        list(&families)
    )
    .unwrap();
    writeln!(
        out,
        "/// Declarations shared by kernel families (`shaders/include/*.wgsl`): a line\n\
         /// `//#include NAME` in a family is replaced by the file's text.\n\
         pub const INCLUDES: &[(&str, &str)] = &[\n{}];\n",
        list(&includes)
    )
    .unwrap();
    let mut all = Vec::new();
    for (name, path) in &families {
        let src = std::fs::read_to_string(path).unwrap();
        writeln!(
            out,
            "/// The entry points of `shaders/{name}.wgsl`.\npub mod {name} {{"
        )
        .unwrap();
        writeln!(out, "    use super::Kernel;").unwrap();
        for e in entries(&src) {
            let c = e.to_ascii_uppercase();
            writeln!(
                out,
                "    pub const {c}: Kernel = Kernel::new({name:?}, {e:?});"
            )
            .unwrap();
            all.push(format!("{name}::{c}"));
        }
        writeln!(out, "}}\n").unwrap();
    }
    writeln!(
        out,
        "/// Every kernel handle (the tests check each against naga's entry points).\n\
         pub const ALL: &[Kernel] = &[{}];",
        all.join(", ")
    )
    .unwrap();
    let dest = Path::new(&std::env::var("OUT_DIR").unwrap()).join("kernels.rs");
    std::fs::write(dest, out).unwrap();
}

fn main() {
    kernel_table();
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
