//! `cssc train eval`: every stage, learned against classical, on the test split, in the
//! seed's Tables 5/6 form, plus the PBP ablation and, when asked, end-to-end completions.
//!
//! How it works: each method runs through the stage traits the scheduler uses, so the figures
//! are those of the stages `cssc complete` runs. Per test scene: the volume stage completes
//! `P0` on SSCNet's output grid (the classical one is given that grid too) and is scored by
//! SSCNet's voxel IoU per class; then at every other view around `v0` the splat of `P0` and
//! the projection of the method's own `Vc` go through its label, depth and color passes.
//! Labels are scored at all holes (truth: the surface's label inside the input's frustum,
//! else empty); depth and color at the holes that show such a surface, the label pass's
//! choice of pixels replaced by exactly those so that each pass is judged on the same pixels
//! whatever the one before it chose; a pixel a pass leaves unfilled counts as depth 0 or
//! black (SPEC.md's convention for `R_acc`). Depth is also given apart for the holes where the
//! method's `Vc` shows no surface (`L1.unguid`), where no `Dc` guides either method.

use super::data::{Dataset, SceneInput, Split, VIEWS};
use super::metrics::{ColorErrors, Confusion, Errors};
use super::stages::{completion_iou, seg_confusion};
use crate::cloud::unpack_attr;
use crate::complete::learned::{LearnedInpaint, LearnedSeg, LearnedVolume};
use crate::complete::planner::PlannerKind;
use crate::complete::stages::{
    Filled, GivenLabels, GuideView, Inpainter, MapsView, ObservedVolume, Stages, StepView,
    VolumeCompleter,
};
use crate::complete::{self, Input, RunOptions};
use crate::eval::{self as metrics_eval, Backend};
use crate::formats::ply;
use crate::gpu::GpuContext;
use crate::labels::{CHANNELS, NAMES, NUM_CLASSES};
use crate::nets::inputs;
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::render::splat::{splat, Footprint, GpuCloud};
use crate::volume::project::project;
use anyhow::Result;
use serde_json::{json, Value};
use std::path::Path;

/// The figures of one method.
#[derive(Default)]
pub struct MethodRow {
    pub name: String,
    pub volume: Confusion,
    pub labels: Confusion,
    pub depth: Errors,
    /// `depth` at the holes where the method's `Vc` shows no surface (the rest take `Dc`).
    pub depth_unguided: Errors,
    pub color: ColorErrors,
}

/// One end-to-end row: means over the test scenes.
pub struct EndToEnd {
    pub name: String,
    pub cd_l1: f64,
    pub c_002: f64,
    pub miou_008: f64,
    pub scenes: usize,
}

pub struct EvalTable {
    pub test_scenes: usize,
    /// The segmentation net's mIoU and accuracy on the test scenes' views around `v0`
    /// (ground-truth color, noisy depth; pixels with a surface).
    pub seg: Option<(f64, f64)>,
    pub rows: Vec<MethodRow>,
    pub end_to_end: Vec<EndToEnd>,
}

