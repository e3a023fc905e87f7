//! Command definitions (clap) and dispatch; one module per command family.

mod agent;
mod batch;
mod bench;
mod benchmark;
mod complete;
mod dataset;
mod eval;
mod images;
mod info;
mod render;
mod rgbd;
mod train;
mod volume;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cssc",
    version,
    about = "Point cloud scene completion with joint color and semantic estimation from a single RGB-D image"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The adapter in use (name, driver, backend), its features and limits.
    Info(info::InfoArgs),
    /// Ground-truth rgb.png depth.png label.png of a scene file or one mesh (+ points.ply).
    Render(render::RenderArgs),
    /// Splat a point cloud into a camera: rgb.png depth.png label.png hole.png.
    Splat(images::SplatArgs),
    /// Back-project an RGB-D (+ label) image into a colored, labeled point cloud.
    Backproject(images::BackprojectArgs),
    /// The embedded default scene end to end: render input, complete, evaluate, write results.
    Demo(complete::DemoArgs),
    /// Complete a scene from one RGB-D image (+ labels): completed.ply, report.json, images.
    Complete(complete::CompleteArgs),
    /// Many scenes from a JSON-lines manifest: one shard of them, resumable, per-scene results.
    Batch(batch::BatchArgs),
    /// Generated rooms: input views, ground-truth clouds and view maps (deterministic, resumable).
    Dataset(dataset::DatasetArgs),
    /// The seed's Tables 1 and 2 on a dataset split (every method row), with plots and strips.
    Benchmark(benchmark::BenchmarkArgs),
    /// A turntable strip of a point cloud: 8 azimuths side by side in one PNG.
    View(benchmark::ViewArgs),
    /// Shader-level microbenchmarks against the CPU references.
    Bench(bench::BenchArgs),
    /// Voxelize a labeled cloud into a grid, or encode a depth image as SSCNet's flipped TSDF.
    Voxelize(volume::VoxelizeArgs),
    /// The projection layer: depth and class maps of a volume at a camera (and its gradients).
    Project(volume::ProjectArgs),
    /// Chamfer distance, completeness/accuracy and voxel IoU of a prediction against ground truth.
    Eval(eval::EvalArgs),
    /// Train a stage's nets on a `cssc dataset` folder (or `eval`: the per-stage table).
    Train(train::TrainArgs),
}

pub fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Info(a) => info::run(a),
        Command::Splat(a) => images::splat(a),
        Command::Render(a) => render::run(a),
        Command::Backproject(a) => images::backproject(a),
        Command::Eval(a) => eval::run(a),
        Command::Voxelize(a) => volume::voxelize(a),
        Command::Bench(a) => bench::run(a),
        Command::Demo(a) => complete::demo(a),
        Command::Dataset(a) => dataset::run(a),
        Command::Complete(a) => complete::run(a),
        Command::Batch(a) => batch::run(a),
        Command::Benchmark(a) => benchmark::run(a),
        Command::View(a) => benchmark::view(a),
        Command::Project(a) => volume::project(a),
        Command::Train(a) => train::run(a),
    }
}

/// README.md and docs/*.md: every relative link and image resolves, and every `cssc` command
/// line of their shell blocks parses as this command line does (`cargo run --release -- X` and
/// `target/release/cssc X` count as `cssc X`).
#[cfg(test)]
mod docs {
    use super::Cli;
    use clap::Parser;
    use std::path::{Path, PathBuf};

