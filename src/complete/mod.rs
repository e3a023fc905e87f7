//! Progressive view inpainting: the scheduler of the seed's pipeline.
//!
//! segment -> back-project `P0` -> scene frame and action views -> complete the volume `Vc`
//! -> per step: plan -> splat `P_{i-1}` at `v_i` -> project `Vc` -> inpaint label, depth, color
//! -> back-project the inpainted hole pixels -> merge `P_i = P_{i-1} + P~_i` -> `Area(P_i)` over
//! the 20 action views -> stop test (`Area(P_i) / Area(P_0) < 7%`, the view budget, or a step
//! that adds nothing).
//!
//! `Area(P)` counts the recoverable holes only: the hole pixels where `Vc` shows a surface inside
//! the input camera's frustum between [`NEAR`] and the far plane, the region the ground truth
//! covers ([`Region`]); a hole that looks past it, or through it at nothing, can never be
//! filled. The counts of all holes go beside (`area_all`).
//!
//! Within a step every map stays on the GPU; the host reads back only counts (points added,
//! hole pixels per view), and the step's images when a report wants them. The host waits for
//! the GPU after each stage so that the reported time per stage is that stage's.

pub mod config;
pub mod fuse;
pub mod learned;
pub mod planner;
pub mod report;
pub mod report_page;
pub mod reward;
pub mod stages;
pub mod stages_cpu;

use crate::camera::{action_intrinsics, Camera, SceneFrame, NUM_ACTIONS};
use crate::cloud::PointCloud;
use crate::eval::knn::Nearest;
use crate::eval::{knn_cpu, Backend};
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::{GpuBuffer, GpuContext};
use crate::labels::PREVIEW_MIN_MASS;
use crate::render::backproject::{backproject, backproject_buffers, RgbdInput};
use crate::render::coverage::Coverage;
use crate::render::region::{holes_in, Holes, Region};
use crate::render::splat::{self, Footprint, GpuCloud};
use crate::render::ViewMaps;
use crate::scene::analytic::{self, BoxScene};
use crate::volume::project::{self, GpuVolume, Preview, ProjMaps};
use anyhow::{anyhow, bail, Result};
use config::Config;
use planner::{PlanState, Planner};
use reward::Rewards;
use serde::Serialize;
use stages::{Filled, GuideView, MapsView, Stages, StepView};
use std::sync::OnceLock;
use std::time::Instant;

/// The near plane of the frustum the ground truth is cut to (metres; the far plane is the
/// config's): with it, where holes can be recovered ([`Region`]).
pub const NEAR: f32 = 0.1;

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
    /// The kd-tree over `cloud` for R_pcacc's nearest points on a CPU adapter, built at its
    /// first use and queried at every step.
    tree: OnceLock<knn_cpu::Tree>,
}

impl GroundTruth {
    pub fn new(cloud: PointCloud, views: Vec<ViewMaps>) -> Self {
        GroundTruth {
            cloud,
            views,
            tree: OnceLock::new(),
        }
    }

    /// The nearest ground-truth point to each of `queries`, by the faster backend on `ctx`
    /// (eval::Backend::fastest; the kd-tree built once per ground truth).
    pub fn nearest(&self, ctx: &GpuContext, queries: &[[f32; 3]]) -> Result<Nearest> {
        match Backend::fastest(ctx) {
            Backend::Cpu => {
                let tree = match self.tree.get() {
                    Some(t) => t,
                    None => {
                        let t = knn_cpu::Tree::new(&self.cloud.positions)?;
                        self.tree.get_or_init(|| t)
                    }
                };
                tree.nearest(queries)
            }
            gpu => gpu.nearest(&self.cloud.positions, queries),
        }
    }

