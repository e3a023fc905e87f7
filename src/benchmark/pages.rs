//! The benchmark's pages ([`crate::html`]): `OUT/index.html` (the two tables, the views plot,
//! per scene its strip and links to its viewer page and each row's files) and per scene
//! `OUT/scenes/<scene>/view.html`, one viewer of the input `P0`, each row's completion and the
//! ground truth.
//!
//! A row's completion is `P0` followed by what its steps added (the merge appends), so the
//! scene page holds `P0` once and per row only the points it added (coloured by step where
//! `result.json` lists the steps' counts); a completion that does not start with `P0` is shown
//! whole. A scene page keeps at most [`SCENE_CAP`] points, evenly subsampled, and says so.

use super::tables::{self, RowSummary};
use super::{row_dir, Loaded, Setup};
use crate::cloud::PointCloud;
use crate::formats::ply;
use crate::html::{Doc, Layer, Section, View, Viewer};
use anyhow::{Context, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// At most this many points on a scene's page (all layers together): a page of a few
/// megabytes per scene, so a 50-scene benchmark adds a few hundred.
pub const SCENE_CAP: usize = 300_000;

/// A row's completion on the scene page: its added points and their steps.
struct Added {
    row: String,
    cloud: PointCloud,
    source: Vec<u8>,
    views: usize,
}

/// What `row` added to `p0` (its `completed.ply` after the `P0` prefix), with per point the
/// step that added it (`points_added` of its `result.json`; all 1 where that is missing).
fn added(out: &Path, scene: &str, row: &str, p0: &PointCloud) -> Result<Added> {
    let d = row_dir(out, scene, row);
    let c = ply::read(&d.join("completed.ply"))?;
    let v: Value = serde_json::from_slice(&std::fs::read(d.join("result.json"))?)
        .with_context(|| format!("{}: not JSON", d.join("result.json").display()))?;
    let n = p0.len();
    let prefix = c.len() >= n && c.positions[..n] == p0.positions[..];
    let first = if prefix { n } else { 0 };
    let cloud = c.slice(first..c.len());
    let counts: Vec<usize> = v["points_added"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_u64().map(|x| x as usize))
                .collect()
        })
        .unwrap_or_default();
    let source = if prefix && counts.iter().sum::<usize>() == cloud.len() {
        counts
            .iter()
            .enumerate()
            .flat_map(|(k, &m)| std::iter::repeat_n((k + 1).min(255) as u8, m))
            .collect()
    } else {
        vec![if prefix { 1 } else { 0 }; cloud.len()]
    };
    Ok(Added {
        row: if prefix {
            format!("{row}: added points")
        } else {
            format!("{row}: whole completion")
        },
        views: v["views"].as_u64().unwrap_or(0) as usize,
        cloud,
        source,
    })
}

/// `OUT/scenes/<scene>/view.html`: `P0`, what each finished row added, the ground truth.
pub fn scene_page(
    out: &Path,
    scene: &str,
    l: &Loaded,
    rows: &[&str],
    main: Option<&str>,
) -> Result<PathBuf> {
    let p0 = &l.input.p0;
    let rows: Vec<Added> = rows
        .iter()
        .filter(|r| **r != "input")
        .map(|r| added(out, scene, r, p0))
        .collect::<Result<_>>()?;
    let mut page = Viewer::new(format!("cssc benchmark: {scene}"));
    page.cap = SCENE_CAP;
    page.layers.push(Layer {
        name: "input P0".into(),
        cloud: p0,
        source: None,
        visible: true,
    });
    for a in &rows {
        page.layers.push(Layer {
            name: format!("{} ({} views)", a.row, a.views),
            cloud: &a.cloud,
            source: Some(a.source.clone()),
            visible: main.is_some_and(|m| a.row.starts_with(&format!("{m}:"))),
        });
    }
    page.layers.push(Layer {
        name: "ground truth".into(),
        cloud: &l.gt,
        source: None,
        visible: false,
    });
    page.views.push(View {
        name: "input".into(),
        camera: l.input.camera,
        input: true,
    });
    page.sections.push(Section::Text {
        title: "What is shown".into(),
        text: "Each row's completion is the input P0 and the points the row added: show P0 with \
               one row's layer to see that row's completion; colour by step to see which view \
               filled what."
            .into(),
    });
    let path = out.join("scenes").join(scene).join("view.html");
    page.write(&path)?;
    Ok(path)
}

/// A CSV table (as `tables` writes them) as a page section.
fn csv_section(title: &str, csv: &str) -> Section {
    let mut lines = csv
        .lines()
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let columns = lines.next().unwrap_or_default();
    Section::Table {
        title: title.into(),
        columns,
        rows: lines.collect(),
    }
}

/// `OUT/index.html`.
pub fn index(
    out: &Path,
    s: &Setup,
    scenes: &[(String, PathBuf)],
    sums: &[RowSummary],
) -> Result<()> {
    let mut sections = vec![
        Section::Text {
            title: "Benchmark".into(),
            text: format!(
                "{} scenes, config {}, at most {} views, weights {}; means over the scenes (CD in m, C / A and IoU in percent). \
                 Rows that could not run: {}.",
                scenes.len(),
                s.config.size,
                s.config.max_views,
                s.weights.dir.display(),
                {
                    let m: Vec<String> = sums
                        .iter()
                        .filter_map(|r| r.missing.as_ref().map(|w| format!("{} ({w})", r.row.name)))
                        .collect();
                    if m.is_empty() {
                        "none".to_string()
                    } else {
                        m.join("; ")
                    }
                }
            ),
        },
        csv_section(
            "Table 1: chamfer distance, completeness / accuracy, views and seconds per scene",
            &tables::table1_csv(sums),
        ),
        csv_section(
            "Table 2: voxel IoU per class, per edge e",
            &tables::table2_csv(sums),
        ),
        Section::Files {
            title: "CD and C_0.02 against the views used".into(),
            images: vec![("plot_views.png".into(), "plot_views.png".into())],
            links: vec![],
        },
    ];
    for (name, _) in scenes {
        let base = format!("scenes/{name}");
        let mut links = Vec::new();
        if out.join(&base).join("view.html").is_file() {
            links.push((
                "3-D viewer: input, every row, ground truth".into(),
                format!("{base}/view.html"),
            ));
        }
        for r in sums {
            if out
                .join(&base)
                .join(r.row.name)
                .join("result.json")
                .is_file()
            {
                links.push((
                    format!("{}: completed.ply", r.row.name),
                    format!("{base}/{}/completed.ply", r.row.name),
                ));
            }
        }
        let images = if out.join(&base).join("strip.png").is_file() {
            vec![(
                format!("{name}: input, completion, ground truth"),
                format!("{base}/strip.png"),
            )]
        } else {
            vec![]
        };
        sections.push(Section::Files {
            title: name.clone(),
            images,
            links,
        });
    }
    Doc {
        title: format!("cssc benchmark: {}", out.display()),
        sections,
    }
    .write(&out.join("index.html"))
}
