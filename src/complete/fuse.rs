//! The learned `Vc` on a pipeline grid finer than the volume net's output (`tiny`: the net
//! gives 16 cm voxels, the pipeline projects a 5 cm grid).
//!
//! How it works: a depth read from a 16 cm voxel is off by up to half of one, far beyond the
//! 2 cm of the seed's first completeness threshold. Drawn as they are, the net's blocks put
//! fills where no surface is, and surfaces it adds in unobserved space (tried at confidence
//! 0.5, 0.8 and 0.95) hide the floor and walls behind them from later views: on validation
//! rooms every such variant lowered `C_0.02` against the observed volume. So the fine grid
//! keeps the geometry of [`ObservedVolume`] (occupied voxels, observed free space, the floor
//! and wall continuation) and the net labels it: each occupied fine voxel takes the class of
//! the coarse voxel around its centre where the net calls that one occupied with a class some
//! point of `P0` has (it keeps its own label where the net says empty, names
//! another class, or the voxel lies outside the net's box). A class no input point carries,
//! invented from 16 cm of shape, counts as a zero in the mean IoU: with the given labels a
//! "window" the net put on a few voxels took one validation room's mIoU(0.08) from 61.8 to
//! 51.3; restricted, the relabelling keeps it (61.6) and with the segmentation net's labels
//! raises it (17.0 -> 19.4). The host maps the coarse classes to the fine voxels; the
//! observed volume's kernel (`shaders/complete_volume.wgsl`) applies them as it labels.

use super::stages::{ObservedVolume, CHANNELS};
use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::formats::png::DepthImage;
use crate::gpu::GpuContext;
use crate::nets::inputs;
use crate::volume::project::GpuVolume;
use crate::volume::{voxelize, Grid};
use anyhow::Result;
use glam::Vec3;
use rayon::prelude::*;

/// The net's logits (C planes over `coarse`) to `Vc` on `fine` (module docs).
pub fn fuse(
    ctx: &GpuContext,
    coarse: &Grid,
    logits: &[f32],
    fine: &Grid,
    p0: &PointCloud,
    depth: &DepthImage,
    cam: &Camera,
) -> Result<GpuVolume> {
    let vox = voxelize::voxelize(ctx, p0, fine)?;
    let classes = fine_classes(coarse, logits, fine, &vox);
    ObservedVolume::default().complete_voxels(ctx, &vox, depth, cam, fine, Some(&classes))
}

/// Per fine voxel the net's class of the coarse voxel around its centre, where that is a
/// class some voxel of `vox` (`P0` on the fine grid) has; 0 elsewhere.
pub fn fine_classes(
    coarse: &Grid,
    logits: &[f32],
    fine: &Grid,
    vox: &voxelize::Voxels,
) -> Vec<u32> {
    let mut present = [false; CHANNELS];
    for (&o, &l) in vox.occupancy.iter().zip(&vox.labels) {
        if o > 0.0 {
            present[(l as usize).min(CHANNELS - 1)] = true;
        }
    }
    present[0] = false;
    let net: Vec<u8> = inputs::argmax_planes(logits, CHANNELS, 0);
    let o = Vec3::from(fine.origin);
    let [_, dy, dz] = fine.dims.map(|d| d as usize);
    (0..fine.voxels())
        .into_par_iter()
        .map(|i| {
            let (x, y, z) = (i / (dy * dz), (i / dz) % dy, i % dz);
            let p = o + (Vec3::new(x as f32, y as f32, z as f32) + 0.5) * fine.voxel_size;
            match coarse_index(coarse, p).map(|j| net[j] as usize) {
                Some(c) if present[c] => c as u32,
                _ => 0,
            }
        })
        .collect()
}

/// The linear index of the voxel of `g` that holds `p`.
fn coarse_index(g: &Grid, p: Vec3) -> Option<usize> {
    if !g.contains(p) {
        return None;
    }
    let q = (p - Vec3::from(g.origin)) / g.voxel_size;
    let d = g.dims;
    let c = [q.x, q.y, q.z].map(|v| v as u32);
    Some(g.index(c[0].min(d[0] - 1), c[1].min(d[1] - 1), c[2].min(d[2] - 1)))
}
