//! The library's top-level modules import one way: no cycle among them (docs/development.md
//! lists the layers). A module's imports are the `crate::X` paths its files name, outside
//! comments.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Top-level module -> the top-level modules it imports.
fn imports() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let top = |p: &Path| -> Option<String> {
        let rel = p.strip_prefix(&src).ok()?;
        let first = rel
            .components()
            .next()?
            .as_os_str()
            .to_string_lossy()
            .to_string();
        let name = first.trim_end_matches(".rs").to_string();
        (!["lib", "main", "cli"].contains(&name.as_str())).then_some(name)
    };
    let mut files = Vec::new();
    let mut stack = vec![src.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    let modules: BTreeSet<String> = files.iter().filter_map(|p| top(p)).collect();
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let Some(m) = top(f) else { continue };
        let text = std::fs::read_to_string(f).unwrap();
        let code: String = text
            .lines()
            .map(|l| l.split("//").next().unwrap_or(""))
            .collect::<Vec<_>>()
            .join("\n");
        let deps = g.entry(m.clone()).or_default();
        // `crate::x` and the names inside `use crate::{x, y::z}`
        let mut names: Vec<String> = Vec::new();
        for (i, _) in code.match_indices("crate::") {
            let rest = &code[i + 7..];
            if let Some(list) = rest.strip_prefix('{') {
                let end = list.find(';').unwrap_or(list.len());
                names.extend(
                    list[..end]
                        .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                        .filter(|w| !w.is_empty())
                        .map(|w| w.split("::").next().unwrap().to_string()),
                );
            } else {
                names.push(
                    rest.chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect(),
                );
            }
        }
        deps.extend(names.into_iter().filter(|n| *n != m && modules.contains(n)));
    }
    g
}

#[test]
fn top_level_modules_import_one_way() {
    let g = imports();
    assert!(g.len() > 10, "{g:?}");
    // depth-first search for a cycle, reporting the path
    fn visit(
        g: &BTreeMap<String, BTreeSet<String>>,
        m: &str,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == m) {
            let mut c = path[i..].to_vec();
            c.push(m.to_string());
            return Some(c);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_string());
        for d in g.get(m).into_iter().flatten() {
            if let Some(c) = visit(g, d, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for m in g.keys() {
        if let Some(c) = visit(&g, m, &mut Vec::new(), &mut done) {
            panic!("import cycle: {}", c.join(" -> "));
        }
    }
    // the layers the docs name: the kernel families and the engine sit below the method
    for (low, high) in [
        ("nn", "complete"),
        ("gpu", "nn"),
        ("complete", "method"),
        ("agent", "method"),
    ] {
        assert!(
            !g[low].contains(high),
            "{low} imports {high}, which sits above it"
        );
    }
}
