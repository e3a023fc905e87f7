//! Results of a completion run on disk: `completed.ply`, `report.json`, per-step images
//! (`step_NN_{splat,holes,guide_depth,guide_seg,rgb,depth,label}.png`) and `montage.png` (one row
//! per step: splat, holes, projected depth, projected classes, inpainted color and labels).
//! Everything is written into a fresh sibling folder that is renamed into place at the end, so
//! the output folder holds complete results or nothing; the sibling folders of interrupted runs
//! are removed by the next run.

use super::Completion;
use crate::atomic;
use crate::formats::{ply, png};
use crate::labels;
use crate::plot;
use crate::render::ViewMaps;
use crate::volume::project::Preview;
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde_json::json;
use std::path::{Path, PathBuf};

/// A fresh working folder beside `out`; `finish` renames it to `out`.
pub struct Staging {
    pub dir: PathBuf,
    out: PathBuf,
    replace: bool,
}

/// Remove the working folders that interrupted runs for `name` left in `parent` (their process
/// is gone; on systems without `/proc` nothing is removed).
fn remove_abandoned(parent: &Path, name: &str) {
    let prefix = format!(".{name}.partial-");
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.filter_map(|e| e.ok()) {
        let file = e.file_name().to_string_lossy().to_string();
        let Some(pid) = file
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let proc_root = Path::new("/proc");
        if pid != std::process::id()
            && proc_root.join("self").exists()
            && !proc_root.join(pid.to_string()).exists()
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

impl Staging {
    /// Stage results for `out`, which must not exist or be empty.
    pub fn new(out: &Path) -> Result<Self> {
        Self::create(out, false)
    }

    /// Like [`Staging::new`], but a previous run's results in `out` (a folder holding
    /// `report.json`) are replaced once the new ones are complete.
    pub fn replacing_previous(out: &Path) -> Result<Self> {
        Self::create(out, out.join("report.json").is_file())
    }

    fn create(out: &Path, replace: bool) -> Result<Self> {
        let non_empty = out.exists()
            && std::fs::read_dir(out)
                .map(|mut d| d.next().is_some())
                .unwrap_or(true);
        if non_empty && !replace {
            bail!(
                "{}: exists and is not empty; remove it or choose another -o",
                out.display()
            );
        }
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        atomic::ensure_dir(&parent)?;
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| "out".into());
        let dir = parent.join(format!(".{name}.partial-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        remove_abandoned(&parent, &name);
        atomic::ensure_dir(&dir)?;
        Ok(Staging {
            dir,
            out: out.to_path_buf(),
            replace,
        })
    }

    pub fn finish(self) -> Result<PathBuf> {
        if self.out.exists() {
            let gone = if self.replace {
                std::fs::remove_dir_all(&self.out)
            } else {
                std::fs::remove_dir(&self.out)
            };
            gone.with_context(|| format!("{}: cannot replace", self.out.display()))?;
        }
        std::fs::rename(&self.dir, &self.out)
            .with_context(|| format!("{}: cannot move results into place", self.out.display()))?;
        Ok(self.out.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if self.dir.exists() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn depth_gray(d: &[f32], far: f32) -> Vec<[u8; 3]> {
    d.iter()
        .map(|&z| {
            if z <= 0.0 || z >= far {
                [0, 0, 0]
            } else {
                let g = (255.0 * (1.0 - z / far)).clamp(30.0, 255.0) as u8;
                [g, g, g]
            }
        })
        .collect()
}

/// The guidance's preview colors (`labels::probs_color` of each pixel's probabilities).
fn seg_colors(p: &Preview) -> Vec<[u8; 3]> {
    p.class
        .iter()
        .map(|&k| match labels::PALETTE.get(k as usize) {
            Some(c) if (k as usize) < labels::CHANNELS => *c,
            _ => [0; 3],
        })
        .collect()
}

fn labels_rgb(m: &ViewMaps) -> Vec<[u8; 3]> {
    m.label
        .iter()
        .zip(&m.depth)
        .map(
            |(&l, &d)| {
                if d > 0.0 {
                    labels::color(l)
                } else {
                    [0, 0, 0]
                }
            },
        )
        .collect()
}

fn tiles(c: &Completion, k: usize) -> Vec<Vec<[u8; 3]>> {
    let im = &c.images[k];
    let far = c.config.far;
    vec![
        im.splat.rgb.clone(),
        // recoverable holes orange, holes that look past the input's frustum slate blue
        im.splat
            .hole_mask()
            .iter()
            .zip(&im.recoverable)
            .map(|(&h, &r)| match (h > 0, r) {
                (false, _) => [0, 0, 0],
                (true, true) => [255, 128, 0],
                (true, false) => [70, 80, 130],
            })
            .collect(),
        depth_gray(&im.guidance.depth, far),
        seg_colors(&im.guidance),
        im.inpainted.rgb.clone(),
        labels_rgb(&im.inpainted),
    ]
}

/// Write every result of `c` into `dir` (see the module docs); `input` (how the frame was
/// read: its camera format, pose, depth) goes into report.json where given.
pub fn write(dir: &Path, c: &Completion, input: Option<serde_json::Value>) -> Result<()> {
    // Every file on its own (PNG encoding is most of the time): the steps' images, the montage
    // and the cloud side by side.
    let (w, h) = (c.config.step.width, c.config.step.height);
    let steps = || {
        c.images.par_iter().enumerate().try_for_each(|(k, im)| {
            let n = k + 1;
            let names = ["splat", "holes", "guide_depth", "guide_seg", "rgb", "label"];
            for (name, data) in names.iter().zip(tiles(c, k)) {
                png::write_rgb(
                    &dir.join(format!("step_{n:02}_{name}.png")),
                    &png::RgbImage {
                        width: w,
                        height: h,
                        data,
                    },
                )?;
            }
            png::write_depth(
                &dir.join(format!("step_{n:02}_depth.png")),
                &im.inpainted.depth_image(),
            )
        })
    };
    let montage = || {
        if c.images.is_empty() {
            return Ok(());
        }
        write_montage(&dir.join("montage.png"), c)
    };
    let cloud = || ply::write(&dir.join("completed.ply"), &c.cloud);
    let (a, (b, d)) = rayon::join(steps, || rayon::join(montage, cloud));
    a.and(b).and(d)?;
    let mut report = json_of(c);
    if let Some(i) = input {
        report["input"] = i;
    }
    atomic::write(
        &dir.join("report.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )
}

/// The content of `report.json` (SPEC.md).
pub fn json_of(c: &Completion) -> serde_json::Value {
    json!({
        "config": c.config.size.name(),
        "planner": c.planner,
        "stages": c.stage_names.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "input_points": c.input_points,
        "ignored_far_pixels": c.ignored_far_pixels,
        "output_points": c.cloud.len(),
        "area0": c.area0,
        "area0_all": c.area0_all,
        "chosen_views": c.steps.iter().map(|s| s.view + 1).collect::<Vec<_>>(),
        "steps": c.steps,
        "stop_reason": c.stop_reason.to_string(),
        "stop": c.stop_reason.code(),
        "setup_ms": c.setup_ms.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "stage_ms": c.totals,
        "stage_device_ms": device_totals(&c.steps),
    })
}

/// Device time per stage summed over the steps (`CSSC_PROFILE` runs only, else null).
fn device_totals(steps: &[crate::complete::StepRecord]) -> Option<crate::complete::StageTimes> {
    if steps.is_empty() {
        return None;
    }
    steps.iter().map(|s| s.device_ms.clone()).try_fold(
        crate::complete::StageTimes::default(),
        |mut acc, d| {
            acc.add(&d?);
            Some(acc)
        },
    )
}

/// What each column of the montage shows (its title): the splat of the cloud so far, its
/// holes, `Vc` projected (depth `Dc`, classes `Sc`), the inpainted color and labels.
pub(super) const COLUMNS: [&str; 6] = [
    "SPLAT OF P(I-1)",
    "HOLES (ORANGE: RECOVERABLE)",
    "PROJECTED DC",
    "PROJECTED SC",
    "INPAINTED COLOR",
    "INPAINTED LABELS",
];

/// Per step its title and its six tiles at half the step resolution (`tw` x `th` each): the
/// montage's rows.
pub(super) fn step_rows(c: &Completion) -> (Vec<plot::TileRow>, usize, usize) {
    let (w, h) = (c.config.step.width as usize, c.config.step.height as usize);
    let (tw, th) = (w / 2, h / 2);
    let rows = c
        .steps
        .iter()
        .enumerate()
        .take(c.images.len())
        .map(|(r, step)| {
            let half = tiles(c, r)
                .iter()
                .map(|data| {
                    (0..tw * th)
                        .map(|i| data[(i / tw) * 2 * w + (i % tw) * 2])
                        .collect()
                })
                .collect();
            (step_title(step), half)
        })
        .collect();
    (rows, tw, th)
}

/// One row per step, six tiles per row, each tile at half the step resolution, titled: the
/// columns' maps, each step's view, holes and points ([`plot::tile_grid`]).
fn write_montage(path: &Path, c: &Completion) -> Result<()> {
    let (rows, tw, th) = step_rows(c);
    plot::tile_grid(&COLUMNS, &rows, tw, th).save(path)
}

/// A step's row title: its view, the hole pixels it had, the points it added, the area after.
pub(super) fn step_title(s: &super::StepRecord) -> String {
    format!(
        "STEP {}: VIEW C{}, {} HOLE PIXELS ({} RECOVERABLE), +{} POINTS, AREA {:.1}% OF AREA(P0)",
        s.step,
        s.view + 1,
        s.holes_in_view,
        s.recoverable_in_view.unwrap_or(s.holes_in_view),
        s.points_added,
        100.0 * s.area_ratio
    )
}
