//! `report.html` of a completion run: the completed cloud in the viewer ([`crate::html`]),
//! each point's source (observed, or the step that filled it), the input camera and the views
//! the planner chose as frusta, the step table and each step's pictures, and, when ground truth
//! was given, its cloud as a third layer and the metric tables.
//!
//! The completed cloud is `P0` followed by each step's new points in step order (the merge
//! appends; its `source` says which is which), so the input is its first `input_points`,
//! shown as a layer of their own.

use super::{Completion, StepRecord};
use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::eval::Metrics;
use crate::html::{Layer, Section, View, Viewer};
use crate::plot;
use anyhow::Result;
use std::path::Path;

/// Ground truth for the page: its cloud, and the metrics of the input and of the completion.
pub struct Truth<'a> {
    pub cloud: &'a PointCloud,
    pub input: &'a Metrics,
    pub completed: &'a Metrics,
}

/// The run's viewer page (`report.html`) at `path`; `title` heads it.
pub fn write(
    path: &Path,
    title: &str,
    c: &Completion,
    input_camera: &Camera,
    truth: Option<Truth>,
) -> Result<()> {
    let source = c.cloud.has_sources().then(|| c.cloud.source.clone());
    let observed = c.cloud.slice(0..c.input_points.min(c.cloud.len()));
    let mut page = Viewer::new(title);
    page.layers.push(Layer {
        name: "completed".into(),
        cloud: &c.cloud,
        source,
        visible: true,
    });
    page.layers.push(Layer {
        name: "input (observed)".into(),
        cloud: &observed,
        source: None,
        visible: false,
    });
    if let Some(t) = &truth {
        page.layers.push(Layer {
            name: "ground truth".into(),
            cloud: t.cloud,
            source: None,
            visible: false,
        });
    }
    page.views.push(View {
        name: "input".into(),
        camera: *input_camera,
        input: true,
    });
    for s in &c.steps {
        page.views.push(View {
            name: format!("step {}: c{}", s.step, s.view + 1),
            camera: c.action_cameras[s.view],
            input: false,
        });
    }
    page.sections.push(Section::Text {
        title: "Run".into(),
        text: format!(
            "config {}, planner {}; stages: {}. {} input points -> {} points after {} views; stopped: {}.",
            c.config.size,
            c.planner,
            c.stage_names
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            c.input_points,
            c.cloud.len(),
            c.steps.len(),
            c.stop_reason
        ),
    });
    page.sections.push(step_table(c));
    if let Some(t) = &truth {
        page.sections.extend(crate::eval::sections(&[
            ("input", t.input),
            ("completed", t.completed),
        ]));
    }
    page.sections.push(Section::Images {
        title: "Each step: the splat of the cloud so far, its holes, the projected volume (Dc, Sc), the inpainted colour and labels".into(),
        images: step_pictures(c)?,
    });
    page.write(path)
}

fn step_table(c: &Completion) -> Section {
    let rewards = c.steps.iter().any(|s| s.rewards.is_some());
    let mut columns: Vec<String> = [
        "step",
        "view",
        "holes before (view)",
        "recoverable",
        "points added",
        "Area(P_i) / Area(P_0)",
        "ms",
    ]
    .map(String::from)
    .to_vec();
    if rewards {
        columns.extend(["R_acc", "R_hole", "R_pcacc", "R_total"].map(String::from));
    }
    let rows = c
        .steps
        .iter()
        .map(|s| {
            let t = &s.ms;
            let ms = t.splat + t.project + t.inpaint + t.backproject + t.merge + t.area;
            let mut r = vec![
                s.step.to_string(),
                format!("c{}", s.view + 1),
                s.holes_in_view.to_string(),
                s.recoverable_in_view
                    .map_or_else(|| "-".to_string(), |n| n.to_string()),
                s.points_added.to_string(),
                format!("{:.1}%", 100.0 * s.area_ratio),
                format!("{ms:.0}"),
            ];
            if let Some(w) = s.rewards {
                r.extend([w.acc, w.hole, w.pcacc, w.total].map(|x| format!("{x:.3}")));
            }
            r
        })
        .collect();
    Section::Table {
        title: format!(
            "Steps (Area(P_0) = {} recoverable hole pixels over the 20 action views, of {} holes)",
            c.area0, c.area0_all
        ),
        columns,
        rows,
    }
}

/// Each step's six pictures as one titled row at half the step resolution (the montage's row).
fn step_pictures(c: &Completion) -> Result<Vec<(String, Vec<u8>)>> {
    let (rows, tw, th) = super::report::step_rows(c);
    c.steps
        .iter()
        .zip(rows)
        .map(|(s, row)| {
            let png = plot::tile_grid(&super::report::COLUMNS, &[row], tw, th).png()?;
            Ok((step_name(s), png))
        })
        .collect()
}

fn step_name(s: &StepRecord) -> String {
    format!(
        "step {}: view c{}, +{} points",
        s.step,
        s.view + 1,
        s.points_added
    )
}
