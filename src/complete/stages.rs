//! Stage interfaces of the method and the non-learned stages that work without trained
//! networks. The learned segmentation, SSCNet completion and inpainting networks implement the
//! same traits and drop into the scheduler unchanged.
//!
//! - [`GivenLabels`]: segmentation from a given label image.
//! - [`ObservedVolume`]: `Vc` from the partial cloud itself: observed occupied voxels (their
//!   label), observed free space, the floor layer and walls continued down behind furniture;
//!   the rest is unknown and transparent (no surface evidence), so `Dc` shows only surfaces
//!   with evidence. `shaders/complete_volume.wgsl`, float reference
//!   [`stages_cpu`](super::stages_cpu). A wall is continued down a column only below
//!   [`WALL_RUN_M`] of observed wall in it: with the segmentation net's labels, single voxels
//!   of furniture it called wall dropped false walls to the floor (20 test rooms without
//!   labels: `cd_l1` 0.0495 with one voxel, 0.0401 with 15 cm; docs/benchmarks.md).
//! - [`GuidedInpaint`]: labels from `Sc`, depth from `Dc` where confident else a multi-scale
//!   fill of known depth, color from known pixels of the same label. `shaders/inpaint.wgsl`.

use super::config::Config;
use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::{at, groups, Bind, GpuBuffer, GpuContext};
use crate::volume::project::GpuVolume;
use crate::volume::{tsdf, voxelize, Grid};
use anyhow::{bail, Result};

pub use crate::labels::CHANNELS;

pub trait Segmenter {
    fn name(&self) -> String;
    fn segment(&self, rgb: &RgbImage, depth: &DepthImage) -> Result<LabelImage>;
}

/// Segmentation from a label image given with the input.
pub struct GivenLabels(pub Option<LabelImage>);

impl Segmenter for GivenLabels {
    fn name(&self) -> String {
        "given labels".into()
    }
    fn segment(&self, rgb: &RgbImage, _depth: &DepthImage) -> Result<LabelImage> {
        let Some(l) = &self.0 else {
            bail!("no label image given and no trained segmentation network exists yet: pass --label LABEL.png");
        };
        if (l.width, l.height) != (rgb.width, rgb.height) {
            bail!(
                "label image is {}x{} but the RGB image is {}x{}",
                l.width,
                l.height,
                rgb.width,
                rgb.height
            );
        }
        Ok(l.clone())
    }
}

pub trait VolumeCompleter {
    fn name(&self) -> String;
    /// `Vc` on `grid`: empty probabilities (X,Y,Z) and logits (X,Y,Z,[`CHANNELS`]), on the GPU.
    fn complete(
        &self,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
    ) -> Result<GpuVolume>;
}

/// The non-learned completion described in the module docs.
pub struct ObservedVolume {
    pub occupied_v: f32,
    pub free_v: f32,
    pub unknown_v: f32,
}

impl Default for ObservedVolume {
    fn default() -> Self {
        ObservedVolume {
            occupied_v: 0.02,
            free_v: 1.0,
            unknown_v: 1.0,
        }
    }
}

/// Observed wall a column needs above an unobserved voxel before the wall is continued down
/// through it (module docs): 3 voxels at `tiny`, 2 at `paper`.
pub const WALL_RUN_M: f32 = 0.15;

impl ObservedVolume {
    /// The column walk's parameters on `grid` (`relabel`: classes are given).
    pub fn params(&self, grid: &Grid, relabel: bool) -> kernels::complete_volume::Params {
        kernels::complete_volume::Params {
            dims: grid.dims,
            channels: CHANNELS as u32,
            occupied_v: self.occupied_v,
            free_v: self.free_v,
            unknown_v: self.unknown_v,
            logit: 8.0,
            relabel: relabel as u32,
            wall_run: ((WALL_RUN_M / grid.voxel_size - 1e-3).ceil() as u32).max(1),
            ..Default::default()
        }
    }

