//! Evaluation with the seed's metrics (SPEC.md): chamfer distance (`cd_l2sq`, `cd_l1`),
//! completeness `C_r` and accuracy `A_r` in percent for r = 0.02..0.10, and voxel IoU (percent)
//! for e = 0.01..0.08. Nearest neighbours come from [`nn`] (GPU grid, or the kd-tree reference),
//! IoU from [`iou`].

pub mod batch;
pub mod iou;
pub mod knn;
pub mod knn_cpu;

use crate::cloud::PointCloud;
use crate::gpu::GpuContext;
use crate::labels::NUM_CLASSES;
use anyhow::{bail, Result};
use rayon::prelude::*;
use serde_json::{json, Value};

/// Distance thresholds r (meters) of completeness and accuracy.
pub const RADII: [f64; 5] = [0.02, 0.04, 0.06, 0.08, 0.10];
/// Cell edges e (meters) of voxel IoU.
pub const EDGES: [f64; 5] = [0.01, 0.02, 0.04, 0.06, 0.08];

/// An axis-aligned box `[x0,y0,z0] .. [x1,y1,z1]` (inclusive) that restricts evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Region {
    /// Parse `x0,y0,z0,x1,y1,z1`.
    pub fn parse(s: &str) -> Result<Self> {
        let v: Vec<f64> = s
            .split(',')
            .map(|t| t.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                anyhow::anyhow!("--region {s:?}: expected six numbers x0,y0,z0,x1,y1,z1")
            })?;
        if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
            bail!("--region {s:?}: expected six finite numbers x0,y0,z0,x1,y1,z1");
        }
        let r = Region {
            min: [v[0], v[1], v[2]],
            max: [v[3], v[4], v[5]],
        };
        if (0..3).any(|k| r.min[k] >= r.max[k]) {
            bail!("--region {s:?}: each minimum must be below its maximum");
        }
        Ok(r)
    }

    pub fn contains(&self, p: &[f32; 3]) -> bool {
        (0..3).all(|k| p[k] as f64 >= self.min[k] && p[k] as f64 <= self.max[k])
    }

    /// The points of `c` inside the box.
    pub fn crop(&self, c: &PointCloud) -> PointCloud {
        let mut out = PointCloud::with_capacity(c.len());
        out.has_labels = c.has_labels;
        for i in 0..c.len() {
            if self.contains(&c.positions[i]) {
                out.push(c.positions[i], c.colors[i], c.labels[i]);
            }
        }
        out
    }
}

/// All metrics of one prediction against its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    pub cd_l2sq: f64,
    pub cd_l1: f64,
    /// `C_r` in percent, per [`RADII`].
    pub completeness: [f64; 5],
    /// `A_r` in percent, per [`RADII`].
    pub accuracy: [f64; 5],
    /// IoU per [`EDGES`].
    pub iou: Vec<iou::IouRow>,
    /// Whether both clouds carried labels (else IoU is occupancy only).
    pub labels: bool,
    pub pred_points: usize,
    pub gt_points: usize,
}

impl Metrics {
    /// One line from `before` to `self`: `C_0.04`, `A_0.04` and `cd_l1`.
    pub fn change_from(&self, before: &Metrics) -> String {
        format!(
            "completeness C_0.04 {:.2} -> {:.2}, accuracy A_0.04 {:.2} -> {:.2}, cd_l1 {:.4} -> {:.4}",
            before.completeness[1],
            self.completeness[1],
            before.accuracy[1],
            self.accuracy[1],
            before.cd_l1,
            self.cd_l1
        )
    }
}

/// Which nearest-neighbour implementation to use.
#[derive(Clone, Copy)]
pub enum Backend<'a> {
    Gpu(&'a GpuContext),
    Cpu,
}

impl<'a> Backend<'a> {
    /// The faster of the two on `ctx`: on a CPU adapter (lavapipe) the kd-tree reference
    /// (several times faster there, most of all where ground-truth points lie far from the
    /// prediction and scan every shell of the GPU grid; docs/benchmarks.md), else the GPU. Both
    /// give the same figures (tests/eval.rs).
    pub fn fastest(ctx: &'a GpuContext) -> Self {
        if ctx.is_cpu() {
            Backend::Cpu
        } else {
            Backend::Gpu(ctx)
        }
    }

    /// The nearest of `targets` to each of `queries`.
    pub fn nearest(&self, targets: &[[f32; 3]], queries: &[[f32; 3]]) -> Result<knn::Nearest> {
        match *self {
            Backend::Gpu(ctx) => knn::nearest_gpu(ctx, targets, queries),
            Backend::Cpu => knn_cpu::nearest(targets, queries),
        }
    }
}

