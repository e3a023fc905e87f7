//! CPU reference of [`raster`](super::raster): every pixel's ray against every triangle
//! (Moller-Trumbore), for small meshes.

use super::raster::NEAR;
use super::ViewMaps;
use crate::camera::Camera;
use crate::mesh::Mesh;
use anyhow::Result;
use glam::Vec3;
use rayon::prelude::*;

/// Moller-Trumbore from the origin along `d`: (t, b1, b2).
fn intersect(d: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Option<(f32, f32, f32)> {
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = -a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some((e2.dot(q) * inv, u, v))
}

/// CPU reference: every pixel's ray against every triangle (for small meshes).
pub fn render(mesh: &Mesh, cam: &Camera, far: f32) -> Result<ViewMaps> {
    mesh.validate("mesh")?;
    let m = cam.camera_from_world();
    let v: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| m.transform_point3(Vec3::from(*p)))
        .collect();
    let w = cam.width as usize;
    let px: Vec<(f32, [u8; 3], u8)> = (0..cam.pixels())
        .into_par_iter()
        .map(|p| {
            let d = Vec3::new(
                ((p % w) as f32 + 0.5 - cam.cx) / cam.fx,
                ((p / w) as f32 + 0.5 - cam.cy) / cam.fy,
                1.0,
            );
            let mut best: Option<(f32, usize, f32, f32)> = None;
            for (t, tri) in mesh.triangles.iter().enumerate() {
                if let Some((z, b1, b2)) = intersect(
                    d,
                    v[tri[0] as usize],
                    v[tri[1] as usize],
                    v[tri[2] as usize],
                ) {
                    if z >= NEAR && z <= far && best.is_none_or(|b| z < b.0) {
                        best = Some((z, t, b1, b2));
                    }
                }
            }
            match best {
                None => (0.0, [0; 3], 0),
                Some((z, t, b1, b2)) => {
                    let rgb = mesh.shade(t, [1.0 - b1 - b2, b1, b2]);
                    (z, rgb, mesh.tri_label[t])
                }
            }
        })
        .collect();
    let mut out = ViewMaps::empty(cam.width, cam.height);
    for (i, (d, c, l)) in px.into_iter().enumerate() {
        out.depth[i] = d;
        out.rgb[i] = c;
        out.label[i] = l;
    }
    Ok(out)
}