fn score_method(
    ctx: &GpuContext,
    ds: &Dataset,
    scenes: &[usize],
    name: &str,
    volume: &dyn VolumeCompleter,
    inpainter: &dyn Inpainter,
    progress: &mut dyn FnMut(),
) -> Result<MethodRow> {
    let mut row = MethodRow {
        name: name.into(),
        ..Default::default()
    };
    let (w, h) = ds.view;
    let n = w * h;
    let cfg = ds.config();
    for &i in scenes {
        let inp = SceneInput::read(ctx, &ds.scenes[i].dir, ds.far)?;
        let vs = ds.volume_sample(i)?;
        let coarse = vs.grid.downsampled(4)?;
        // the volume the pipeline would use (the classical one on its own grid; the net's
        // is always on SSCNet's output grid, so it serves the IoU below as well)
        let grid = crate::complete::stages::volume_grid(&cfg, &inp.p0, &inp.camera)?;
        let gv = volume.complete(ctx, &inp.p0, &inp.depth, &inp.camera, &grid)?;
        // volume IoU on SSCNet's output grid
        let on_coarse = if gv.grid == coarse {
            None
        } else {
            Some(volume.complete(ctx, &inp.p0, &inp.depth, &inp.camera, &coarse)?)
        };
        let scored = on_coarse.as_ref().unwrap_or(&gv);
        if scored.grid == coarse {
            for (t, p) in vs.labels.iter().zip(scored.labels(ctx)?) {
                row.volume.add(*t, p);
            }
        }
        let cloud = GpuCloud::upload(ctx, &inp.p0)?;
        for k in (0..VIEWS).step_by(2) {
            let s = ds.view_sample(i, k, false)?;
            let cam = s.camera;
            let sp = splat(ctx, &cloud, &[cam], &Footprint::default())?;
            let pr = project(ctx, &gv, &[cam], ds.far)?;
            let (sd, sa, so) = sp.buffers(0).expect("one camera");
            let (pd, ps, po) = pr.buffers(0);
            let sv = StepView {
                cam: &cam,
                splat: MapsView {
                    depth: sd,
                    attr: sa,
                    offset: so,
                },
                guide: GuideView {
                    depth: pd,
                    seg: ps,
                    offset: po as u64,
                },
                far: ds.far,
                voxel: gv.grid.voxel_size,
            };
            let holes: Vec<bool> = (0..n).map(|p| s.view.is_hole(p)).collect();
            let fill: Vec<u32> = (0..n)
                .map(|p| (holes[p] && s.gt.fill_label(p) != 0) as u32)
                .collect();
            // depth and color are asked for where a surface is to be judged
            let judged_only = |f: Filled| Filled {
                mask: ctx.upload(&fill),
                ..f
            };
            let f = inpainter.label(ctx, &sv)?;
            let mask: Vec<u32> = ctx.read(&f.mask, n)?;
            let attr: Vec<u32> = ctx.read(&f.attr, n)?;
            for p in (0..n).filter(|&p| holes[p]) {
                let pred = if mask[p] == 1 {
                    unpack_attr(attr[p]).1
                } else {
                    0
                };
                row.labels.add(s.gt.fill_label(p), pred);
            }
            let f = inpainter.depth(ctx, &sv, judged_only(f))?;
            let mask: Vec<u32> = ctx.read(&f.mask, n)?;
            let depth: Vec<f32> = ctx.read(&f.depth, n)?;
            let dc: Vec<f32> = ctx.read_at(pd, po, n)?;
            for p in (0..n).filter(|&p| fill[p] == 1) {
                let d = if mask[p] == 1 { depth[p] } else { 0.0 };
                row.depth.add(d, s.gt.depth[p]);
                if !inputs::shows_surface(dc[p], ds.far) {
                    row.depth_unguided.add(d, s.gt.depth[p]);
                }
            }
            let f = inpainter.color(ctx, &sv, judged_only(f))?;
            let mask: Vec<u32> = ctx.read(&f.mask, n)?;
            let attr: Vec<u32> = ctx.read(&f.attr, n)?;
            let pred: Vec<[f32; 3]> = (0..n)
                .map(|p| {
                    if mask[p] == 1 {
                        unpack_attr(attr[p]).0.map(|c| c as f32 / 255.0)
                    } else {
                        [0.0; 3]
                    }
                })
                .collect();
            let truth: Vec<[f32; 3]> =
                s.gt.rgb
                    .iter()
                    .map(|q| q.map(|c| c as f32 / 255.0))
                    .collect();
            let judged: Vec<bool> = fill.iter().map(|&x| x == 1).collect();
            row.color.add(&pred, &truth, &judged, w, h);
        }
        progress();
    }
    Ok(row)
}

/// End-to-end runs per scene in the table.
const E2E_RUNS: usize = 6;

fn end_to_end(
    ctx: &GpuContext,
    ds: &Dataset,
    scenes: &[usize],
    name: &str,
    stages: &dyn Fn(Option<crate::formats::png::LabelImage>) -> Stages,
    given_labels: bool,
    progress: &mut dyn FnMut(),
) -> Result<EndToEnd> {
    let cfg = ds.config();
    let (mut cd, mut c2, mut miou, mut k) = (0.0, 0.0, 0.0, 0);
    for &i in scenes {
        let inp = SceneInput::read(ctx, &ds.scenes[i].dir, f32::INFINITY)?;
        let st = stages(given_labels.then(|| inp.label.clone()));
        let mut plan = PlannerKind::Greedy.rule(0).expect("greedy is a rule");
        let c = complete::complete(
            ctx,
            &Input {
                rgb: inp.rgb,
                depth: inp.depth,
                camera: inp.camera,
            },
            &st,
            plan.as_mut(),
            &RunOptions {
                config: &cfg,
                max_views: cfg.max_views,
                ground_truth: None,
                keep_images: false,
            },
            |_| {},
        )?;
        let gt = ply::read(&ds.scenes[i].dir.join("gt.ply"))?;
        let m = metrics_eval::evaluate(&c.cloud, &gt, None, Backend::fastest(ctx))?;
        cd += m.cd_l1;
        c2 += m.completeness[0];
        miou += m.iou[4].mean.unwrap_or(0.0);
        k += 1;
        progress();
    }
    let k = k.max(1) as f64;
    Ok(EndToEnd {
        name: name.into(),
        cd_l1: cd / k,
        c_002: c2 / k,
        miou_008: miou / k,
        scenes: scenes.len(),
    })
}

