//! Voxelization (`shaders/voxelize.wgsl`): occupancy and majority label per voxel of a grid,
//! and SSCNet's ground-truth downsampling (a block is empty when more than 95% of its voxels
//! are empty, else its most frequent non-empty label). Grids whose label histogram exceeds a
//! storage binding are processed in slabs of x. CPU references beside each.

use super::Grid;
use crate::cloud::PointCloud;
use crate::gpu::kernels;
use crate::gpu::kernels::voxelize::Params;
use crate::gpu::{at, GpuContext, Groups};
use crate::labels::NUM_CLASSES;
use anyhow::{bail, Result};

pub(super) const L: usize = NUM_CLASSES + 1;

/// Occupancy (0/1) and label id per voxel, `[X][Y][Z]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Voxels {
    pub occupancy: Vec<f32>,
    pub labels: Vec<f32>,
}

fn params(grid: &Grid) -> Params {
    Params {
        origin: grid.origin,
        inv_voxel: 1.0 / grid.voxel_size,
        dims: grid.dims,
        num_points: 0,
        slab_x0: 0,
        slab_nx: grid.dims[0],
        factor: 1,
        _pad: 0,
    }
}

/// Voxelize `cloud` into `grid` on the GPU (points outside the grid are ignored).
pub fn voxelize(ctx: &GpuContext, cloud: &PointCloud, grid: &Grid) -> Result<Voxels> {
    let plane = grid.dims[1] as u64 * grid.dims[2] as u64;
    voxelize_in_slabs(
        ctx,
        cloud,
        grid,
        (ctx.max_binding() / (plane.max(1) * L as u64 * 4)) as u32,
    )
}

/// [`voxelize`] with at most `slab` x-slices per pass (tests force several passes).
pub fn voxelize_in_slabs(
    ctx: &GpuContext,
    cloud: &PointCloud,
    grid: &Grid,
    slab: u32,
) -> Result<Voxels> {
    grid.validate("grid")?;
    let plane = grid.dims[1] as u64 * grid.dims[2] as u64;
    let slab = slab.min(grid.dims[0]);
    if slab == 0 {
        bail!(
            "one x-slice of grid {:?} exceeds the device's buffer limit",
            grid.dims
        );
    }
    let chunk = ((ctx.max_binding() / 16) as usize).min(65535 * 64 * 8);
    let packed = cloud.packed();
    let chunks: Vec<_> = packed
        .chunks(chunk)
        .map(|c| (ctx.upload(c), c.len() as u32))
        .collect();
    let mut out = Voxels {
        occupancy: Vec::with_capacity(grid.voxels()),
        labels: Vec::with_capacity(grid.voxels()),
    };
    let mut x0 = 0;
    while x0 < grid.dims[0] {
        let nx = slab.min(grid.dims[0] - x0);
        let nv = nx as u64 * plane;
        let hist = ctx.zeroed(nv * L as u64 * 4);
        let occ = ctx.scratch(nv * 4);
        let lab = ctx.scratch(nv * 4);
        for (buf, n) in &chunks {
            let p = Params {
                num_points: *n,
                slab_x0: x0,
                slab_nx: nx,
                ..params(grid)
            };
            ctx.dispatch(
                kernels::voxelize::HISTOGRAM,
                &p,
                &[at(1, buf), at(2, &hist)],
                Groups::Spill(n.div_ceil(64 * 8) as u64),
            )?;
        }
        let p = Params {
            slab_x0: x0,
            slab_nx: nx,
            ..params(grid)
        };
        ctx.dispatch(
            kernels::voxelize::RESOLVE,
            &p,
            &[at(2, &hist), at(3, &occ), at(4, &lab)],
            crate::gpu::groups(nv as usize),
        )?;
        out.occupancy.extend(ctx.read::<f32>(&occ, nv as usize)?);
        out.labels.extend(ctx.read::<f32>(&lab, nv as usize)?);
        x0 += nx;
    }
    Ok(out)
}

/// SSCNet's ground-truth rule on the GPU: labels `[X][Y][Z]` of `grid` to blocks of `f`^3.
pub fn downsample_labels(
    ctx: &GpuContext,
    labels: &[f32],
    grid: &Grid,
    f: u32,
) -> Result<Vec<f32>> {
    let coarse = grid.downsampled(f)?;
    if labels.len() != grid.voxels() {
        bail!(
            "label volume holds {} values, grid {:?} needs {}",
            labels.len(),
            grid.dims,
            grid.voxels()
        );
    }
    let fine = ctx.upload(labels);
    let out = ctx.scratch(coarse.voxels() as u64 * 4);
    let p = Params {
        factor: f,
        ..params(grid)
    };
    ctx.dispatch(
        kernels::voxelize::DOWNSAMPLE,
        &p,
        &[at(5, &fine), at(6, &out)],
        crate::gpu::groups(coarse.voxels()),
    )?;
    ctx.read(&out, coarse.voxels())
}
