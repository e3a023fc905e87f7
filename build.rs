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

/// A WGSL type's Rust mirror, size and alignment (WGSL's layout rules); `None` where the type is
/// not one the structs of parameters use (then the struct gets no mirror).
fn mirror(ty: &str) -> Option<(String, usize, usize)> {
    let scalar = |t: &str| match t {
        "u32" | "i32" | "f32" => Some(t.to_string()),
        _ => None,
    };
    if let Some(t) = scalar(ty) {
        return Some((t, 4, 4));
    }
    for (n, size, align) in [(2, 8, 8), (3, 12, 16), (4, 16, 16)] {
        if let Some(t) = ty
            .strip_prefix(&format!("vec{n}<"))
            .and_then(|r| r.strip_suffix('>'))
        {
            return Some((format!("[{}; {n}]", scalar(t)?), size, align));
        }
    }
    let inner = ty.strip_prefix("array<")?.strip_suffix('>')?;
    let (elem, count) = inner.rsplit_once(',')?;
    let count: usize = count.trim().trim_end_matches('u').parse().ok()?;
    let (rust, size, align) = mirror(elem.trim())?;
    // only elements whose size is their stride in every address space (vec4s)
    (size == 16 && align == 16).then(|| (format!("[{rust}; {count}]"), 16 * count, 16))
}

/// `(name, fields)` of the WGSL structs of `src` whose fields all have mirrors: `(field, Rust
/// type, offset)`, explicit padding included, and the struct's size.
fn structs(src: &str) -> Vec<(String, Vec<(String, String)>)> {
    let mut out = Vec::new();
    let mut rest = src;
    while let Some(i) = rest.find("\nstruct ") {
        rest = &rest[i + 8..];
        let Some(open) = rest.find('{') else { break };
        let name = rest[..open].trim().to_string();
        let Some(close) = rest.find("\n}") else { break };
        let body = &rest[open + 1..close];
        rest = &rest[close..];
        let mut fields = Vec::new();
        let (mut offset, mut align_max, mut ok) = (0usize, 4usize, true);
        for line in body.lines() {
            let line = line
                .split("//")
                .next()
                .unwrap()
                .trim()
                .trim_end_matches(',');
            if line.is_empty() {
                continue;
            }
            let Some((field, ty)) = line.split_once(':') else {
                ok = false;
                break;
            };
            let Some((rust, size, align)) = mirror(ty.trim()) else {
                ok = false;
                break;
            };
            let at = offset.div_ceil(align) * align;
            if at > offset {
                fields.push((
                    format!("_gap{offset}"),
                    format!("[u32; {}]", (at - offset) / 4),
                ));
            }
            fields.push((field.trim().to_string(), rust));
            offset = at + size;
            align_max = align_max.max(align);
        }
        if !ok || fields.is_empty() {
            continue;
        }
        let size = offset.div_ceil(align_max) * align_max;
        if size > offset {
            fields.push((
                format!("_tail{offset}"),
                format!("[u32; {}]", (size - offset) / 4),
            ));
        }
        out.push((name, fields));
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
        for (sname, fields) in structs(&src) {
            writeln!(
                out,
                "    /// `struct {sname}` of the WGSL source, field for field (WGSL's layout).\n    \
                 #[repr(C)]\n    \
                 #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]\n    \
                 pub struct {sname} {{"
            )
            .unwrap();
            for (f, t) in fields {
                writeln!(out, "        pub {f}: {t},").unwrap();
            }
            writeln!(out, "    }}").unwrap();
        }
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