/// Evaluate `pred` against `gt` (SPEC.md definitions), optionally inside `region`.
pub fn evaluate(
    pred: &PointCloud,
    gt: &PointCloud,
    region: Option<Region>,
    nn: Backend,
) -> Result<Metrics> {
    let (pred, gt) = match region {
        Some(r) => (r.crop(pred), r.crop(gt)),
        None => (pred.clone(), gt.clone()),
    };
    let inside = if region.is_some() {
        " inside --region"
    } else {
        ""
    };
    if pred.is_empty() {
        bail!("the prediction has no points{inside}");
    }
    if gt.is_empty() {
        bail!("the ground truth has no points{inside}");
    }
    if let Some(i) = pred.first_non_finite().or(gt.first_non_finite()) {
        bail!("point {i} has a non-finite coordinate");
    }
    // The two nearest-neighbour passes and the IoU at every cell size side by side (each
    // has serial parts: tree construction, sorting cells).
    let near = |t: &PointCloud, q: &PointCloud| nn.nearest(&t.positions, &q.positions);
    let labels = pred.has_labels && gt.has_labels;
    let origin = region.map_or([0.0; 3], |r| r.min);
    let ((p_to_gt, gt_to_p), iou) = rayon::join(
        || rayon::join(|| near(&gt, &pred), || near(&pred, &gt)),
        || {
            EDGES
                .par_iter()
                .map(|&e| {
                    iou::iou(
                        (&pred.positions, &pred.labels),
                        (&gt.positions, &gt.labels),
                        origin,
                        e,
                        labels,
                    )
                })
                .collect::<Result<Vec<_>>>()
        },
    );
    let (p_to_gt, gt_to_p, iou) = (p_to_gt?, gt_to_p?, iou?);
    let mean =
        |v: &[f32], f: fn(f64) -> f64| v.iter().map(|&d| f(d as f64)).sum::<f64>() / v.len() as f64;
    let within = |v: &[f32], r: f64| {
        100.0 * v.iter().filter(|&&d| (d as f64) < r * r).count() as f64 / v.len() as f64
    };
    let cd_l2sq = mean(&p_to_gt.d2, |d| d) + mean(&gt_to_p.d2, |d| d);
    let cd_l1 = mean(&p_to_gt.d2, f64::sqrt) + mean(&gt_to_p.d2, f64::sqrt);
    Ok(Metrics {
        cd_l2sq,
        cd_l1,
        completeness: RADII.map(|r| within(&gt_to_p.d2, r)),
        accuracy: RADII.map(|r| within(&p_to_gt.d2, r)),
        iou,
        labels,
        pred_points: pred.len(),
        gt_points: gt.len(),
    })
}

fn key(x: f64) -> String {
    format!("{x:.2}")
}

impl Metrics {
    /// SPEC.md's JSON object (plus `labels` and point counts).
    pub fn to_json(&self) -> Value {
        let by_r = |v: &[f64; 5]| {
            Value::Object(
                RADII
                    .iter()
                    .zip(v)
                    .map(|(r, x)| (key(*r), json!(x)))
                    .collect(),
            )
        };
        let iou = Value::Object(
            EDGES
                .iter()
                .zip(&self.iou)
                .map(|(e, row)| {
                    (
                        key(*e),
                        json!({"per_class": row.per_class.to_vec(), "mean": row.mean, "completion": row.completion}),
                    )
                })
                .collect(),
        );
        json!({
            "cd_l2sq": self.cd_l2sq,
            "cd_l1": self.cd_l1,
            "completeness": by_r(&self.completeness),
            "accuracy": by_r(&self.accuracy),
            "iou": iou,
            "labels": self.labels,
            "points": {"pred": self.pred_points, "gt": self.gt_points},
        })
    }

    /// Read back [`Metrics::to_json`]'s object.
    pub fn from_json(v: &Value) -> Result<Metrics> {
        let num = |x: &Value, what: &str| {
            x.as_f64()
                .ok_or_else(|| anyhow::anyhow!("{what} is not a number"))
        };
        let by_r = |name: &str| -> Result<[f64; 5]> {
            let mut out = [0.0; 5];
            for (k, r) in RADII.iter().enumerate() {
                out[k] = num(&v[name][key(*r)], name)?;
            }
            Ok(out)
        };
        let mut iou = Vec::new();
        for e in EDGES {
            let row = &v["iou"][key(e)];
            let mut per_class = [None; NUM_CLASSES];
            let list = row["per_class"]
                .as_array()
                .ok_or_else(|| anyhow::anyhow!("iou {e}: no per_class"))?;
            for (k, x) in list.iter().enumerate().take(NUM_CLASSES) {
                per_class[k] = x.as_f64();
            }
            iou.push(iou::IouRow {
                per_class,
                mean: row["mean"].as_f64(),
                completion: num(&row["completion"], "completion")?,
            });
        }
        Ok(Metrics {
            cd_l2sq: num(&v["cd_l2sq"], "cd_l2sq")?,
            cd_l1: num(&v["cd_l1"], "cd_l1")?,
            completeness: by_r("completeness")?,
            accuracy: by_r("accuracy")?,
            iou,
            labels: v["labels"].as_bool().unwrap_or(true),
            pred_points: v["points"]["pred"].as_u64().unwrap_or(0) as usize,
            gt_points: v["points"]["gt"].as_u64().unwrap_or(0) as usize,
        })
    }

