//! Progressive view inpainting: the scheduler of the seed's pipeline.
//!
//! segment -> back-project `P0` -> scene frame and action views -> complete the volume `Vc`
//! -> per step: plan -> splat `P_{i-1}` at `v_i` -> project `Vc` -> inpaint label, depth, color
//! -> back-project the inpainted hole pixels -> merge `P_i = P_{i-1} + P~_i` -> `Area(P_i)` over
//! the 20 action views -> stop test (`Area(P_i) / Area(P_0) < 7%`, the view budget, or a step
//! that adds nothing).
//!
//! Within a step every map stays on the GPU; the host reads back only counts (points added,
//! hole pixels per view), and the step's images when a report wants them. The host waits for
//! the GPU after each stage so that the reported time per stage is that stage's.

pub mod config;
pub mod planner;
pub mod report;
pub mod reward;
pub mod stages;

use crate::camera::{action_intrinsics, Camera, SceneFrame, NUM_ACTIONS};
use crate::cloud::PointCloud;
use crate::formats::png::{DepthImage, RgbImage};
use crate::gpu::GpuContext;
use crate::render::backproject::{backproject, backproject_buffers, RgbdInput};
use crate::render::splat::{self, Footprint, GpuCloud};
use crate::render::ViewMaps;
use crate::volume::project::{self, GpuVolume, ProjMaps, Volume};
use anyhow::{bail, Result};
use config::Config;
use planner::{PlanState, Planner};
use reward::Rewards;
use serde::Serialize;
use stages::{Stages, StepView, CHANNELS};
use std::time::Instant;

/// The RGB-D input with its camera (labels come from the segmentation stage).
pub struct Input {
    pub rgb: RgbImage,
    pub depth: DepthImage,
    pub camera: Camera,
}

/// Ground truth for the rewards: the complete cloud and the maps of the 20 action views at
/// the step resolution (in the scene frame this run derives from `P0`).
pub struct GroundTruth {
    pub cloud: PointCloud,
    pub views: Vec<ViewMaps>,
}

/// Milliseconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    pub splat: f64,
    pub project: f64,
    pub inpaint: f64,
    pub backproject: f64,
    pub merge: f64,
    pub area: f64,
}

impl StageTimes {
    fn add(&mut self, o: &StageTimes) {
        self.splat += o.splat;
        self.project += o.project;
        self.inpaint += o.inpaint;
        self.backproject += o.backproject;
        self.merge += o.merge;
        self.area += o.area;
    }
}

/// A step's images, read back for the report.
pub struct StepImages {
    pub splat: ViewMaps,
    pub guidance: ProjMaps,
    pub inpainted: ViewMaps,
}

#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    pub step: usize,
    /// Action view index (0-based; c1 = 0).
    pub view: usize,
    pub holes_in_view: u64,
    pub points_added: usize,
    pub area: u64,
    pub area_ratio: f64,
    pub rewards: Option<Rewards>,
    pub ms: StageTimes,
}