    /// `--gt-dir GT`: `GT/gt.ply` and `GT/views/cNN_{rgb,depth,label}.png` at the step
    /// resolution (SPEC.md).
    pub fn load(dir: &std::path::Path, cfg: &Config) -> Result<GroundTruth> {
        let cloud = crate::formats::ply::read(&dir.join("gt.ply"))?;
        let mut views = Vec::new();
        for k in 1..=20 {
            let p = |s: &str| dir.join("views").join(format!("c{k:02}_{s}.png"));
            let rgb = crate::formats::png::read_rgb(&p("rgb"))?;
            let depth = crate::formats::png::read_depth(&p("depth"), 1000.0)?;
            let label = crate::formats::png::read_label(&p("label"))?;
            if (depth.width, depth.height) != (cfg.step.width, cfg.step.height) {
                bail!(
                    "{}: is {}x{}, the step views are {}x{}",
                    p("depth").display(),
                    depth.width,
                    depth.height,
                    cfg.step.width,
                    cfg.step.height
                );
            }
            views.push(ViewMaps {
                width: depth.width,
                height: depth.height,
                depth: depth.data,
                rgb: rgb.data,
                label: label.data,
            });
        }
        Ok(GroundTruth::new(cloud, views))
    }
}

/// A scene with exact ground truth as one completion case: the input view (6 m far plane, its
/// exact labels), `P0`, and the ground truth for the rewards and the metrics.
pub struct SceneCase {
    pub input: Input,
    pub labels: LabelImage,
    pub p0: PointCloud,
    pub gt: GroundTruth,
}

impl SceneCase {
    /// `scene` seen from `camera`; `gt_points` surface samples (seed `gt_seed`) cut to the
    /// frustum, and the action views' maps in the scene frame the method derives from `P0`.
    pub fn new(
        ctx: &GpuContext,
        scene: &BoxScene,
        camera: Camera,
        cfg: &Config,
        gt_points: usize,
        gt_seed: u64,
    ) -> Result<Self> {
        let m = scene.render(&camera, 6.0);
        let input = Input {
            rgb: m.rgb_image(),
            depth: m.depth_image(),
            camera,
        };
        let labels = m.label_image();
        let p0 = backproject(
            ctx,
            &RgbdInput {
                depth: &input.depth,
                rgb: Some(&input.rgb),
                label: Some(&labels),
                mask: None,
            },
            &camera,
        )?;
        let (cams, _) = views(cfg, &p0, &camera)?;
        let gt = GroundTruth::new(
            analytic::ground_truth(scene, &camera, gt_points, gt_seed),
            cams.iter().map(|c| scene.render(c, 10.0)).collect(),
        );
        Ok(SceneCase {
            input,
            labels,
            p0,
            gt,
        })
    }
}

/// Why a run stopped (`report.json`'s `stop_reason` is its text, `stop` its code).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StopReason {
    /// `Area(P_0)` is zero: nothing to fill.
    NoHoles,
    /// `Area(P_i) / Area(P_0)` fell below this ratio (the seed's 7% test).
    AreaBelow(f64),
    /// This many views were used (`--max-views`, the config's budget, or all 20).
    Budget(usize),
    /// The planner had no view left to offer.
    NoViewLeft,
    /// The greedy planner's best view added no point, so no other view will.
    NothingFilled,
}

impl StopReason {
    /// A short machine-readable code.
    pub fn code(self) -> &'static str {
        match self {
            StopReason::NoHoles => "no_holes",
            StopReason::AreaBelow(_) => "area",
            StopReason::Budget(_) => "budget",
            StopReason::NoViewLeft => "no_view_left",
            StopReason::NothingFilled => "nothing_filled",
        }
    }

    /// Whether the seed's stop test (the hole area) ended the run.
    pub fn by_area(self) -> bool {
        matches!(self, StopReason::AreaBelow(_) | StopReason::NoHoles)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            StopReason::NoHoles => write!(f, "the input leaves no hole in the action views"),
            StopReason::AreaBelow(r) => write!(f, "hole area below {:.0}% of Area(P0)", r * 100.0),
            StopReason::Budget(n) => write!(f, "view budget of {n} reached"),
            StopReason::NoViewLeft => write!(f, "the planner has no view left"),
            StopReason::NothingFilled => write!(
                f,
                "the greediest view could not be filled (no guidance there)"
            ),
        }
    }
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
    pub(crate) fn add(&mut self, o: &StageTimes) {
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
    /// Per pixel of the step's view, whether a hole there can be recovered ([`recoverable_mask`]).
    pub recoverable: Vec<bool>,
    pub guidance: Preview,
    pub inpainted: ViewMaps,
}