    fn pages() -> Vec<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut v = vec![root.join("README.md")];
        let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
            .expect("a docs folder")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "md"))
            .collect();
        docs.sort();
        v.extend(docs);
        v
    }

    /// The text outside fenced code blocks and inline code, line by line (1-based numbers).
    fn prose(text: &str) -> Vec<(usize, String)> {
        let mut fenced = false;
        let mut out = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("```") {
                fenced = !fenced;
                continue;
            }
            if !fenced {
                // drop inline code spans
                let kept: String = line
                    .split('`')
                    .enumerate()
                    .filter(|(k, _)| k % 2 == 0)
                    .map(|(_, s)| s)
                    .collect::<Vec<_>>()
                    .join(" ");
                out.push((i + 1, kept));
            }
        }
        out
    }

    /// `(line, target)` of every markdown link and image `[text](target)`.
    fn links(text: &str) -> Vec<(usize, String)> {
        let mut out = Vec::new();
        for (n, line) in prose(text) {
            let mut rest = line.as_str();
            while let Some(i) = rest.find("](") {
                let tail = &rest[i + 2..];
                let end = tail.find(')').unwrap_or(tail.len());
                out.push((n, tail[..end].trim().to_string()));
                rest = &tail[end..];
            }
        }
        out
    }

    /// `(line, words)` of every `cssc` command line in the shell blocks.
    fn commands(text: &str) -> Vec<(usize, Vec<String>)> {
        let mut out = Vec::new();
        let (mut fenced, mut shell) = (false, false);
        let mut pending: Option<(usize, String)> = None;
        for (i, line) in text.lines().enumerate() {
            let t = line.trim();
            if let Some(lang) = t.strip_prefix("```") {
                fenced = !fenced;
                shell = fenced && matches!(lang, "sh" | "bash" | "shell" | "console");
                continue;
            }
            if !(fenced && shell) {
                continue;
            }
            let (start, mut joined) = match pending.take() {
                Some((n, s)) => (n, s + " " + t),
                None => (i + 1, t.trim_start_matches("$ ").to_string()),
            };
            if joined.ends_with('\\') {
                joined.pop();
                pending = Some((start, joined));
                continue;
            }
            let code = joined.split(" #").next().unwrap_or("").to_string();
            for part in code.split("&&").flat_map(|p| p.split(';')) {
                let words = shell_words(part);
                let at = words.iter().position(|w| {
                    w == "cssc" || w.ends_with("/cssc") || w == "--" && words[0] == "cargo"
                });
                if let Some(k) = at {
                    let mut cmd = vec!["cssc".to_string()];
                    cmd.extend(words[k + 1..].iter().cloned());
                    if words[0] == "cargo" && words[k] != "--" {
                        continue;
                    }
                    out.push((start, cmd));
                }
            }
        }
        out
    }

    /// Words of a shell line: whitespace-separated, single and double quotes grouping.
    fn shell_words(s: &str) -> Vec<String> {
        let (mut out, mut cur, mut quote, mut any) = (Vec::new(), String::new(), None, false);
        for c in s.chars() {
            match (quote, c) {
                (None, '\'' | '"') => {
                    quote = Some(c);
                    any = true;
                }
                (Some(q), c) if c == q => quote = None,
                (None, c) if c.is_whitespace() => {
                    if any || !cur.is_empty() {
                        out.push(std::mem::take(&mut cur));
                    }
                    any = false;
                }
                (_, c) => cur.push(c),
            }
        }
        if any || !cur.is_empty() {
            out.push(cur);
        }
        out
    }

    #[test]
    fn every_relative_link_and_image_resolves() {
        let mut bad = Vec::new();
        let mut count = 0;
        for page in pages() {
            let text = std::fs::read_to_string(&page).unwrap();
            for (n, target) in links(&text) {
                let path = target.split('#').next().unwrap_or("");
                if path.is_empty() || path.contains("://") || path.starts_with("mailto:") {
                    continue;
                }
                count += 1;
                if !page.parent().unwrap().join(path).exists() {
                    bad.push(format!("{}:{n}: {target}", page.display()));
                }
            }
        }
        assert!(count > 5, "only {count} relative links found");
        assert!(
            bad.is_empty(),
            "links that do not resolve:\n{}",
            bad.join("\n")
        );
    }

    #[test]
    fn every_command_line_shown_parses() {
        let mut bad = Vec::new();
        let mut count = 0;
        for page in pages() {
            let text = std::fs::read_to_string(&page).unwrap();
            for (n, words) in commands(&text) {
                count += 1;
                if let Err(e) = Cli::try_parse_from(&words) {
                    use clap::error::ErrorKind::{DisplayHelp, DisplayVersion};
                    if !matches!(e.kind(), DisplayHelp | DisplayVersion) {
                        bad.push(format!("{}:{n}: {}\n{e}", page.display(), words.join(" ")));
                    }
                }
            }
        }
        assert!(count > 10, "only {count} command lines found");
        assert!(
            bad.is_empty(),
            "command lines that do not parse:\n{}",
            bad.join("\n")
        );
    }

    #[test]
    fn the_checks_see_links_and_commands() {
        let md = "see [a](x.md) and ![b](img/p.png#top) `[no](y)`\n```sh\n$ cssc demo -o \\\n  out # a comment\ncargo run --release -- demo && cssc info\n```\n";
        let l: Vec<String> = links(md).into_iter().map(|x| x.1).collect();
        assert_eq!(l, ["x.md", "img/p.png#top"]);
        let c: Vec<String> = commands(md).into_iter().map(|x| x.1.join(" ")).collect();
        assert_eq!(c, ["cssc demo -o out", "cssc demo", "cssc info"]);
        assert!(Cli::try_parse_from(["cssc", "demo", "--planner", "ppo"]).is_err());
    }
}
