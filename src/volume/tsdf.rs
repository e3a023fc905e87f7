//! SSCNet's input encoding (`shaders/tsdf.wgsl`): the flipped TSDF of a depth image on a grid,
//! and the SSCNet grid placement in front of the camera.
//!
//! Per voxel centre: project into the depth image (pixel `floor(u), floor(v)`); behind the
//! camera or outside the image the value is 1, missing depth gives -1; otherwise the sign is
//! positive in observed free space (in front of the measured surface) and negative behind it,
//! and where the surface is within `2 * margin` along the ray the magnitude is the distance to
//! the nearest surface voxel (a voxel holding a back-projected depth pixel) in voxels divided
//! by `margin`, capped at 1. The result is flipped: `sign * max(0.001, 1 - |v|)`. SSCNet
//! searches a cube of `margin` voxels around each voxel; the GPU gets the same minimum with
//! three separable passes. The CPU reference ([`tsdf_cpu`](super::tsdf_cpu)) is the direct cube search.

use super::Grid;
use crate::camera::{Camera, GpuPinhole};
use crate::cloud::PointCloud;
use crate::formats::png::DepthImage;
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::{at, groups, Bind, GpuBuffer, GpuContext};
use anyhow::{bail, Result};
use glam::Vec3;

/// SSCNet's search margin in voxels (0.24 m at 0.02 m).
pub const MARGIN: u32 = 12;

/// SSCNet's grid (240x144x240 at 0.02 m, or `dims`/`voxel` given) in front of `cam`: centred
/// half its depth ahead of the camera along the camera's horizontal view direction (snapped to
/// the nearest world axis, the grid being axis-aligned), its bottom at `floor_y`.
pub fn sscnet_grid(cam: &Camera, floor_y: f32, dims: [u32; 3], voxel: f32) -> Grid {
    let mut f = cam.world_from_camera.z_axis.truncate();
    f.y = 0.0;
    let f = if f.x.abs() > f.z.abs() {
        Vec3::new(f.x.signum(), 0.0, 0.0)
    } else {
        Vec3::new(0.0, 0.0, f.z.signum())
    };
    let size = Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32) * voxel;
    let ahead = if f.x != 0.0 { size.x } else { size.z } / 2.0;
    let centre = cam.position() + f * ahead;
    Grid {
        origin: [
            centre.x - size.x / 2.0,
            floor_y - voxel / 2.0,
            centre.z - size.z / 2.0,
        ],
        voxel_size: voxel,
        dims,
    }
}

/// Floor height of a back-projected input: the 1st percentile of the floor-labeled points'
/// heights when there are at least 100 of them, else of all points.
pub fn floor_height(cloud: &PointCloud) -> Option<f32> {
    let floor: Vec<f32> = (0..cloud.len())
        .filter(|&i| cloud.labels[i] == 2)
        .map(|i| cloud.positions[i][1])
        .collect();
    let mut ys = if floor.len() >= 100 {
        floor
    } else {
        cloud.positions.iter().map(|p| p[1]).collect()
    };
    if ys.is_empty() {
        return None;
    }
    ys.sort_by(f32::total_cmp);
    Some(ys[ys.len() / 100])
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    origin: [f32; 3],
    voxel: f32,
    dims: [u32; 3],
    margin: u32,
    to_world: GpuPinhole,
    to_camera: GpuPinhole,
    axis: u32,
    _pad: [u32; 3],
}

pub(super) fn check(depth: &DepthImage, cam: &Camera, grid: &Grid) -> Result<()> {
    cam.validate("camera")?;
    grid.validate("grid")?;
    if (depth.width, depth.height) != (cam.width, cam.height) {
        bail!(
            "depth image is {}x{} but the camera is {}x{}",
            depth.width,
            depth.height,
            cam.width,
            cam.height
        );
    }
    Ok(())
}

/// The flipped TSDF `[X][Y][Z]` of `depth` (meters, 0 = missing) seen by `cam`, on the GPU.
pub fn encode(
    ctx: &GpuContext,
    depth: &DepthImage,
    cam: &Camera,
    grid: &Grid,
    margin: u32,
) -> Result<Vec<f32>> {
    let t = encode_gpu(ctx, depth, cam, grid, margin)?;
    ctx.read(&t, grid.voxels())
}

/// [`encode`], left on the GPU (`[X][Y][Z]` f32).
pub fn encode_gpu(
    ctx: &GpuContext,
    depth: &DepthImage,
    cam: &Camera,
    grid: &Grid,
    margin: u32,
) -> Result<GpuBuffer> {
    check(depth, cam, grid)?;
    let n = grid.voxels() as u64;
    if n * 4 > ctx.max_binding() {
        bail!(
            "the TSDF of grid {:?} needs {} MiB, over the device's {} MiB storage binding limit",
            grid.dims,
            (n * 4) >> 20,
            ctx.max_binding() >> 20
        );
    }
    let base = Params {
        origin: grid.origin,
        voxel: grid.voxel_size,
        dims: grid.dims,
        margin,
        to_world: GpuPinhole::world_from_camera(cam),
        to_camera: GpuPinhole::camera_from_world(cam),
        axis: 0,
        _pad: [0; 3],
    };
    let dbuf = ctx.upload(&depth.data);
    let surface = ctx.zeroed(n * 4);
    let (a, b) = (ctx.scratch(n * 4), ctx.scratch(n * 4));
    let run = |entry: Kernel, p: &Params, binds: &[Bind], count: u64| {
        ctx.dispatch(entry, p, binds, groups(count as usize))
    };
    run(
        kernels::tsdf::MARK_SURFACE,
        &base,
        &[at(1, &dbuf), at(2, &surface)],
        cam.pixels() as u64,
    )?;
    // The x pass reads the marks (its `src` is unused), the others the previous pass.
    run(
        kernels::tsdf::EDT,
        &Params { axis: 0, ..base },
        &[at(5, &surface), at(3, &b), at(4, &a)],
        n,
    )?;
    run(
        kernels::tsdf::EDT,
        &Params { axis: 1, ..base },
        &[at(5, &surface), at(3, &a), at(4, &b)],
        n,
    )?;
    run(
        kernels::tsdf::EDT,
        &Params { axis: 2, ..base },
        &[at(5, &surface), at(3, &b), at(4, &a)],
        n,
    )?;
    run(
        kernels::tsdf::ENCODE,
        &base,
        &[at(1, &dbuf), at(3, &a), at(4, &b)],
        n,
    )?;
    Ok(b)
}