#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    pub step: usize,
    /// Action view index (0-based; c1 = 0).
    pub view: usize,
    /// Hole pixels of the step's view before the step, and (where the run keeps its images)
    /// how many of them are recoverable.
    pub holes_in_view: u64,
    pub recoverable_in_view: Option<u64>,
    pub points_added: usize,
    /// `Area^h(P_i)`: recoverable holes summed over the 20 action views, and its share of
    /// `Area^h(P_0)`.
    pub area: u64,
    pub area_ratio: f64,
    /// All holes summed over the action views, recoverable or not.
    pub area_all: u64,
    pub rewards: Option<Rewards>,
    pub ms: StageTimes,
    /// Device time per stage (timestamp queries), only under `CSSC_PROFILE`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_ms: Option<StageTimes>,
}

/// Everything one run produced.
pub struct Completion {
    pub cloud: PointCloud,
    pub input_points: usize,
    /// Input pixels whose depth lay beyond the far plane (ignored).
    pub ignored_far_pixels: usize,
    /// `Area^h(P_0)`: the recoverable holes of the input over the action views; all of them.
    pub area0: u64,
    pub area0_all: u64,
    pub steps: Vec<StepRecord>,
    pub images: Vec<StepImages>,
    pub stop_reason: StopReason,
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

/// The start of a timed stage: host clock and, under `CSSC_PROFILE`, the device clock.
struct Lap(Instant, Option<f64>);

impl Lap {
    fn start() -> Lap {
        Lap(Instant::now(), crate::gpu::launch::device_clock_ms())
    }

    /// Host and device milliseconds since the start (device 0 when not measured).
    fn end(&self) -> (f64, f64) {
        let dev = match (self.1, crate::gpu::launch::device_clock_ms()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        };
        (ms(self.0), dev)
    }
}

/// The step-view cameras of the scene frame of `p0` seen from `input` (action poses, step
/// intrinsics), and the 20 action views at the area resolution.
pub fn views(cfg: &Config, p0: &PointCloud, input: &Camera) -> Result<(Vec<Camera>, Vec<Camera>)> {
    let (centre, _) = p0
        .bounding_sphere()
        .ok_or_else(|| anyhow!("the input cloud is empty"))?;
    let frame = SceneFrame::new(centre, input.position());
    let area = frame.action_cameras(action_intrinsics(cfg.area_size));
    let step = area
        .iter()
        .map(|c| cfg.step.with_pose(c.world_from_camera))
        .collect();
    Ok((step, area))
}

/// Per action view and pixel, whether a hole there can be recovered ([`recoverable_mask`]).
fn recoverable_masks(
    ctx: &GpuContext,
    vc: &GpuVolume,
    cams: &[Camera],
    region: &Region,
    far: f32,
) -> Result<Vec<Vec<bool>>> {
    let maps = project::project(ctx, vc, cams, far)?.read(ctx)?;
    Ok(cams
        .iter()
        .zip(&maps)
        .map(|(c, m)| recoverable_mask(region, c, m, far))
        .collect())
}

/// Per pixel of `cam`, whether a hole there can be recovered: `Vc` projected into the view
/// (`m`) shows a surface there (the fill rule's least mass, [`PREVIEW_MIN_MASS`]) inside
/// `region`.
fn recoverable_mask(region: &Region, cam: &Camera, m: &ProjMaps, far: f32) -> Vec<bool> {
    let channels = m.seg.len() / m.depth.len().max(1);
    region.surface_mask(cam, &m.depth, &m.seg, channels, far, PREVIEW_MIN_MASS)
}

/// The confidences of the points a step's back-projection emitted: the filled pixels'
/// ([`Filled::confidence`]) that it selects (finite depth above 0, masked), in its row-major
/// order.
fn emitted_confidence(ctx: &GpuContext, f: &Filled, n: usize, added: usize) -> Result<Vec<f32>> {
    if added == 0 {
        return Ok(Vec::new());
    }
    let depth: Vec<f32> = ctx.read(&f.depth, n)?;
    let mask: Vec<u32> = ctx.read(&f.mask, n)?;
    let conf: Vec<f32> = ctx.read(&f.confidence, n)?;
    let out: Vec<f32> = (0..n)
        .filter(|&i| depth[i].is_finite() && depth[i] > 0.0 && mask[i] != 0)
        .map(|i| conf[i].clamp(0.0, 1.0))
        .collect();
    if out.len() != added {
        bail!(
            "{} filled pixels selected on the host, {added} points back-projected",
            out.len()
        );
    }
    Ok(out)
}

/// Host copy of one view's maps.
fn read_maps(ctx: &GpuContext, m: MapsView, cam: &Camera) -> Result<ViewMaps> {
    let (n, at) = (cam.pixels(), m.offset as usize);
    let depth = ctx.read_at(m.depth, at, n)?;
    let attr: Vec<u32> = ctx.read_at(m.attr, at, n)?;
    Ok(ViewMaps::from_packed(cam.width, cam.height, depth, &attr))
}

/// The cloud `P_i` resident on the GPU as packed points (in chunks of one binding each), and
/// where only hole counts are wanted, its coverage of the action views, which each step
/// updates with the points it merged instead of covering the whole cloud again.
struct Resident {
    cloud: GpuCloud,
    coverage: Option<Coverage>,
}

impl Resident {
    fn new(cloud: GpuCloud) -> Self {
        Resident {
            cloud,
            coverage: None,
        }
    }

