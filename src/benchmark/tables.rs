//! The benchmark's tables: `table1` (the seed's Table 1: CD, C_r/A_r, plus mean views and seconds
//! per scene) and `table2` (voxel IoU per class and completion IoU per edge e), as Markdown and
//! CSV (SPEC.md's columns); means over scenes like `cssc eval --batch` (a class's IoU averages the
//! scenes where it is defined). Missing rows stay in the tables with empty cells and the reason.

use super::{Row, RowResult};
use crate::eval::batch::Batch;
use crate::eval::{EDGES, RADII};
use crate::labels::NAMES;

/// One row's results over the scenes, or why it is missing.
pub struct RowSummary {
    pub row: Row,
    pub missing: Option<String>,
    pub results: Vec<(String, RowResult)>,
    pub failed: Vec<(String, String)>,
}

impl RowSummary {
    /// The means over scenes of every metric column (see [`Batch::mean_columns`]), computed
    /// once per row by the tables and the plot.
    pub fn means(&self) -> Means {
        if self.results.is_empty() {
            return Means(vec![]);
        }
        let b = Batch {
            scenes: self
                .results
                .iter()
                .map(|(s, r)| (s.clone(), r.metrics.clone()))
                .collect(),
            skipped: vec![],
        };
        Means(b.mean_columns())
    }

    pub fn mean_views(&self) -> f64 {
        mean(self.results.iter().map(|r| r.1.views as f64))
    }

    pub fn mean_seconds(&self) -> f64 {
        mean(self.results.iter().map(|r| r.1.seconds))
    }

    fn note(&self) -> String {
        match &self.missing {
            Some(why) => format!("missing: {why}"),
            None if !self.failed.is_empty() => format!(
                "{} scene(s) failed, first {}: {}",
                self.failed.len(),
                self.failed[0].0,
                self.failed[0].1
            ),
            None => String::new(),
        }
    }
}

/// A row's mean metric columns.
pub struct Means(Vec<(String, Option<f64>)>);

impl Means {
    /// The mean of column `name` (`None` when undefined or the row has no results).
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|c| c.0 == name).and_then(|c| c.1)
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn table1_columns() -> Vec<String> {
    let mut c = vec!["cd_l2sq".to_string(), "cd_l1".into()];
    for r in RADII {
        c.push(format!("C_{r:.2}"));
        c.push(format!("A_{r:.2}"));
    }
    c
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

/// `table1.csv`: `row, cd_l2sq, cd_l1, C_0.02, A_0.02, .., C_0.10, A_0.10, views, seconds`.
pub fn table1_csv(rows: &[RowSummary]) -> String {
    let cols = table1_columns();
    let mut s = format!("row,{},views,seconds\n", cols.join(","));
    for r in rows {
        let m = r.means();
        let have = r.missing.is_none() && !r.results.is_empty();
        let vals: Vec<String> = cols.iter().map(|c| cell(m.get(c), 6)).collect();
        s += &format!(
            "{},{},{},{}\n",
            r.row.name,
            vals.join(","),
            if have {
                format!("{:.2}", r.mean_views())
            } else {
                String::new()
            },
            if have {
                format!("{:.2}", r.mean_seconds())
            } else {
                String::new()
            },
        );
    }
    s
}

pub fn table1_md(rows: &[RowSummary], scenes: usize) -> String {
    let mut s = format!("Table 1 over {scenes} test scenes (CD in m; C_r / A_r in percent; views and seconds per scene)\n\n| row | CD (l2sq) | CD (l1) |");
    for r in RADII {
        s += &format!(" C/A {r:.2} |");
    }
    s += " views | s | note |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let m = r.means();
        if r.results.is_empty() {
            s += &format!("| {} | | | | | | | | | | {} |\n", r.row.name, r.note());
            continue;
        }
        s += &format!(
            "| {} | {} | {} |",
            r.row.name,
            cell(m.get("cd_l2sq"), 5),
            cell(m.get("cd_l1"), 4)
        );
        for rad in RADII {
            s += &format!(
                " {}/{} |",
                cell(m.get(&format!("C_{rad:.2}")), 1),
                cell(m.get(&format!("A_{rad:.2}")), 1)
            );
        }
        s += &format!(
            " {:.1} | {:.1} | {} |\n",
            r.mean_views(),
            r.mean_seconds(),
            r.note()
        );
    }
    s
}

