//! `cssc eval --batch DIR`: evaluate every scene folder of DIR and average per-scene metrics
//! like the seed (mean over scenes; a class's IoU averages the scenes where it is defined).
//! Writes `DIR/eval.csv` (one row per scene, then `mean`) and `DIR/eval.md`. Hidden folders are
//! passed over; a scene folder of `cssc batch` without its own ground truth names it in
//! `batch.json`.

use super::{evaluate, Backend, Metrics, EDGES, RADII};
use crate::atomic;
use crate::formats::ply;
use crate::labels::{NAMES, NUM_CLASSES};
use anyhow::{bail, Context, Result};
use std::path::Path;

/// Per-scene metrics and the scenes that could not be evaluated (with why).
pub struct Batch {
    pub scenes: Vec<(String, Metrics)>,
    pub skipped: Vec<(String, String)>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn mean_opt(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = v.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Flat columns of one metrics row: (header, value) with `None` for undefined.
fn columns(m: &Metrics) -> Vec<(String, Option<f64>)> {
    let mut c = vec![
        ("cd_l2sq".into(), Some(m.cd_l2sq)),
        ("cd_l1".into(), Some(m.cd_l1)),
    ];
    for (k, r) in RADII.iter().enumerate() {
        c.push((format!("C_{r:.2}"), Some(m.completeness[k])));
    }
    for (k, r) in RADII.iter().enumerate() {
        c.push((format!("A_{r:.2}"), Some(m.accuracy[k])));
    }
    for (e, row) in EDGES.iter().zip(&m.iou) {
        c.push((format!("iou_{e:.2}_completion"), Some(row.completion)));
        c.push((format!("iou_{e:.2}_mean"), row.mean));
        for (l, v) in row.per_class.iter().enumerate() {
            c.push((format!("iou_{e:.2}_{}", NAMES[l + 1]), *v));
        }
    }
    c
}

impl Batch {
    /// Mean over scenes of every column.
    pub fn mean_columns(&self) -> Vec<(String, Option<f64>)> {
        let rows: Vec<Vec<(String, Option<f64>)>> =
            self.scenes.iter().map(|(_, m)| columns(m)).collect();
        let n = rows.first().map_or(0, |r| r.len());
        (0..n)
            .map(|k| {
                let name = rows[0][k].0.clone();
                let vals = rows.iter().map(|r| r[k].1);
                let v = if name.starts_with("iou_") {
                    mean_opt(vals)
                } else {
                    Some(mean(vals.flatten()))
                };
                (name, v)
            })
            .collect()
    }

    pub fn to_csv(&self) -> String {
        let fmt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        let mut out = String::new();
        let Some((_, first)) = self.scenes.first() else {
            return out;
        };
        out += "scene,";
        out += &columns(first)
            .iter()
            .map(|c| c.0.clone())
            .collect::<Vec<_>>()
            .join(",");
        out += "\n";
        for (name, m) in &self.scenes {
            out += &format!(
                "{name},{}\n",
                columns(m)
                    .iter()
                    .map(|c| fmt(c.1))
                    .collect::<Vec<_>>()
                    .join(",")
            );
        }
        out += &format!(
            "mean,{}\n",
            self.mean_columns()
                .iter()
                .map(|c| fmt(c.1))
                .collect::<Vec<_>>()
                .join(",")
        );
        out
    }

    pub fn to_markdown(&self) -> String {
        let cols = self.mean_columns();
        let get = |n: &str| cols.iter().find(|c| c.0 == n).and_then(|c| c.1);
        let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
        let mut s = format!("Mean over {} scenes", self.scenes.len());
        if !self.skipped.is_empty() {
            s += &format!(" ({} skipped)", self.skipped.len());
        }
        s += "\n\n| scene | CD (l2sq) | CD (l1) |";
        for r in RADII {
            s += &format!(" C/A r={r:.2} |");
        }
        s += "\n|---|---|---|---|---|---|---|---|\n";
        let row = |name: &str, cd2: f64, cd1: f64, c: &[f64], a: &[f64]| {
            let mut r = format!("| {name} | {cd2:.6} | {cd1:.4} |");
            for k in 0..5 {
                r += &format!(" {:.2}/{:.2} |", c[k], a[k]);
            }
            r + "\n"
        };
        for (name, m) in &self.scenes {
            s += &row(name, m.cd_l2sq, m.cd_l1, &m.completeness, &m.accuracy);
        }
        let cm: Vec<f64> = RADII
            .iter()
            .map(|r| get(&format!("C_{r:.2}")).unwrap_or(f64::NAN))
            .collect();
        let am: Vec<f64> = RADII
            .iter()
            .map(|r| get(&format!("A_{r:.2}")).unwrap_or(f64::NAN))
            .collect();
        s += &row(
            "**mean**",
            get("cd_l2sq").unwrap_or(0.0),
            get("cd_l1").unwrap_or(0.0),
            &cm,
            &am,
        );
        s += "\n| e | Com. | ceil. | floor | wall | win. | chair | bed | sofa | table | tvs | furn. | objs. | Avg. |\n";
        s += &format!("|{}\n", "---|".repeat(3 + NUM_CLASSES));
        for e in EDGES {
            s += &format!(
                "| {e:.2} | {} |",
                cell(get(&format!("iou_{e:.2}_completion")))
            );
            for name in &NAMES[1..] {
                s += &format!(" {} |", cell(get(&format!("iou_{e:.2}_{name}"))));
            }
            s += &format!(" {} |\n", cell(get(&format!("iou_{e:.2}_mean"))));
        }
        for (name, why) in &self.skipped {
            s += &format!("\nskipped {name}: {why}");
        }
        s
    }
}

/// Evaluate every sub-folder of `dir` holding `pred_name` and `gt_name`; `progress` is told
/// each scene as it finishes.
pub fn evaluate_dir(
    dir: &Path,
    pred_name: &str,
    gt_name: &str,
    nn: Backend,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Batch> {
    let mut subdirs: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read directory", dir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir()
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    subdirs.sort();
    let mut batch = Batch {
        scenes: Vec::new(),
        skipped: Vec::new(),
    };
    let total = subdirs.len();
    for (k, sub) in subdirs.iter().enumerate() {
        let name = sub.file_name().unwrap().to_string_lossy().to_string();
        let (p, g) = (
            sub.join(pred_name),
            crate::batch::ground_truth_of(sub, gt_name),
        );
        let result = (|| -> Result<Metrics> {
            let pred = ply::read(&p)?;
            let gt = ply::read(&g)?;
            evaluate(&pred, &gt, None, nn)
        })();
        match result {
            Ok(m) => batch.scenes.push((name.clone(), m)),
            Err(e) => batch.skipped.push((name.clone(), format!("{e:#}"))),
        }
        progress(k + 1, total, &name);
    }
    if batch.scenes.is_empty() {
        bail!(
            "{}: no scene folder holds both {pred_name} and {gt_name} ({} folders looked at)",
            dir.display(),
            total
        );
    }
    atomic::write(&dir.join("eval.csv"), batch.to_csv().as_bytes())?;
    atomic::write(&dir.join("eval.md"), batch.to_markdown().as_bytes())?;
    Ok(batch)
}