    fn splat(
        &self,
        ctx: &GpuContext,
        cams: &[Camera],
        recoverable: Option<&[Vec<bool>]>,
    ) -> Result<splat::SplatResult> {
        splat::splat_in(ctx, &self.cloud, cams, &Footprint::default(), recoverable)
    }

    /// `Area(P)` at the action views `cams` (the same at every call): the splat with its maps
    /// where `maps` (the agents' input), else the counts alone (the coverage, kept up to date).
    /// Holes are counted all and recoverable (those `recoverable` marks, per camera).
    fn area(
        &mut self,
        ctx: &GpuContext,
        cams: &[Camera],
        recoverable: &[Vec<bool>],
        maps: bool,
    ) -> Result<(Option<splat::SplatResult>, Holes)> {
        if maps {
            let sp = self.splat(ctx, cams, Some(recoverable))?;
            let holes = sp.holes(ctx)?;
            Ok((Some(sp), holes))
        } else {
            let coverage = match &mut self.coverage {
                Some(c) => c,
                None => self.coverage.insert(
                    Coverage::new(ctx, cams, &Footprint::default())?
                        .with_recoverable(ctx, Some(recoverable))?,
                ),
            };
            Ok((None, coverage.update(ctx, &self.cloud)?))
        }
    }

    /// `P_i = P_{i-1} + P~_i`: append `count` packed points of `new` (GPU copies only).
    fn merge(&mut self, ctx: &GpuContext, new: &GpuBuffer, count: usize) -> Result<()> {
        self.cloud.append(ctx, new, count)
    }
}

/// How one run goes: sizes, view budget, ground truth for the rewards, whether to keep images.
#[derive(Clone, Copy)]
pub struct RunOptions<'a> {
    pub config: &'a Config,
    pub max_views: usize,
    pub ground_truth: Option<&'a GroundTruth>,
    pub keep_images: bool,
}

/// The per-scene work before the first step (segment, back-project `P0`, the scene frame and
/// action views, `Vc`): what every episode of the agent's environment on a scene reuses.
pub struct Prepared {
    p0: PointCloud,
    step_cams: Vec<Camera>,
    area_cams: Vec<Camera>,
    /// Where the ground truth can be: the input camera's frustum from [`NEAR`] to the far plane.
    region: Region,
    /// Per action view and pixel, whether a hole there can be recovered: `Vc` shows a surface
    /// inside `region` ([`Region::surface_mask`]).
    recoverable: Vec<Vec<bool>>,
    vc: GpuVolume,
    ignored_far_pixels: usize,
    setup_ms: Vec<(String, f64)>,
}

