//! CPU reference of `shaders/splat.wgsl` (rayon over cameras): the same arithmetic in the same
//! order, used as the test oracle and the benchmark baseline.

use super::splat::{hash_table_size, CamBand, Footprint, Params};
use super::ViewMaps;
use crate::camera::Camera;
use crate::cloud::PointCloud;
use rayon::prelude::*;

fn finite3(p: [f32; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

fn cell_hash(p: [f32; 3], inv_cell: f32, mask: u32) -> u32 {
    let c = p.map(|v| (v * inv_cell).floor() as i32 as u32);
    (c[0].wrapping_mul(73856093) ^ c[1].wrapping_mul(19349663) ^ c[2].wrapping_mul(83492791)) & mask
}

fn dot(m: [f32; 4], p: [f32; 3]) -> f32 {
    m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3]
}

/// Splat `cloud` into every camera, exactly as the GPU does.
pub fn splat(cloud: &PointCloud, cameras: &[Camera], fp: &Footprint) -> Vec<ViewMaps> {
    let prm = Params::new(fp, cloud.len());
    let radii: Vec<f32> = if fp.is_adaptive() {
        let mut counts = vec![0u32; hash_table_size(cloud.len())];
        for &p in &cloud.positions {
            if finite3(p) {
                counts[cell_hash(p, prm.inv_cell, prm.hash_mask) as usize] += 1;
            }
        }
        cloud
            .positions
            .par_iter()
            .map(|&p| {
                if !finite3(p) {
                    return 0.0;
                }
                let n = counts[cell_hash(p, prm.inv_cell, prm.hash_mask) as usize].max(1);
                (prm.radius_scale * prm.cell / (n as f32).sqrt()).min(prm.cell)
            })
            .collect()
    } else {
        Vec::new()
    };
    cameras
        .par_iter()
        .map(|cam| splat_one(cloud, cam, &prm, &radii))
        .collect()
}

fn splat_one(cloud: &PointCloud, cam: &Camera, prm: &Params, radii: &[f32]) -> ViewMaps {
    let c = CamBand::new(cam, 0, cam.height, 0);
    let (w, h) = (cam.width as i64, cam.height as i64);
    let mut zbuf = vec![u64::MAX; (w * h) as usize];
    for (i, &p) in cloud.positions.iter().enumerate() {
        if !finite3(p) {
            continue;
        }
        let z = dot(c.cam.m[2], p);
        if !(z > 0.0) || !z.is_finite() {
            continue;
        }
        let x = dot(c.cam.m[0], p);
        let y = dot(c.cam.m[1], p);
        let u = (c.cam.fx * x) / z + c.cam.cx;
        let v = (c.cam.fy * y) / z + c.cam.cy;
        let (hx, hy) = if prm.mode == 1 {
            (
                ((c.cam.fx * radii[i]) / z).min(prm.max_half_px),
                ((c.cam.fy * radii[i]) / z).min(prm.max_half_px),
            )
        } else {
            (prm.size as f32, prm.size as f32)
        };
        if !(u > -hx - 1.0 && u < w as f32 + hx + 1.0 && v > -hy - 1.0 && v < h as f32 + hy + 1.0) {
            continue;
        }
        let (iu, iv) = (u.floor() as i64, v.floor() as i64);
        let (mut i0, mut i1, mut j0, mut j1);
        if prm.mode == 1 {
            i0 = ((u - hx - 0.5).ceil() as i64).min(iu);
            i1 = ((u + hx - 0.5).floor() as i64).max(iu);
            j0 = ((v - hy - 0.5).ceil() as i64).min(iv);
            j1 = ((v + hy - 0.5).floor() as i64).max(iv);
        } else {
            let s = prm.size as i64;
            i0 = iu - (s - 1) / 2;
            i1 = i0 + s - 1;
            j0 = iv - (s - 1) / 2;
            j1 = j0 + s - 1;
        }
        i0 = i0.max(0);
        i1 = i1.min(w - 1);
        j0 = j0.max(0);
        j1 = j1.min(h - 1);
        let key = ((z.to_bits() as u64) << 32) | i as u64;
        for jj in j0..=j1 {
            for ii in i0..=i1 {
                let px = &mut zbuf[(jj * w + ii) as usize];
                *px = (*px).min(key);
            }
        }
    }
    let mut m = ViewMaps::empty(cam.width, cam.height);
    for (k, &key) in zbuf.iter().enumerate() {
        if key != u64::MAX {
            let idx = (key & 0xffff_ffff) as usize;
            m.depth[k] = f32::from_bits((key >> 32) as u32);
            m.rgb[k] = cloud.colors[idx];
            m.label[k] = cloud.labels[idx];
        }
    }
    m
}
