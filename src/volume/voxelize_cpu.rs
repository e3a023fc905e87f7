//! CPU references of [`voxelize`](super::voxelize): the label histogram and majority rule, and
//! SSCNet's ground-truth down-sampling.

use super::voxelize::{Voxels, L};
use super::Grid;
use crate::cloud::PointCloud;
use anyhow::Result;

/// CPU reference of [`voxelize`](super::voxelize::voxelize).
pub fn voxelize(cloud: &PointCloud, grid: &Grid) -> Voxels {
    let mut hist = vec![[0u32; L]; grid.voxels()];
    let inv = 1.0 / grid.voxel_size;
    for (p, &l) in cloud.positions.iter().zip(&cloud.labels) {
        let c: [f32; 3] = std::array::from_fn(|k| ((p[k] - grid.origin[k]) * inv).floor());
        if (0..3).all(|k| c[k] >= 0.0 && c[k] < grid.dims[k] as f32) {
            hist[grid.index(c[0] as u32, c[1] as u32, c[2] as u32)][(l as usize).min(L - 1)] += 1;
        }
    }
    let mut out = Voxels {
        occupancy: Vec::with_capacity(hist.len()),
        labels: Vec::with_capacity(hist.len()),
    };
    for h in &hist {
        let total: u32 = h.iter().sum();
        let mut best = (0usize, 0u32);
        for (l, &n) in h.iter().enumerate().skip(1) {
            if n > best.1 {
                best = (l, n);
            }
        }
        out.occupancy.push(if total > 0 { 1.0 } else { 0.0 });
        out.labels.push(best.0 as f32);
    }
    out
}

/// CPU reference of [`downsample_labels`](super::voxelize::downsample_labels).
pub fn downsample_labels(labels: &[f32], grid: &Grid, f: u32) -> Result<Vec<f32>> {
    let c = grid.downsampled(f)?;
    let mut out = Vec::with_capacity(c.voxels());
    for bx in 0..c.dims[0] {
        for by in 0..c.dims[1] {
            for bz in 0..c.dims[2] {
                let mut counts = [0u32; L];
                for d in 0..f * f * f {
                    let (x, y, z) = (bx * f + d / (f * f), by * f + (d / f) % f, bz * f + d % f);
                    counts[(labels[grid.index(x, y, z)] as usize).min(L - 1)] += 1;
                }
                let mut best = (0usize, 0u32);
                for (l, &n) in counts.iter().enumerate().skip(1) {
                    if n > best.1 {
                        best = (l, n);
                    }
                }
                let empty = counts[0] as f32 > 0.95 * (f * f * f) as f32;
                out.push(if empty { 0.0 } else { best.0 as f32 });
            }
        }
    }
    Ok(out)
}