    /// The volume of the module docs from `P0` voxelized on `grid`; with `classes` (one per
    /// voxel, 0 = keep), occupied voxels take those classes instead of their own.
    pub fn complete_voxels(
        &self,
        ctx: &GpuContext,
        vox: &voxelize::Voxels,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
        classes: Option<&[u32]>,
    ) -> Result<GpuVolume> {
        let n = grid.voxels();
        if classes.is_some_and(|c| c.len() != n) {
            bail!(
                "relabelling classes for {} of {n} voxels",
                classes.map_or(0, |c| c.len())
            );
        }
        let occ = ctx.upload(&vox.occupancy);
        let lab = ctx.upload(&vox.labels);
        let cls = ctx.upload(classes.unwrap_or(&[0]));
        let t = tsdf::encode_gpu(ctx, depth, cam, grid, 1)?;
        let v = ctx.zeroed(n as u64 * 4);
        let s = ctx.zeroed((n * CHANNELS) as u64 * 4);
        let p = self.params(grid, classes.is_some());
        ctx.dispatch(
            kernels::complete_volume::COMPLETE_COLUMNS,
            &p,
            &[
                at(1, &occ),
                at(2, &lab),
                at(3, &t),
                at(4, &v),
                at(5, &s),
                at(6, &cls),
            ],
            groups((grid.dims[0] * grid.dims[2]) as usize),
        )?;
        GpuVolume::from_buffers(ctx, grid, CHANNELS, v, s)
    }
}

impl VolumeCompleter for ObservedVolume {
    fn name(&self) -> String {
        "observed volume (occupancy, free space, floor and wall priors)".into()
    }

    fn complete(
        &self,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
    ) -> Result<GpuVolume> {
        let vox = voxelize::voxelize(ctx, p0, grid)?;
        self.complete_voxels(ctx, &vox, depth, cam, grid, None)
    }
}

/// RGB-D + label maps of one view on the GPU: depth (f32 meters, 0 = hole) and packed color
/// and label words ([`crate::cloud::pack_attr`]), from pixel `offset` of the buffers.
#[derive(Clone, Copy)]
pub struct MapsView<'a> {
    pub depth: &'a wgpu::Buffer,
    pub attr: &'a wgpu::Buffer,
    pub offset: u64,
}

/// The projection of `Vc` at one view on the GPU: depth `Dc` (f32 per pixel) and class
/// probabilities `Sc` ([`CHANNELS`] f32 per pixel), from pixel `offset` of the buffers.
#[derive(Clone, Copy)]
pub struct GuideView<'a> {
    pub depth: &'a wgpu::Buffer,
    pub seg: &'a wgpu::Buffer,
    pub offset: u64,
}

/// One step view's GPU maps: the splat of `P_{i-1}` and the projected guidance.
pub struct StepView<'a> {
    pub cam: &'a Camera,
    pub splat: MapsView<'a>,
    pub guide: GuideView<'a>,
    pub far: f32,
    /// Voxel edge of `Vc` (m).
    pub voxel: f32,
}

/// Inpainted maps on the GPU: depth (f32), packed color+label, and the fill mask (u32, 1 =
/// a new point to back-project), each one value per pixel of the step view.
pub struct Filled {
    pub depth: GpuBuffer,
    pub attr: GpuBuffer,
    pub mask: GpuBuffer,
    /// Per pixel, the probability of the class a fill took (f32; what `completed.ply`'s
    /// `confidence` gives the point the pixel becomes), set by the label pass.
    pub confidence: GpuBuffer,
}

impl Filled {
    pub fn maps(&self) -> MapsView<'_> {
        MapsView {
            depth: &self.depth,
            attr: &self.attr,
            offset: 0,
        }
    }
}