/// The state of one run between steps (public for the agent's environment, which steps it
/// view by view).
pub struct Run<'a> {
    ctx: &'a GpuContext,
    stages: &'a Stages,
    opts: RunOptions<'a>,
    prep: &'a Prepared,
    cloud: Resident,
    /// The splat of `P_i` at the 20 action views (what an agent sees), kept where the run was
    /// begun with `area_maps`; otherwise only its hole counts are made.
    area_splat: Option<splat::SplatResult>,
    /// Hole pixels per action view, all and recoverable.
    holes: Holes,
    /// `Area^h(P_0)`, `Area^h(P_i)`: the recoverable holes summed over the action views.
    area0: u64,
    area: u64,
    /// The same over all holes.
    area0_all: u64,
    area_all: u64,
    used: Vec<usize>,
    steps: Vec<StepRecord>,
    images: Vec<StepImages>,
    totals: StageTimes,
    setup_ms: Vec<(String, f64)>,
    /// Per point added so far, the class probability of the pixel it came from.
    confidence: Vec<f32>,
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
    let prep = prepare(ctx, input, stages, opts.config)?;
    let mut run = Run::begin(ctx, stages, &prep, *opts, planner.needs_maps())?;
    let stop_reason = loop {
        if let Some(reason) = run.stop_test() {
            break reason;
        }
        let Some(view) = planner.next(&run.state())? else {
            break StopReason::NoViewLeft;
        };
        let rec = run.step(view)?;
        progress(&rec);
        if let Some(reason) = planner.done(&rec) {
            break reason;
        }
    };
    run.finish(stop_reason, planner.name())
}

/// Segment, back-project `P0`, the scene frame and action views, `Vc`.
pub fn prepare(ctx: &GpuContext, input: &Input, stages: &Stages, cfg: &Config) -> Result<Prepared> {
    let cam = &input.camera;
    let mut setup_ms = Vec::new();
    let mut timed = |name: &str, t: Instant| setup_ms.push((name.to_string(), ms(t)));
    let t = Instant::now();
    let labels = stages.segmenter.segment(&input.rgb, &input.depth)?;
    timed("segment", t);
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
    timed("backproject input", t);
    if p0.is_empty() && beyond > 0 {
        bail!(
            "every depth lies beyond the {} m far plane: nothing to complete",
            cfg.far
        );
    }
    if p0.is_empty() {
        bail!("the depth image has no valid pixel: nothing to complete");
    }
    let (step_cams, area_cams) = views(cfg, &p0, cam)?;
    let t = Instant::now();
    let grid = stages::volume_grid(cfg, &p0, cam)?;
    let vc = stages.volume.complete(ctx, &p0, &depth, cam, &grid)?;
    ctx.wait()?;
    timed("complete volume", t);
    let t = Instant::now();
    let region = Region::frustum(cam, NEAR, cfg.far);
    let recoverable = recoverable_masks(ctx, &vc, &area_cams, &region, cfg.far)?;
    timed("recoverable holes", t);
    Ok(Prepared {
        p0,
        step_cams,
        area_cams,
        region,
        recoverable,
        vc,
        ignored_far_pixels: beyond,
        setup_ms,
    })
}

impl<'a> Run<'a> {
    /// A run from `prep`: `P0` uploaded, `Area(P0)` measured. With `area_maps` every step
    /// keeps the splat of the action views (the agents' input, [`PlanState::area`]), else it
    /// counts their holes only (far cheaper).
    pub fn begin(
        ctx: &'a GpuContext,
        stages: &'a Stages,
        prep: &'a Prepared,
        opts: RunOptions<'a>,
        area_maps: bool,
    ) -> Result<Self> {
        let mut cloud = Resident::new(GpuCloud::upload(ctx, &prep.p0)?);
        let t = Instant::now();
        let (area_splat, holes) = cloud.area(ctx, &prep.area_cams, &prep.recoverable, area_maps)?;
        let mut setup_ms = prep.setup_ms.clone();
        setup_ms.push(("area of P0".into(), ms(t)));
        let (area0_all, area0) = holes.area();
        Ok(Run {
            ctx,
            stages,
            opts,
            prep,
            cloud,
            area_splat,
            holes,
            area0,
            area: area0,
            area0_all,
            area_all: area0_all,
            used: Vec::new(),
            steps: Vec::new(),
            images: Vec::new(),
            totals: StageTimes::default(),
            setup_ms,
            confidence: Vec::new(),
        })
    }

