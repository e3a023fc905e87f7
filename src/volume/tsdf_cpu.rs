//! CPU reference of [`tsdf`](super::tsdf): SSCNet's direct cube search, same conventions.

use super::tsdf::check;
use super::Grid;
use crate::camera::Camera;
use crate::formats::png::DepthImage;
use anyhow::Result;
use glam::Vec3;

/// CPU reference: SSCNet's direct cube search, same conventions.
pub fn encode(depth: &DepthImage, cam: &Camera, grid: &Grid, margin: u32) -> Result<Vec<f32>> {
    check(depth, cam, grid)?;
    let dims = grid.dims.map(|d| d as i64);
    let mut surface = vec![false; grid.voxels()];
    let m = cam.world_from_camera;
    for p in 0..cam.pixels() {
        let z = depth.data[p];
        if !(z > 0.0) || z > 1e6 {
            continue;
        }
        let (i, j) = (
            (p % cam.width as usize) as f32 + 0.5,
            (p / cam.width as usize) as f32 + 0.5,
        );
        let c = Vec3::new((i - cam.cx) * z / cam.fx, (j - cam.cy) * z / cam.fy, z);
        let w = m.transform_point3(c);
        let g = ((w - Vec3::from(grid.origin)) / grid.voxel_size).floor();
        if (0..3).all(|k| g[k] >= 0.0 && (g[k] as i64) < dims[k]) {
            surface[grid.index(g.x as u32, g.y as u32, g.z as u32)] = true;
        }
    }
    let cw = cam.camera_from_world();
    let mg = margin as i64;
    let mut out = vec![0f32; grid.voxels()];
    for x in 0..dims[0] {
        for y in 0..dims[1] {
            for z in 0..dims[2] {
                let w = Vec3::from(grid.origin)
                    + (Vec3::new(x as f32, y as f32, z as f32) + 0.5) * grid.voxel_size;
                let c = cw.transform_point3(w);
                let mut t = 1.0f32;
                if c.z > 0.0 {
                    let u = cam.fx * c.x / c.z + cam.cx;
                    let v = cam.fy * c.y / c.z + cam.cy;
                    if u >= 0.0 && v >= 0.0 && u < cam.width as f32 && v < cam.height as f32 {
                        let d = depth.data
                            [v.floor() as usize * cam.width as usize + u.floor() as usize];
                        if d == 0.0 {
                            t = -1.0;
                        } else if d > 0.0 && d <= 10.0 {
                            let ray = (1.0 + (c.x / c.z).powi(2) + (c.y / c.z).powi(2)).sqrt();
                            let dist = (d - c.z) * ray;
                            let sign = if dist >= 0.0 { 1.0 } else { -1.0 };
                            t = sign;
                            if dist.abs() < 2.0 * margin as f32 * grid.voxel_size {
                                for ix in (x - mg).max(0)..(x + mg + 1).min(dims[0]) {
                                    for iy in (y - mg).max(0)..(y + mg + 1).min(dims[1]) {
                                        for iz in (z - mg).max(0)..(z + mg + 1).min(dims[2]) {
                                            if surface[grid.index(ix as u32, iy as u32, iz as u32)]
                                            {
                                                let d2 = ((x - ix).pow(2)
                                                    + (y - iy).pow(2)
                                                    + (z - iz).pow(2))
                                                    as f32;
                                                let val = d2.sqrt() / margin as f32;
                                                if val < t.abs() {
                                                    t = val * sign;
                                                }
                                            }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                let s = if t >= 0.0 { 1.0 } else { -1.0 };
                out[grid.index(x as u32, y as u32, z as u32)] = s * (1.0 - t.abs()).max(0.001);
            }
        }
    }
    Ok(out)
}