/// `table2.csv`: `row, e, completion, ceiling, .., objects, mean` (IoU in percent).
pub fn table2_csv(rows: &[RowSummary]) -> String {
    let mut s = format!("row,e,completion,{},mean\n", NAMES[1..].join(","));
    for r in rows {
        let m = r.means();
        for e in EDGES {
            let k = |n: &str| cell(m.get(&format!("iou_{e:.2}_{n}")), 4);
            let classes: Vec<String> = NAMES[1..].iter().map(|n| k(n)).collect();
            s += &format!(
                "{},{e:.2},{},{},{}\n",
                r.row.name,
                k("completion"),
                classes.join(","),
                k("mean")
            );
        }
    }
    s
}

pub fn table2_md(rows: &[RowSummary], scenes: usize) -> String {
    let mut s = format!(
        "Table 2 over {scenes} test scenes: voxel IoU (percent) per class and completion, per edge e (m)\n\n| row | e | Com. | {} | Avg. |\n|{}\n",
        NAMES[1..].join(" | "),
        "---|".repeat(4 + NAMES.len() - 1)
    );
    for r in rows {
        let m = r.means();
        if r.results.is_empty() {
            s += &format!(
                "| {} | | {} |{}\n",
                r.row.name,
                r.note(),
                " |".repeat(NAMES.len())
            );
            continue;
        }
        for e in EDGES {
            let k = |n: &str| cell(m.get(&format!("iou_{e:.2}_{n}")), 1);
            let classes: Vec<String> = NAMES[1..].iter().map(|n| k(n)).collect();
            s += &format!(
                "| {} | {e:.2} | {} | {} | {} |\n",
                r.row.name,
                k("completion"),
                classes.join(" | "),
                k("mean")
            );
        }
    }
    s
}

/// `table_stages.md`: the per-stage table (the seed's Tables 5/6) of `cssc train eval`'s
/// `eval.json`.
pub fn stages_md(eval: &serde_json::Value, source: &str) -> String {
    let f = |v: &serde_json::Value, k: &str, scale: f64, d: usize| {
        v[k].as_f64()
            .map_or("-".to_string(), |x| format!("{:.d$}", x * scale))
    };
    let mut s = format!(
        "Per-stage evaluation on {} test scenes (from {source}, written by `cssc train eval`)\n\n| method | volume mIoU | volume completion IoU | label acc. | label mIoU | depth L1 (m) | depth RMSE (m) | RGB L1 | PSNR | SSIM |\n|---|---|---|---|---|---|---|---|---|---|\n",
        eval["test_scenes"]
    );
    for m in eval["methods"].as_array().into_iter().flatten() {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            m["name"].as_str().unwrap_or("?"),
            f(m, "volume_miou", 100.0, 1),
            f(m, "volume_completion_iou", 100.0, 1),
            f(m, "label_accuracy", 100.0, 1),
            f(m, "label_miou", 100.0, 1),
            f(m, "depth_l1_m", 1.0, 3),
            f(m, "depth_rmse_m", 1.0, 3),
            f(m, "rgb_l1", 1.0, 3),
            f(m, "rgb_psnr", 1.0, 2),
            f(m, "rgb_ssim", 1.0, 3),
        );
    }
    let e2e = eval["end_to_end"].as_array().cloned().unwrap_or_default();
    if !e2e.is_empty() {
        s += "\n| end to end (greedy) | scenes | CD (l1) | C_0.02 | mIoU e=0.08 |\n|---|---|---|---|---|\n";
        for r in &e2e {
            s += &format!(
                "| {} | {} | {} | {} | {} |\n",
                r["stages"].as_str().unwrap_or("?"),
                r["scenes"],
                f(r, "cd_l1", 1.0, 4),
                f(r, "C_0.02", 1.0, 1),
                f(r, "miou_0.08", 1.0, 1)
            );
        }
    }
    s
}