    /// The seed's tables: one row of Table 1 (CD, C_r/A_r), then the IoU rows (percent).
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        s += "| CD (l2sq) | CD (l1) |";
        for r in RADII {
            s += &format!(" C/A r={r:.2} |");
        }
        s += "\n|---|---|---|---|---|---|---|\n";
        s += &format!("| {:.6} | {:.4} |", self.cd_l2sq, self.cd_l1);
        for k in 0..5 {
            s += &format!(" {:.2}/{:.2} |", self.completeness[k], self.accuracy[k]);
        }
        s += "\n\n";
        if !self.labels {
            s += "(a cloud has no labels: IoU is occupancy only)\n\n";
        }
        s += "| e | Com. | ceil. | floor | wall | win. | chair | bed | sofa | table | tvs | furn. | objs. | Avg. |\n";
        s += &format!("|{}\n", "---|".repeat(3 + NUM_CLASSES));
        let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
        for (e, row) in EDGES.iter().zip(&self.iou) {
            s += &format!("| {e:.2} | {:.2} |", row.completion);
            for v in row.per_class {
                s += &format!(" {} |", cell(v));
            }
            s += &format!(" {} |\n", cell(row.mean));
        }
        s
    }
}

/// The seed's two tables of several clouds' metrics (`(name, metrics)`), as page sections:
/// CD and C/A per radius, then IoU at 2 and 8 cm per class.
pub fn sections(rows: &[(&str, &Metrics)]) -> Vec<crate::html::Section> {
    use crate::html::Section;
    let mut columns = vec![
        "cloud".to_string(),
        "points".into(),
        "CD l2sq (m²)".into(),
        "CD l1 (m)".into(),
    ];
    columns.extend(RADII.iter().map(|r| format!("C/A {r:.2} (%)")));
    let table1 = rows
        .iter()
        .map(|(name, m)| {
            let mut r = vec![
                name.to_string(),
                m.pred_points.to_string(),
                format!("{:.5}", m.cd_l2sq),
                format!("{:.4}", m.cd_l1),
            ];
            r.extend((0..5).map(|k| format!("{:.1} / {:.1}", m.completeness[k], m.accuracy[k])));
            r
        })
        .collect();
    let mut iou_cols = vec!["cloud".to_string(), "e (m)".into(), "completion".into()];
    iou_cols.extend(crate::labels::NAMES[1..].iter().map(|n| n.to_string()));
    iou_cols.push("mean".into());
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.1}"));
    let mut iou_rows = Vec::new();
    for (name, m) in rows {
        for (e, row) in EDGES
            .iter()
            .zip(&m.iou)
            .filter(|(e, _)| [0.02, 0.08].contains(*e))
        {
            let mut r = vec![
                name.to_string(),
                format!("{e:.2}"),
                format!("{:.1}", row.completion),
            ];
            r.extend(row.per_class.iter().map(|&v| cell(v)));
            r.push(cell(row.mean));
            iou_rows.push(r);
        }
    }
    vec![
        Section::Table {
            title: "Chamfer distance, completeness / accuracy against the ground truth".into(),
            columns,
            rows: table1,
        },
        Section::Table {
            title: "Voxel IoU (%) per class".into(),
            columns: iou_cols,
            rows: iou_rows,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_round_trip_through_json() {
        let m = Metrics {
            cd_l2sq: 0.25,
            cd_l1: 0.5,
            completeness: [1.0, 2.0, 3.0, 4.0, 5.0],
            accuracy: [6.0, 7.0, 8.0, 9.0, 10.0],
            iou: EDGES
                .iter()
                .map(|&e| iou::IouRow {
                    per_class: std::array::from_fn(|k| (k % 3 != 0).then_some(e + k as f64)),
                    mean: Some(e),
                    completion: 2.0 * e,
                })
                .collect(),
            labels: true,
            pred_points: 3,
            gt_points: 4,
        };
        assert_eq!(Metrics::from_json(&m.to_json()).unwrap(), m);
    }
}
