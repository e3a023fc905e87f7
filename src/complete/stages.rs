//! Stage interfaces of the method and the non-learned stages that work without trained
//! networks. The learned segmentation, SSCNet completion and inpainting networks implement the
//! same traits and drop into the scheduler unchanged.
//!
//! - [`GivenLabels`]: segmentation from a given label image.
//! - [`ObservedVolume`]: `Vc` from the partial cloud itself: observed occupied voxels (their
//!   label), observed free space, the floor layer and walls continued down behind furniture;
//!   the rest is unknown and transparent (no surface evidence), so `Dc` shows only surfaces
//!   with evidence. `shaders/complete_volume.wgsl`.
//! - [`GuidedInpaint`]: labels from `Sc`, depth from `Dc` where confident else a multi-scale
//!   fill of known depth, color from known pixels of the same label. `shaders/inpaint.wgsl`.

use super::config::Config;
use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::{
    buffers::{dispatch, groups},
    GpuContext,
};
use crate::labels::NUM_CLASSES;
use crate::volume::{tsdf, voxelize, Grid};
use anyhow::{bail, Result};

/// Class channels of the volume and the projected maps (label ids 0..=11).
pub const CHANNELS: usize = NUM_CLASSES + 1;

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
    /// Empty probabilities (X,Y,Z) and logits (X,Y,Z,[`CHANNELS`]) on `grid`.
    fn complete(
        &self,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
    ) -> Result<(Vec<f32>, Vec<f32>)>;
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

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct VolParams {
    dims: [u32; 3],
    channels: u32,
    occupied_v: f32,
    free_v: f32,
    unknown_v: f32,
    logit: f32,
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
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let vox = voxelize::voxelize(ctx, p0, grid)?;
        let free = tsdf::encode(ctx, depth, cam, grid, 1)?;
        let n = grid.voxels();
        let occ = ctx.upload("occupancy", &vox.occupancy);
        let lab = ctx.upload("labels", &vox.labels);
        let t = ctx.upload("tsdf", &free);
        let v = ctx.zeroed("Vc V", n as u64 * 4);
        let s = ctx.zeroed("Vc S", (n * CHANNELS) as u64 * 4);
        let u = ctx.uniform(
            "complete params",
            &VolParams {
                dims: grid.dims,
                channels: CHANNELS as u32,
                occupied_v: self.occupied_v,
                free_v: self.free_v,
                unknown_v: self.unknown_v,
                logit: 8.0,
            },
        );
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let pipe = ctx.pipeline("complete_volume", "complete_columns");
        let bg = ctx.bind(
            &pipe,
            &[(0, &u), (1, &occ), (2, &lab), (3, &t), (4, &v), (5, &s)],
        );
        {
            dispatch(&mut enc, &pipe, &bg, groups(grid.dims[0] * grid.dims[2]));
        }
        ctx.queue.submit([enc.finish()]);
        Ok((ctx.read(&v, n)?, ctx.read(&s, n * CHANNELS)?))
    }
}

/// One step view's GPU maps: the splat of `P_{i-1}` and the projected guidance.
pub struct StepView<'a> {
    pub cam: &'a Camera,
    pub splat_depth: &'a wgpu::Buffer,
    pub splat_attr: &'a wgpu::Buffer,
    /// Pixel offset of this view in the splat buffers.
    pub splat_offset: u64,
    pub dc: &'a wgpu::Buffer,
    pub sc: &'a wgpu::Buffer,
    pub far: f32,
    /// Voxel edge of `Vc` (m).
    pub voxel: f32,
}

/// Inpainted maps on the GPU: depth (f32), packed color+label, and the fill mask (u32, 1 =
/// a new point to back-project).
pub struct Filled {
    pub depth: wgpu::Buffer,
    pub attr: wgpu::Buffer,
    pub mask: wgpu::Buffer,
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
            min_mass: 0.5,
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
            offset: v.splat_offset as u32,
            far: v.far,
            min_mass: self.min_mass,
            confident_mass: self.confident_mass,
            depth_offset: self.depth_offset_voxels * v.voxel,
        }
    }

    fn run(
        &self,
        ctx: &GpuContext,
        v: &StepView,
        entry: &'static str,
        binds: &[(u32, &wgpu::Buffer)],
    ) {
        let pipe = ctx.pipeline("inpaint", entry);
        let u = ctx.uniform("inpaint params", &self.params(v));
        let mut all = vec![(0u32, &u)];
        all.extend_from_slice(binds);
        let bg = ctx.bind(&pipe, &all);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            dispatch(&mut enc, &pipe, &bg, groups(v.cam.pixels() as u32));
        }
        ctx.queue.submit([enc.finish()]);
    }

    fn copy(ctx: &GpuContext, b: &wgpu::Buffer, bytes: u64) -> wgpu::Buffer {
        let out = ctx.zeroed("inpaint copy", bytes);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(b, 0, &out, 0, bytes);
        ctx.queue.submit([enc.finish()]);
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
            depth: ctx.zeroed("filled depth", n * 4),
            attr: ctx.zeroed("filled attr", n * 4),
            mask: ctx.zeroed("fill mask", n * 4),
        };
        self.run(
            ctx,
            v,
            "label",
            &[
                (1, v.splat_depth),
                (2, v.splat_attr),
                (4, v.sc),
                (5, &f.depth),
                (6, &f.attr),
                (7, &f.mask),
            ],
        );
        Ok(f)
    }

    fn depth(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled> {
        let n = v.cam.pixels() as u64;
        let mask = Self::copy(ctx, &f.mask, n * 4);
        self.run(
            ctx,
            v,
            "depth",
            &[
                (1, v.splat_depth),
                (3, v.dc),
                (4, v.sc),
                (5, &f.depth),
                (7, &mask),
                (10, &f.mask),
            ],
        );
        Ok(Filled {
            depth: f.depth,
            attr: f.attr,
            mask,
        })
    }

    fn color(&self, ctx: &GpuContext, v: &StepView, f: Filled) -> Result<Filled> {
        let n = v.cam.pixels() as u64;
        let attr = Self::copy(ctx, &f.attr, n * 4);
        self.run(
            ctx,
            v,
            "color",
            &[
                (1, v.splat_depth),
                (2, v.splat_attr),
                (6, &attr),
                (9, &f.attr),
                (10, &f.mask),
            ],
        );
        Ok(Filled {
            depth: f.depth,
            attr,
            mask: f.mask,
        })
    }
}

/// The stages one run uses.
pub struct Stages {
    pub segmenter: Box<dyn Segmenter>,
    pub volume: Box<dyn VolumeCompleter>,
    pub inpainter: Box<dyn Inpainter>,
}

impl Stages {
    /// The non-learned stages, with the given label image (if any).
    pub fn classical(labels: Option<LabelImage>) -> Self {
        Stages {
            segmenter: Box::new(GivenLabels(labels)),
            volume: Box::new(ObservedVolume::default()),
            inpainter: Box::new(GuidedInpaint::default()),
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
