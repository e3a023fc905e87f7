//! Float reference of the observed volume's column walk (`shaders/complete_volume.wgsl`,
//! [`ObservedVolume`](super::stages::ObservedVolume)): the oracle its test compares the kernel
//! with, and the place to read the rule in plain Rust.

use crate::gpu::kernels::complete_volume::Params;
use rayon::prelude::*;

const FLOOR: u32 = 2;
const WALL: u32 = 3;

/// `(V, S)` of the column walk: per voxel (X,Y,Z) the empty probability and per voxel
/// `p.channels` logits, from the voxelized occupancy and labels, the TSDF (observed free space
/// where > 0) and, with `p.relabel`, per voxel classes (0 = keep).
pub fn complete_columns(
    p: &Params,
    occupancy: &[f32],
    labels: &[f32],
    tsdf: &[f32],
    classes: &[u32],
) -> (Vec<f32>, Vec<f32>) {
    let [dx, dy, dz] = p.dims.map(|d| d as usize);
    let ch = p.channels as usize;
    // per column (x, z): its Y values of V and Y x C logits, bottom first
    let cols: Vec<(Vec<f32>, Vec<f32>)> = (0..dx * dz)
        .into_par_iter()
        .map(|col| {
            let (x, z) = (col / dz, col % dz);
            let mut v = vec![0.0f32; dy];
            let mut s = vec![0.0f32; dy * ch];
            let mut walls = 0u32;
            for y in (0..dy).rev() {
                let i = (x * dy + y) * dz + z;
                let (empty, own) = if occupancy[i] > 0.0 {
                    let l = labels[i] as u32;
                    if l == WALL {
                        walls += 1;
                    }
                    (p.occupied_v, l)
                } else if tsdf[i] > 0.0 {
                    (p.free_v, 0)
                } else if y == 0 {
                    (p.occupied_v, FLOOR)
                } else if walls >= p.wall_run {
                    (p.occupied_v, WALL)
                } else {
                    (p.unknown_v, 0)
                };
                let label = if p.relabel != 0 && empty < 0.5 && classes[i] != 0 {
                    classes[i]
                } else {
                    own
                };
                v[y] = empty;
                s[y * ch + label as usize] = p.logit;
            }
            (v, s)
        })
        .collect();
    let mut v = vec![0.0f32; dx * dy * dz];
    let mut s = vec![0.0f32; dx * dy * dz * ch];
    for (col, (cv, cs)) in cols.iter().enumerate() {
        let (x, z) = (col / dz, col % dz);
        for y in 0..dy {
            let i = (x * dy + y) * dz + z;
            v[i] = cv[y];
            s[i * ch..(i + 1) * ch].copy_from_slice(&cs[y * ch..(y + 1) * ch]);
        }
    }
    (v, s)
}