/// Everything one run produced.
pub struct Completion {
    pub cloud: PointCloud,
    pub input_points: usize,
    /// Input pixels whose depth lay beyond the far plane (ignored).
    pub ignored_far_pixels: usize,
    pub area0: u64,
    pub steps: Vec<StepRecord>,
    pub images: Vec<StepImages>,
    pub stop_reason: String,
    /// Time of the stages before the loop (segment, back-project, volume), ms.
    pub setup_ms: Vec<(String, f64)>,
    pub totals: StageTimes,
    pub planner: String,
    pub stage_names: Vec<(String, String)>,
    pub config: Config,
    pub action_cameras: Vec<Camera>,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The step-view cameras of the scene frame of `p0` seen from `input` (action poses, step
/// intrinsics), and the 20 action views at the area resolution.
pub fn views(cfg: &Config, p0: &PointCloud, input: &Camera) -> Result<(Vec<Camera>, Vec<Camera>)> {
    let (centre, _) = p0
        .bounding_sphere()
        .ok_or_else(|| anyhow::anyhow!("the input cloud is empty"))?;
    let frame = SceneFrame::new(centre, input.position());
    let area = frame.action_cameras(action_intrinsics(cfg.area_size));
    let step = area
        .iter()
        .map(|c| cfg.step.with_pose(c.world_from_camera))
        .collect();
    Ok((step, area))
}

fn read_splat(
    ctx: &GpuContext,
    depth: &wgpu::Buffer,
    attr: &wgpu::Buffer,
    offset: u64,
    cam: &Camera,
) -> Result<ViewMaps> {
    let n = cam.pixels();
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    let (d, a) = (
        ctx.zeroed("read d", n as u64 * 4),
        ctx.zeroed("read a", n as u64 * 4),
    );
    enc.copy_buffer_to_buffer(depth, offset * 4, &d, 0, n as u64 * 4);
    enc.copy_buffer_to_buffer(attr, offset * 4, &a, 0, n as u64 * 4);
    ctx.queue.submit([enc.finish()]);
    let (dv, av): (Vec<f32>, Vec<u32>) = (ctx.read(&d, n)?, ctx.read(&a, n)?);
    Ok(ViewMaps::from_packed(cam.width, cam.height, dv, &av))
}

/// Append `count` packed points of `new` to the resident cloud (GPU copies only).
fn merge(
    ctx: &GpuContext,
    cloud: (&wgpu::Buffer, usize),
    new: (&wgpu::Buffer, usize),
) -> Result<(wgpu::Buffer, usize)> {
    let total = cloud.1 + new.1;
    if total > GpuCloud::chunk_capacity(ctx) {
        bail!(
            "the completed cloud would exceed {} points",
            GpuCloud::chunk_capacity(ctx)
        );
    }
    let out = ctx.zeroed("P", total as u64 * 16);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    if cloud.1 > 0 {
        enc.copy_buffer_to_buffer(cloud.0, 0, &out, 0, cloud.1 as u64 * 16);
    }
    if new.1 > 0 {
        enc.copy_buffer_to_buffer(new.0, 0, &out, cloud.1 as u64 * 16, new.1 as u64 * 16);
    }
    ctx.queue.submit([enc.finish()]);
    Ok((out, total))
}

/// How one run goes: sizes, view budget, ground truth for the rewards, whether to keep images.
pub struct RunOptions<'a> {
    pub config: &'a Config,
    pub max_views: usize,
    pub ground_truth: Option<&'a GroundTruth>,
    pub keep_images: bool,
}

/// Run the method on `input` (see the module docs).
pub fn complete(
    ctx: &GpuContext,
    input: &Input,
    stages: &Stages,
    planner: &mut dyn Planner,
    opts: &RunOptions,
    mut progress: impl FnMut(&StepRecord),
) -> Result<Completion> {
    let (cfg, max_views, gt, keep_images) = (
        opts.config,
        opts.max_views,
        opts.ground_truth,
        opts.keep_images,
    );
    let cam = &input.camera;
    let mut setup = Vec::new();
    let t = Instant::now();
    let labels = stages.segmenter.segment(&input.rgb, &input.depth)?;
    setup.push(("segment".to_string(), ms(t)));
    let t = Instant::now();
    // Depths beyond the far plane (the seed's 6 m frustum) are treated as missing.
    let mut depth = input.depth.clone();
    let beyond = depth
        .data
        .iter_mut()
        .filter(|d| **d > cfg.far)
        .map(|d| *d = 0.0)
        .count();
    let rgbd = RgbdInput {
        depth: &depth,
        rgb: Some(&input.rgb),
        label: Some(&labels),
        mask: None,
    };
    let p0 = backproject(ctx, &rgbd, cam)?;
    setup.push(("backproject input".to_string(), ms(t)));
    if p0.is_empty() {
        if beyond > 0 {
            bail!(
                "every depth lies beyond the {} m far plane: nothing to complete",
                cfg.far
            );
        }
        bail!("the depth image has no valid pixel: nothing to complete");
    }
    let (step_cams, area_cams) = views(cfg, &p0, cam)?;
    let t = Instant::now();
    let grid = stages::volume_grid(cfg, &p0, cam)?;
    let (v, s) = stages.volume.complete(ctx, &p0, &depth, cam, &grid)?;
    let vc = GpuVolume::upload(
        ctx,
        &Volume {
            grid: &grid,
            v: &v,
            s: &s,
            channels: CHANNELS,
        },
    )?;
    setup.push(("complete volume".to_string(), ms(t)));
    let fp = Footprint::default();
    let packed = p0.packed();
    let mut cloud = (ctx.upload("P0", &packed), p0.len());
    let area_of = |c: &(wgpu::Buffer, usize)| -> Result<Vec<u64>> {
        let g = GpuCloud::from_buffer(ctx, c.0.clone(), c.1)?;
        splat::splat(ctx, &g, &area_cams, &fp)?.hole_counts(ctx)
    };
    let t = Instant::now();
    let mut holes = area_of(&cloud)?;
    let area0: u64 = holes.iter().sum();
    setup.push(("area of P0".to_string(), ms(t)));
    let mut used: Vec<usize> = Vec::new();
    let mut steps = Vec::new();
    let mut images = Vec::new();
    let mut totals = StageTimes::default();
    let mut area = area0;
    let budget = max_views.min(NUM_ACTIONS);
    let stop_reason = loop {
        if area0 == 0 {
            break "the input leaves no hole in the action views".to_string();
        }
        if (area as f64) / (area0 as f64) < cfg.stop_ratio {
            break format!("hole area below {:.0}% of Area(P0)", cfg.stop_ratio * 100.0);
        }
        if used.len() >= budget {
            break format!("view budget of {budget} reached");
        }
        let Some(view) = planner.next(&PlanState {
            holes: &holes,
            used: &used,
            step: used.len(),
        }) else {
            break "the planner has no view left".to_string();
        };
        used.push(view);
        let vcam = &step_cams[view];
        let mut times = StageTimes::default();
        let t = Instant::now();
        let g = GpuCloud::from_buffer(ctx, cloud.0.clone(), cloud.1)?;
        let sp = splat::splat(ctx, &g, std::slice::from_ref(vcam), &fp)?;
        let (sd, sa, soff) = sp
            .buffers(0)
            .ok_or_else(|| anyhow::anyhow!("step view too large for one z-buffer"))?;
        let holes_in_view = sp.hole_counts(ctx)?[0];
        ctx.wait()?;
        times.splat = ms(t);
        let t = Instant::now();
        let guide = project::project(ctx, &vc, std::slice::from_ref(vcam), cfg.far)?;
        let (dc, sc, _) = guide.buffers(0);
        ctx.wait()?;
        times.project = ms(t);
        let t = Instant::now();
        let sv = StepView {
            cam: vcam,
            splat_depth: sd,
            splat_attr: sa,
            splat_offset: soff,
            dc,
            sc,
            far: cfg.far,
            voxel: grid.voxel_size,
        };
        let f = stages.inpainter.label(ctx, &sv)?;
        let f = stages.inpainter.depth(ctx, &sv, f)?;
        let f = stages.inpainter.color(ctx, &sv, f)?;
        ctx.wait()?;
        times.inpaint = ms(t);
        let t = Instant::now();
        let (new_pts, added) = backproject_buffers(ctx, &f.depth, &f.attr, Some(&f.mask), vcam)?;
        times.backproject = ms(t);
        let t = Instant::now();
        let need_points = gt.is_some();
        let new_cloud = if need_points && added > 0 {
            PointCloud::from_packed(&ctx.read::<[u32; 4]>(&new_pts, added)?)
        } else {
            PointCloud::default()
        };
        cloud = merge(ctx, (&cloud.0, cloud.1), (&new_pts, added))?;
        ctx.wait()?;
        times.merge = ms(t);
        let t = Instant::now();
        let prev_area = area;
        holes = area_of(&cloud)?;
        area = holes.iter().sum();
        times.area = ms(t);
        let ratio = area as f64 / area0 as f64;
        let terminal = ratio < cfg.stop_ratio;
        // Host copies of this step's maps, only for the rewards and the report.
        let (splat_maps, inpainted) = if keep_images || gt.is_some() {
            (
                Some(read_splat(ctx, sd, sa, soff, vcam)?),
                Some(read_splat(ctx, &f.depth, &f.attr, 0, vcam)?),
            )
        } else {
            (None, None)
        };
        let rewards = match gt {
            Some(gt) => {
                let splat_maps = splat_maps.as_ref().unwrap();
                let hole_mask: Vec<bool> =
                    (0..vcam.pixels()).map(|i| splat_maps.is_hole(i)).collect();
                let mut filled = inpainted.clone().unwrap();
                let mask: Vec<u32> = ctx.read(&f.mask, vcam.pixels())?;
                for i in 0..vcam.pixels() {
                    if hole_mask[i] && mask[i] == 0 {
                        filled.depth[i] = 0.0;
                        filled.rgb[i] = [0; 3];
                        filled.label[i] = 0;
                    }
                }
                let acc = reward::r_acc(&filled, &gt.views[view], &hole_mask);
                let hole = reward::r_hole(prev_area, area, area0, terminal);
                let pcacc = reward::r_pcacc(ctx, &new_cloud, &gt.cloud)?;
                Some(Rewards {
                    acc,
                    hole,
                    pcacc,
                    total: reward::total(acc, pcacc, hole),
                })
            }
            None => None,
        };
        if keep_images {
            images.push(StepImages {
                splat: splat_maps.unwrap(),
                guidance: guide.read(ctx)?.remove(0),
                inpainted: inpainted.unwrap(),
            });
        }
        totals.add(&times);
        let rec = StepRecord {
            step: steps.len() + 1,
            view,
            holes_in_view,
            points_added: added,
            area,
            area_ratio: ratio,
            rewards,
            ms: times,
        };
        progress(&rec);
        steps.push(rec);
        if added == 0 && planner.name().starts_with("greedy") {
            break "the greediest view could not be filled (no guidance there)".to_string();
        }
    };
    let packed: Vec<[u32; 4]> = ctx.read(&cloud.0, cloud.1)?;
    let mut out = PointCloud::from_packed(&packed);
    out.has_labels = true;
    Ok(Completion {
        cloud: out,
        input_points: p0.len(),
        ignored_far_pixels: beyond,
        area0,
        steps,
        images,
        stop_reason,
        setup_ms: setup,
        totals,
        planner: planner.name(),
        stage_names: vec![
            ("segmenter".into(), stages.segmenter.name()),
            ("volume".into(), stages.volume.name()),
            ("inpainter".into(), stages.inpainter.name()),
        ],
        config: cfg.clone(),
        action_cameras: step_cams,
    })
}