    /// What the planner sees now.
    pub fn state(&self) -> PlanState<'_> {
        PlanState {
            holes: &self.holes.recoverable,
            used: &self.used,
            step: self.used.len(),
            area: self.area_splat.as_ref().map(|sp| (self.ctx, sp)),
        }
    }

    pub fn ctx(&self) -> &'a GpuContext {
        self.ctx
    }

    /// `Area(P_i)`, `Area(P_0)`.
    pub fn areas(&self) -> (u64, u64) {
        (self.area, self.area0)
    }

    /// Why the run stops before planning another step, if it does.
    pub fn stop_test(&self) -> Option<StopReason> {
        let cfg = self.opts.config;
        let budget = self.opts.max_views.min(NUM_ACTIONS);
        if self.area0 == 0 {
            Some(StopReason::NoHoles)
        } else if (self.area as f64) / (self.area0 as f64) < cfg.stop_ratio {
            Some(StopReason::AreaBelow(cfg.stop_ratio))
        } else if self.used.len() >= budget {
            Some(StopReason::Budget(budget))
        } else {
            None
        }
    }

    /// One step at action view `view`: splat -> project -> inpaint -> back-project -> merge
    /// -> `Area(P_i)` -> rewards; the host waits after each stage to time it. The record is
    /// kept for the report and returned.
    pub fn step(&mut self, view: usize) -> Result<StepRecord> {
        let (ctx, cfg) = (self.ctx, self.opts.config);
        if view >= NUM_ACTIONS {
            bail!("there is no action view c{}", view + 1);
        }
        if self.used.contains(&view) {
            bail!("view c{} is used already", view + 1);
        }
        self.used.push(view);
        let vcam = &self.prep.step_cams[view];
        let mut times = StageTimes::default();
        let mut dev = StageTimes::default();
        let t = Lap::start();
        let sp = self.cloud.splat(ctx, std::slice::from_ref(vcam), None)?;
        let (depth, attr, offset) = sp
            .buffers(0)
            .ok_or_else(|| anyhow!("step view too large for one z-buffer"))?;
        let splat = MapsView {
            depth,
            attr,
            offset,
        };
        let holes_in_view = sp.hole_counts(ctx)?[0];
        (times.splat, dev.splat) = t.end();
        let t = Lap::start();
        let guide = project::project(ctx, &self.prep.vc, std::slice::from_ref(vcam), cfg.far)?;
        let (gd, gs, goff) = guide.buffers(0);
        ctx.wait()?;
        (times.project, dev.project) = t.end();
        let t = Lap::start();
        let sv = StepView {
            cam: vcam,
            splat,
            guide: GuideView {
                depth: gd,
                seg: gs,
                offset: goff as u64,
            },
            far: cfg.far,
            voxel: self.prep.vc.grid.voxel_size,
        };
        let inp = &self.stages.inpainter;
        let f = inp.label(ctx, &sv)?;
        let f = inp.depth(ctx, &sv, f)?;
        let f = inp.color(ctx, &sv, f)?;
        ctx.wait()?;
        (times.inpaint, dev.inpaint) = t.end();
        let t = Lap::start();
        let (new_pts, added) = backproject_buffers(ctx, &f.depth, &f.attr, Some(&f.mask), vcam)?;
        self.confidence
            .extend(emitted_confidence(ctx, &f, vcam.pixels(), added)?);
        (times.backproject, dev.backproject) = t.end();
        let t = Lap::start();
        let gt = self.opts.ground_truth;
        let new_cloud = match gt {
            Some(_) if added > 0 => {
                PointCloud::from_packed(&ctx.read::<[u32; 4]>(&new_pts, added)?)
            }
            _ => PointCloud::default(),
        };
        self.cloud.merge(ctx, &new_pts, added)?;
        ctx.wait()?;
        (times.merge, dev.merge) = t.end();
        let t = Lap::start();
        let prev_area = self.area;
        let maps = self.area_splat.is_some();
        (self.area_splat, self.holes) =
            self.cloud
                .area(ctx, &self.prep.area_cams, &self.prep.recoverable, maps)?;
        (self.area_all, self.area) = self.holes.area();
        (times.area, dev.area) = t.end();
        let ratio = self.area as f64 / self.area0 as f64;
        // Host copies of this step's maps, only for the rewards and the report.
        let mut recoverable_in_view = None;
        let rewards = if self.opts.keep_images || gt.is_some() {
            let splat_maps = read_maps(ctx, sv.splat, vcam)?;
            let inpainted = read_maps(ctx, f.maps(), vcam)?;
            let rewards = match gt {
                Some(gt) => {
                    let terminal = ratio < cfg.stop_ratio;
                    let hole = reward::r_hole(prev_area, self.area, self.area0, terminal);
                    Some(self.rewards(gt, view, &splat_maps, &inpainted, &f, &new_cloud, hole)?)
                }
                None => None,
            };
            if self.opts.keep_images {
                let proj = guide.read(ctx)?.remove(0);
                let mask = recoverable_mask(&self.prep.region, vcam, &proj, cfg.far);
                recoverable_in_view = Some(holes_in(&mask, &splat_maps));
                self.images.push(StepImages {
                    recoverable: mask,
                    splat: splat_maps,
                    guidance: guide.read_previews(ctx)?.remove(0),
                    inpainted,
                });
            }
            rewards
        } else {
            None
        };
        self.totals.add(&times);
        let rec = StepRecord {
            step: self.steps.len() + 1,
            view,
            holes_in_view,
            recoverable_in_view,
            points_added: added,
            area: self.area,
            area_ratio: ratio,
            area_all: self.area_all,
            rewards,
            ms: times,
            device_ms: crate::gpu::launch::device_clock_ms().map(|_| dev),
        };
        self.steps.push(rec.clone());
        Ok(rec)
    }

    /// The step's rewards against ground truth: an unfilled hole counts as empty.
    #[allow(clippy::too_many_arguments)]
    fn rewards(
        &self,
        gt: &GroundTruth,
        view: usize,
        splat: &ViewMaps,
        inpainted: &ViewMaps,
        f: &Filled,
        new_cloud: &PointCloud,
        hole: f64,
    ) -> Result<Rewards> {
        let n = splat.depth.len();
        let hole_mask: Vec<bool> = (0..n).map(|i| splat.is_hole(i)).collect();
        let mask: Vec<u32> = self.ctx.read(&f.mask, n)?;
        let mut filled = inpainted.clone();
        for i in (0..n).filter(|&i| hole_mask[i] && mask[i] == 0) {
            filled.depth[i] = 0.0;
            filled.rgb[i] = [0; 3];
            filled.label[i] = 0;
        }
        let acc = reward::r_acc(&filled, &gt.views[view], &hole_mask);
        let pcacc = reward::r_pcacc(self.ctx, new_cloud, gt)?;
        Ok(Rewards {
            acc,
            hole,
            pcacc,
            total: reward::total(acc, pcacc, hole),
        })
    }

    pub fn finish(self, stop_reason: StopReason, planner: String) -> Result<Completion> {
        let packed: Vec<[u32; 4]> = self.cloud.cloud.read(self.ctx)?;
        let mut cloud = PointCloud::from_packed(&packed);
        cloud.has_labels = true;
        // which points are real: P0's observed (source 0, confidence 1), then each step's
        let n0 = self.prep.p0.len();
        cloud.source = vec![0; n0];
        for s in &self.steps {
            cloud
                .source
                .extend(std::iter::repeat_n(s.step.min(255) as u8, s.points_added));
        }
        cloud.confidence = vec![1.0; n0];
        cloud.confidence.extend_from_slice(&self.confidence);
        if !cloud.has_sources() {
            bail!(
                "{} points but {} sources and {} confidences",
                cloud.len(),
                cloud.source.len(),
                cloud.confidence.len()
            );
        }
        let s = self.stages;
        Ok(Completion {
            cloud,
            input_points: self.prep.p0.len(),
            ignored_far_pixels: self.prep.ignored_far_pixels,
            area0: self.area0,
            area0_all: self.area0_all,
            steps: self.steps,
            images: self.images,
            stop_reason,
            setup_ms: self.setup_ms,
            totals: self.totals,
            planner,
            stage_names: vec![
                ("segmenter".into(), s.segmenter.name()),
                ("volume".into(), s.volume.name()),
                ("inpainter".into(), s.inpainter.name()),
                (
                    "weights".into(),
                    s.weights.clone().unwrap_or_else(|| "none".into()),
                ),
            ],
            config: self.opts.config.clone(),
            action_cameras: self.prep.step_cams.clone(),
        })
    }
}
