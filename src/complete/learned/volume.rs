//! SSCNet volume completion by the net: it sees the flipped TSDF on SSCNet's box in front of
//! the camera (4.8 x 2.88 x 4.8 m) and `P0`'s labelled occupancy, and gives `Vc` at a quarter
//! of its resolution; `V` is the softmax's empty probability, `S` the logits with the empty
//! class suppressed, so that `Sc` is the distribution over the classes of surfaces. Where the
//! pipeline's grid is finer than that output (`tiny`: 5 cm against 16 cm), the net labels the
//! observed volume on the fine grid instead ([`crate::complete::fuse`]).

use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::complete::stages::VolumeCompleter;
use crate::formats::png::DepthImage;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::volume::{evidence_codes, volume_inputs, VolumeConfig, VolumeNet};
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::nn::tape::Tape;
use crate::volume::project::GpuVolume;
use crate::volume::{tsdf, voxelize, Grid};
use anyhow::{bail, Context, Result};

/// SSCNet's box edge along x and z (m).
pub const SSCNET_EXTENT: f32 = 4.8;
/// The logit given to the empty class in `S` (suppressed).
const EMPTY_LOGIT: f32 = -30.0;

/// SSCNet volume completion by the net.
pub struct LearnedVolume {
    pub net: VolumeNet,
}

impl LearnedVolume {
    pub fn load(ctx: &GpuContext, w: &Weights) -> Result<Self> {
        let net = VolumeNet::new(ctx, VolumeConfig::new(w.size), 0)?;
        w.load(ctx, NetId::Volume, &net)?;
        Ok(LearnedVolume { net })
    }

    /// The input grid for `cam` (SSCNet's box at the net's input resolution, floor of `p0`
    /// at its bottom) and the flipped TSDF of `depth` on it.
    pub fn input(
        config: &VolumeConfig,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
    ) -> Result<(Grid, Vec<f32>)> {
        let floor = tsdf::floor_height(p0).context("the input cloud is empty")?;
        let voxel = SSCNET_EXTENT / config.input[0] as f32;
        let dims = config.input.map(|d| d as u32);
        let grid = tsdf::sscnet_grid(cam, floor, dims, voxel);
        let margin = (tsdf::MARGIN as f32 * 0.02 / voxel).round().max(1.0) as u32;
        let t = tsdf::encode(ctx, depth, cam, &grid, margin)?;
        Ok((grid, t))
    }

    /// The net's evidence codes ([`crate::nets::volume::evidence_codes`]) of `p0` on the
    /// output grid of `grid` (the input grid of [`Self::input`]).
    pub fn evidence(ctx: &GpuContext, p0: &PointCloud, grid: &Grid) -> Result<Vec<u8>> {
        let v = voxelize::voxelize(ctx, p0, &grid.downsampled(4)?)?;
        Ok(evidence_codes(&v.occupancy, &v.labels))
    }

    /// SSCNet's ground truth on the output grid of `grid`: the labels of `gt` voxelized at
    /// the input resolution, blocks of 4^3 by SSCNet's rule.
    pub fn ground_truth(ctx: &GpuContext, gt: &PointCloud, grid: &Grid) -> Result<Vec<u8>> {
        let fine = voxelize::voxelize(ctx, gt, grid)?;
        let coarse = voxelize::downsample_labels(ctx, &fine.labels, grid, 4)?;
        Ok(coarse.iter().map(|&l| l as u8).collect())
    }

    /// Logits (C, X/4, Y/4, Z/4) of a flipped TSDF and the evidence codes of `P0`.
    pub fn logits(&self, ctx: &GpuContext, tsdf: &[f32], evidence: &[u8]) -> Result<Vec<f32>> {
        let (x, e) = volume_inputs(ctx, &self.net.config, 1, tsdf, evidence)?;
        self.net.forward(&Tape::inference(ctx), &x, &e)?.read(ctx)
    }
}

/// `Vc` on the GPU from the volume net's logits (C, X, Y, Z) on `grid` (module docs).
pub fn volume_from_logits(ctx: &GpuContext, grid: &Grid, logits: &[f32]) -> Result<GpuVolume> {
    let n = grid.voxels();
    if logits.len() != n * CHANNELS {
        bail!(
            "{} logits for grid {:?} of {CHANNELS} classes",
            logits.len(),
            grid.dims
        );
    }
    let mut v = vec![0f32; n];
    let mut s = vec![0f32; n * CHANNELS];
    for i in 0..n {
        let m = (0..CHANNELS)
            .map(|c| logits[c * n + i])
            .fold(f32::MIN, f32::max);
        let sum: f32 = (0..CHANNELS).map(|c| (logits[c * n + i] - m).exp()).sum();
        v[i] = (logits[i] - m).exp() / sum;
        for c in 0..CHANNELS {
            s[i * CHANNELS + c] = if c == 0 {
                EMPTY_LOGIT
            } else {
                logits[c * n + i]
            };
        }
    }
    GpuVolume::from_buffers(ctx, grid, CHANNELS, ctx.upload(&v), ctx.upload(&s))
}

impl VolumeCompleter for LearnedVolume {
    fn name(&self) -> String {
        let d = self.net.config.output();
        format!("SSCNet volume net ({}x{}x{} out)", d[0], d[1], d[2])
    }

    fn complete(
        &self,
        ctx: &GpuContext,
        p0: &PointCloud,
        depth: &DepthImage,
        cam: &Camera,
        grid: &Grid,
    ) -> Result<GpuVolume> {
        let (input, t) = Self::input(&self.net.config, ctx, p0, depth, cam)?;
        let e = Self::evidence(ctx, p0, &input)?;
        let z = self.logits(ctx, &t, &e)?;
        let out = input.downsampled(4)?;
        // a pipeline grid finer than the net's output: the net labels the observed volume
        if grid.voxel_size < out.voxel_size * 0.99 {
            crate::complete::fuse::fuse(ctx, &out, &z, grid, p0, depth, cam)
        } else {
            volume_from_logits(ctx, &out, &z)
        }
    }
}
