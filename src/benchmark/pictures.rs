//! The benchmark's pictures: `plot_views.png` (CD l1 and C_0.02 against the mean views used, one
//! dot per planner row, named) and, per scene, `strip.png`: turntable strips
//! ([`crate::render::turntable`]) of the input, the completion of the main row and the ground
//! truth, from the same 8 cameras.

use super::tables::RowSummary;
use super::RowKind;
use crate::cloud::PointCloud;
use crate::gpu::GpuContext;
use crate::plot::{text_width, Canvas, COLORS};
use crate::render::turntable;
use anyhow::Result;
use glam::Vec3;
use std::path::Path;

const PW: usize = 420;
const PH: usize = 300;
const PAD: usize = 36;

/// One panel: dots at (views, value) named by their row.
fn panel(c: &mut Canvas, x0: usize, title: &str, dots: &[(&str, f64, f64)]) {
    let (l, r, t, b) = (x0 + PAD, x0 + PW - 12, 22, PH - PAD);
    c.text_scaled(x0 + PAD, 6, title, 2, [0, 0, 0]);
    for x in l..=r {
        c.set(x as i64, b as i64, [0, 0, 0]);
    }
    for y in t..=b {
        c.set(l as i64, y as i64, [0, 0, 0]);
    }
    let lo = dots.iter().map(|d| d.2).fold(f64::INFINITY, f64::min);
    let hi = dots.iter().map(|d| d.2).fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return;
    }
    let pad = ((hi - lo) * 0.1).max(hi.abs() * 0.01).max(1e-9);
    let (lo, hi) = (lo - pad, hi + pad);
    let fmt = |v: f64| {
        if v.abs() < 1.0 {
            format!("{v:.4}")
        } else {
            format!("{v:.1}")
        }
    };
    c.text(x0 + 2, t, &fmt(hi));
    c.text(x0 + 2, b - 5, &fmt(lo));
    for v in [0, 5, 10, 15, 20] {
        let x = l as f64 + v as f64 / 20.0 * (r - l) as f64;
        c.line((x, b as f64), (x, b as f64 + 3.0), [0, 0, 0]);
        c.text(x as usize - 2, b + 6, &v.to_string());
    }
    c.text((l + r) / 2 - 10, b + 16, "views");
    for (k, (name, views, v)) in dots.iter().enumerate() {
        let x = l as f64 + views / 20.0 * (r - l) as f64;
        let y = b as f64 - (v - lo) / (hi - lo) * (b - t) as f64;
        let col = COLORS[k % COLORS.len()];
        c.dot((x, y), 2, col);
        let tx = (x as usize + 5).min(x0 + PW - text_width(name, 1) - 2);
        c.text_scaled(tx, y as usize - 2, name, 1, col);
    }
}

/// `plot_views.png` from the rows that ran with a planner.
pub fn plot_views(path: &Path, rows: &[RowSummary]) -> Result<()> {
    let runs: Vec<&RowSummary> = rows
        .iter()
        .filter(|r| r.row.kind != RowKind::Input && !r.results.is_empty())
        .collect();
    let dots = |col: &str| -> Vec<(&str, f64, f64)> {
        runs.iter()
            .filter_map(|r| r.means().get(col).map(|v| (r.row.name, r.mean_views(), v)))
            .collect()
    };
    let mut c = Canvas::new(2 * PW, PH);
    panel(&mut c, 0, "CD L1 (M)", &dots("cd_l1"));
    panel(&mut c, PW, "C_0.02 (%)", &dots("C_0.02"));
    c.save(path)
}

/// `strip.png` of scene `scene`: input, completion (named `row`) and ground truth, titled.
#[allow(clippy::too_many_arguments)]
pub fn scene_strip(
    ctx: &GpuContext,
    path: &Path,
    scene: &str,
    input: &PointCloud,
    completed: &PointCloud,
    row: &str,
    gt: &PointCloud,
    eye: Vec3,
) -> Result<()> {
    let cams = turntable::cameras(gt, Some(eye), 160, 120)?;
    let c = turntable::strip(
        ctx,
        &[input, completed, gt],
        &["input", row, "ground truth"],
        Some(&format!("{scene}: input, {row} completion, ground truth")),
        &cams,
    )?;
    c.save(path)
}