pub trait Inpainter {
    fn name(&self) -> String;
    /// Labels of the hole pixels to fill; marks them.
    fn label(&self, ctx: &GpuContext, v: &StepView) -> Result<Filled>;
    /// Depth of the marked pixels (may unmark some).
    fn depth(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled>;
    /// Color of the marked pixels.
    fn color(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled>;
}

/// The non-learned, volume-guided inpainting (module docs).
pub struct GuidedInpaint {
    /// Least non-empty class mass of `Sc` for a hole pixel to be filled.
    pub min_mass: f32,
    /// Mass above which the depth comes from `Dc`.
    pub confident_mass: f32,
    /// Added to depths from `Dc`, in voxels of `Vc`: a ray enters a surface voxel before it
    /// reaches the surface inside it.
    pub depth_offset_voxels: f32,
}

impl Default for GuidedInpaint {
    fn default() -> Self {
        GuidedInpaint {
            min_mass: crate::labels::PREVIEW_MIN_MASS,
            confident_mass: 0.5,
            depth_offset_voxels: 0.5,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct InpaintParams {
    width: u32,
    height: u32,
    channels: u32,
    offset: u32,
    far: f32,
    min_mass: f32,
    confident_mass: f32,
    depth_offset: f32,
}

impl GuidedInpaint {
    fn params(&self, v: &StepView) -> InpaintParams {
        InpaintParams {
            width: v.cam.width,
            height: v.cam.height,
            channels: CHANNELS as u32,
            offset: v.splat.offset as u32,
            far: v.far,
            min_mass: self.min_mass,
            confident_mass: self.confident_mass,
            depth_offset: self.depth_offset_voxels * v.voxel,
        }
    }

    /// One entry of `shaders/inpaint.wgsl` over the view's pixels; the guidance must start
    /// at the first pixel of its buffers.
    fn run(&self, ctx: &GpuContext, v: &StepView, k: Kernel, binds: &[Bind]) -> Result<()> {
        if v.guide.offset != 0 {
            bail!("the inpainting kernels take guidance maps that start at pixel 0");
        }
        ctx.dispatch(k, &self.params(v), binds, groups(v.cam.pixels()))
    }

    fn copy(ctx: &GpuContext, b: &wgpu::Buffer, bytes: u64) -> GpuBuffer {
        let out = ctx.scratch(bytes);
        ctx.copy(b, 0, &out, 0, bytes);
        out
    }
}

impl Inpainter for GuidedInpaint {
    fn name(&self) -> String {
        "volume-guided (Sc labels, Dc depth, same-label colors)".into()
    }

    fn label(&self, ctx: &GpuContext, v: &StepView) -> Result<Filled> {
        let n = v.cam.pixels() as u64;
        let f = Filled {
            depth: ctx.zeroed(n * 4),
            attr: ctx.zeroed(n * 4),
            mask: ctx.zeroed(n * 4),
            confidence: ctx.zeroed(n * 4),
        };
        self.run(
            ctx,
            v,
            kernels::inpaint::LABEL,
            &[
                Bind::buf(1, v.splat.depth),
                Bind::buf(2, v.splat.attr),
                Bind::buf(4, v.guide.seg),
                at(5, &f.depth),
                at(6, &f.attr),
                at(7, &f.mask),
                at(11, &f.confidence),
            ],
        )?;
        Ok(f)
    }

    fn depth(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled> {
        self.refine(ctx, v, kernels::inpaint::DEPTH, f)
    }

    fn color(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled> {
        self.refine(ctx, v, kernels::inpaint::COLOR, f)
    }
}

impl GuidedInpaint {
    /// One pass of kernel `k` from the maps so far (bound as inputs) into copies of them (the
    /// outputs, which keep what the pass does not change).
    fn refine(&self, ctx: &GpuContext, v: &StepView, k: Kernel, f: Filled) -> Result<Filled> {
        let bytes = v.cam.pixels() as u64 * 4;
        let out = Filled {
            depth: Self::copy(ctx, &f.depth, bytes),
            attr: Self::copy(ctx, &f.attr, bytes),
            mask: Self::copy(ctx, &f.mask, bytes),
            confidence: f.confidence,
        };
        self.run(
            ctx,
            v,
            k,
            &[
                Bind::buf(1, v.splat.depth),
                Bind::buf(2, v.splat.attr),
                Bind::buf(3, v.guide.depth),
                Bind::buf(4, v.guide.seg),
                at(5, &out.depth),
                at(6, &out.attr),
                at(7, &out.mask),
                at(8, &f.depth),
                at(9, &f.attr),
                at(10, &f.mask),
            ],
        )?;
        Ok(out)
    }
}

/// The stages one run uses.
/// Which stages a run uses (`--stages`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StageChoice {
    /// The five nets (segmentation, volume, label, depth and color inpainting).
    Learned,
    /// The rules of this module (the segmentation net still labels an input without labels).
    Classical,
}

impl StageChoice {
    /// The name `--stages` takes.
    pub fn name(self) -> &'static str {
        match self {
            StageChoice::Learned => "learned",
            StageChoice::Classical => "classical",
        }
    }

    /// `choice`, or by default learned where no weights file is `missing`
    /// ([`crate::nets::weights::Weights::missing`]), else classical.
    pub fn resolve(choice: Option<StageChoice>, missing: &[crate::nets::NetId]) -> StageChoice {
        choice.unwrap_or(if missing.is_empty() {
            StageChoice::Learned
        } else {
            StageChoice::Classical
        })
    }
}

impl std::fmt::Display for StageChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The stages of one run.
pub struct Stages {
    pub segmenter: Box<dyn Segmenter>,
    pub volume: Box<dyn VolumeCompleter>,
    pub inpainter: Box<dyn Inpainter>,
    /// The weights folder of the learned stages, if any.
    pub weights: Option<String>,
}

impl Stages {
    /// The non-learned stages, with the given label image (if any).
    pub fn classical(labels: Option<LabelImage>) -> Self {
        Stages {
            segmenter: Box::new(GivenLabels(labels)),
            volume: Box::new(ObservedVolume::default()),
            inpainter: Box::new(GuidedInpaint::default()),
            weights: None,
        }
    }
}

/// The configuration's grid for `Vc`, floor at its bottom: SSCNet's placement in front of the
/// input camera (`paper`), or the bounds of `P0` at the configured voxel size (`tiny`, whose
/// volume only guides the non-learned stages).
pub fn volume_grid(cfg: &Config, p0: &PointCloud, cam: &Camera) -> Result<Grid> {
    let floor =
        tsdf::floor_height(p0).ok_or_else(|| anyhow::anyhow!("the input cloud is empty"))?;
    if !cfg.fit_volume_to_input {
        return Ok(tsdf::sscnet_grid(
            cam,
            floor,
            cfg.volume_dims,
            cfg.volume_voxel,
        ));
    }
    let (lo, hi) = p0.bounds().expect("non-empty");
    // The voxel grows where the bounds would need more than 2^25 voxels or 512 per axis.
    let mut s = cfg.volume_voxel;
    let (origin, dims) = loop {
        // Surfaces at the cloud's bounds (walls) sit at voxel centres, like the floor.
        let pad = 2.5 * s;
        let origin = [lo.x - pad, floor - s / 2.0, lo.z - pad];
        let dims = [
            ((hi.x - lo.x + 2.0 * pad) / s).ceil().max(1.0),
            ((hi.y - floor + pad) / s).ceil().max(1.0),
            ((hi.z - lo.z + 2.0 * pad) / s).ceil().max(1.0),
        ];
        if dims.iter().all(|&d| d <= 512.0) && dims.iter().product::<f32>() <= (1u32 << 25) as f32 {
            break (origin, dims.map(|d| d as u32));
        }
        s *= 1.25;
    };
    Ok(Grid {
        origin,
        voxel_size: s,
        dims,
    })
}