/// The whole table for the weights in `weights_dir` (and `weights_dir/joint` when present);
/// `e2e` test scenes also run end to end.
pub fn run(
    ctx: &GpuContext,
    ds: &Dataset,
    weights_dir: &Path,
    e2e: usize,
    show: bool,
) -> Result<EvalTable> {
    let test = ds.split(Split::Test);
    let w = Weights {
        dir: weights_dir.to_path_buf(),
        size: ds.size,
    };
    let joint = Weights {
        dir: weights_dir.join("joint"),
        size: ds.size,
    };
    let has_joint = joint.missing().len() <= 1; // joint does not train seg
    let methods = 2 + has_joint as usize;
    let n = test.len() * methods + E2E_RUNS * e2e.min(test.len());
    let bar = crate::runloop::bar(n as u64, "evaluating", show);
    let mut tick = || {
        if let Some(b) = &bar {
            b.inc(1)
        }
    };
    let seg = if w.has(NetId::Seg) {
        let s = LearnedSeg::load(ctx, &w)?;
        let views: Vec<(usize, usize)> = test
            .iter()
            .flat_map(|&i| (0..VIEWS).step_by(5).map(move |k| (i, k)))
            .collect();
        let c = seg_confusion(ctx, &s.net, ds, &views)?;
        Some((c.mean_iou(), c.accuracy()))
    } else {
        None
    };
    let mut rows = vec![score_method(
        ctx,
        ds,
        &test,
        "classical",
        &ObservedVolume::default(),
        &crate::complete::stages::GuidedInpaint::default(),
        &mut tick,
    )?];
    let vol = LearnedVolume::load(ctx, &w)?;
    let inp = LearnedInpaint::load(ctx, &w)?;
    rows.push(score_method(
        ctx, ds, &test, "learned", &vol, &inp, &mut tick,
    )?);
    if has_joint {
        let vol = LearnedVolume::load(ctx, &joint)?;
        let inp = LearnedInpaint::load(ctx, &joint)?;
        rows.push(score_method(
            ctx,
            ds,
            &test,
            "learned (joint, PBP)",
            &vol,
            &inp,
            &mut tick,
        )?);
    }
    let mut e = Vec::new();
    if e2e > 0 {
        let scenes = &test[..e2e.min(test.len())];
        let learned = |l: Option<crate::formats::png::LabelImage>| -> Stages {
            Stages {
                segmenter: match l {
                    Some(l) => Box::new(GivenLabels(Some(l))),
                    None => Box::new(LearnedSeg::load(ctx, &w).expect("loaded above")),
                },
                volume: Box::new(LearnedVolume::load(ctx, &w).expect("loaded above")),
                inpainter: Box::new(LearnedInpaint::load(ctx, &w).expect("loaded above")),
                weights: Some(w.dir.display().to_string()),
            }
        };
        let classical_seg = |l: Option<crate::formats::png::LabelImage>| -> Stages {
            let mut s = Stages::classical(l.clone());
            if l.is_none() {
                s.segmenter = Box::new(LearnedSeg::load(ctx, &w).expect("loaded above"));
            }
            s
        };
        // one stage swapped, to see which of them decides the end-to-end result
        let learned_volume_only = |l: Option<crate::formats::png::LabelImage>| -> Stages {
            let mut s = learned(l);
            s.inpainter = Box::new(crate::complete::stages::GuidedInpaint::default());
            s
        };
        let learned_inpaint_only = |l: Option<crate::formats::png::LabelImage>| -> Stages {
            let mut s = learned(l);
            s.volume = Box::new(ObservedVolume::default());
            s
        };
        type MakeStages<'a> = &'a dyn Fn(Option<crate::formats::png::LabelImage>) -> Stages;
        let runs: [(&str, MakeStages, bool); E2E_RUNS] = [
            ("classical, given labels", &classical_seg, true),
            ("learned, given labels", &learned, true),
            (
                "learned volume, classical inpainting, given labels",
                &learned_volume_only,
                true,
            ),
            (
                "classical volume, learned inpainting, given labels",
                &learned_inpaint_only,
                true,
            ),
            ("classical, labels from the seg net", &classical_seg, false),
            ("learned, labels from the seg net", &learned, false),
        ];
        for (name, stages, given) in runs {
            e.push(end_to_end(ctx, ds, scenes, name, stages, given, &mut tick)?);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    Ok(EvalTable {
        test_scenes: test.len(),
        seg,
        rows,
        end_to_end: e,
    })
}

fn pct(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{:.1}", 100.0 * v))
}

impl EvalTable {
    /// The tables as text (IoU and accuracy in percent, depth in m).
    pub fn to_text(&self) -> String {
        let mut s = format!("test split: {} scenes\n", self.test_scenes);
        if let Some((m, a)) = self.seg {
            s += &format!(
                "segmentation net: mIoU {:.1}, pixel accuracy {:.1}\n",
                100.0 * m,
                100.0 * a
            );
        }
        s += "\nTable 5 form (inpainting in the holes; volume: SSCNet voxel IoU)\n";
        s += &format!(
            "{:<22} {:>8} {:>8} {:>9} {:>9} {:>9} {:>8} {:>7} {:>6} {:>8} {:>8}\n",
            "method",
            "lab.acc",
            "lab.IoU",
            "depth.L1",
            "depth.RMS",
            "L1.unguid",
            "rgb.L1",
            "PSNR",
            "SSIM",
            "vol.IoU",
            "vol.cmp"
        );
        for r in &self.rows {
            s += &format!(
                "{:<22} {:>8.1} {:>8.1} {:>9.3} {:>9.3} {:>9.3} {:>8.3} {:>7.2} {:>6.3} {:>8} {:>8}\n",
                r.name,
                100.0 * r.labels.accuracy(),
                100.0 * r.labels.mean_iou(),
                r.depth.l1(),
                r.depth.rmse(),
                r.depth_unguided.l1(),
                r.color.err.l1(),
                r.color.err.psnr(),
                r.color.ssim(),
                pct((r.volume.total() > 0).then(|| r.volume.mean_iou())),
                pct((r.volume.total() > 0).then(|| completion_iou(&r.volume))),
            );
        }
        s += "\nTable 6 form (volume IoU per class, %)\n";
        s += &format!("{:<22}", "method");
        for n in &NAMES[1..] {
            s += &format!(" {:>8}", &n[..n.len().min(8)]);
        }
        s += "\n";
        for r in &self.rows {
            s += &format!("{:<22}", r.name);
            for c in 1..=NUM_CLASSES {
                s += &format!(" {:>8}", pct(r.volume.iou(c)));
            }
            s += "\n";
        }
        if !self.end_to_end.is_empty() {
            s += "\nend to end (cssc complete, greedy planner; means over test scenes)\n";
            s += &format!(
                "{:<38} {:>8} {:>8} {:>10}\n",
                "stages", "cd_l1", "C_0.02", "mIoU_0.08"
            );
            for e in &self.end_to_end {
                s += &format!(
                    "{:<38} {:>8.4} {:>8.2} {:>10.2}\n",
                    e.name, e.cd_l1, e.c_002, e.miou_008
                );
            }
        }
        s
    }

    pub fn to_json(&self) -> Value {
        json!({
            "test_scenes": self.test_scenes,
            "segmentation": self.seg.map(|(m, a)| json!({"miou": m, "accuracy": a})),
            "methods": self.rows.iter().map(|r| json!({
                "name": r.name,
                "label_accuracy": r.labels.accuracy(),
                "label_miou": r.labels.mean_iou(),
                "label_iou": (0..CHANNELS).map(|c| r.labels.iou(c)).collect::<Vec<_>>(),
                "depth_l1_m": r.depth.l1(),
                "depth_rmse_m": r.depth.rmse(),
                "depth_l1_unguided_m": r.depth_unguided.l1(),
                "depth_unguided_share": r.depth_unguided.n as f64 / r.depth.n.max(1) as f64,
                "rgb_l1": r.color.err.l1(),
                "rgb_psnr": r.color.err.psnr(),
                "rgb_ssim": r.color.ssim(),
                "volume_miou": r.volume.mean_iou(),
                "volume_completion_iou": completion_iou(&r.volume),
                "volume_iou": (0..CHANNELS).map(|c| r.volume.iou(c)).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "end_to_end": self.end_to_end.iter().map(|e| json!({
                "stages": e.name, "cd_l1": e.cd_l1, "C_0.02": e.c_002, "miou_0.08": e.miou_008, "scenes": e.scenes,
            })).collect::<Vec<_>>(),
        })
    }
}
