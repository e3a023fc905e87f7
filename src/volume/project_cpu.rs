//! Float64 CPU reference of the projection layer (rayon over pixels): the same traversal and
//! closed forms as `shaders/project.wgsl`, used as test oracle and benchmark baseline.

use super::project::{ProjMaps, Volume};
use crate::camera::Camera;
use glam::DVec3;
use rayon::prelude::*;

/// Transmittance below which a ray stops (as in the kernel).
pub const T_STOP: f64 = 1e-7;

/// One voxel on a ray: linear index and the camera z where the ray enters it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub voxel: usize,
    pub depth: f64,
}

/// Origin and direction (scaled so that t is camera z) of the ray through pixel `(i, j)`.
pub fn pixel_ray(cam: &Camera, i: u32, j: u32) -> (DVec3, DVec3) {
    let m = cam.world_from_camera.as_dmat4();
    let d = DVec3::new(
        (i as f64 + 0.5 - cam.cx as f64) / cam.fx as f64,
        (j as f64 + 0.5 - cam.cy as f64) / cam.fy as f64,
        1.0,
    );
    (m.w_axis.truncate(), m.transform_vector3(d))
}

/// Amanatides-Woo walk of a ray through the grid: the voxels it crosses with non-zero length.
pub fn walk(vol: &Volume, origin: DVec3, dir: DVec3) -> Vec<Step> {
    let g = vol.grid;
    let s = g.voxel_size as f64;
    let lo = DVec3::from(g.origin.map(|v| v as f64));
    let dims = [g.dims[0] as i64, g.dims[1] as i64, g.dims[2] as i64];
    let hi = lo + DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * s;
    let inv = dir.recip();
    let (ta, tb) = ((lo - origin) * inv, (hi - origin) * inv);
    let (tn, tf) = (ta.min(tb), ta.max(tb));
    let t_enter = tn.max_element().max(0.0);
    let t_exit = tf.min_element();
    let mut out = Vec::new();
    if !(t_enter < t_exit) {
        return out;
    }
    let p = origin + dir * t_enter;
    let mut cell = [0i64; 3];
    let (mut step, mut t_max, mut t_delta) = ([0i64; 3], [f64::MAX; 3], [f64::MAX; 3]);
    for a in 0..3 {
        cell[a] = (((p[a] - lo[a]) / s).floor() as i64).clamp(0, dims[a] - 1);
        if dir[a] > 0.0 {
            step[a] = 1;
            t_max[a] = (lo[a] + (cell[a] + 1) as f64 * s - origin[a]) * inv[a];
            t_delta[a] = s * inv[a];
        } else if dir[a] < 0.0 {
            step[a] = -1;
            t_max[a] = (lo[a] + cell[a] as f64 * s - origin[a]) * inv[a];
            t_delta[a] = -s * inv[a];
        }
    }
    let mut t = t_enter;
    loop {
        let voxel = ((cell[0] * dims[1] + cell[1]) * dims[2] + cell[2]) as usize;
        // Voxels the ray only touches (zero length: an edge, or a start on a face) do not count.
        if t_max.iter().copied().fold(f64::MAX, f64::min) > t {
            out.push(Step { voxel, depth: t });
        }
        let mut a = 0;
        if t_max[1] < t_max[a] {
            a = 1;
        }
        if t_max[2] < t_max[a] {
            a = 2;
        }
        t = t_max[a];
        cell[a] += step[a];
        t_max[a] += t_delta[a];
        if cell[a] < 0 || cell[a] >= dims[a] {
            return out;
        }
    }
}

fn softmax(s: &[f32]) -> Vec<f64> {
    let m = s.iter().fold(f64::MIN, |m, &v| m.max(v as f64));
    let e: Vec<f64> = s.iter().map(|&v| (v as f64 - m).exp()).collect();
    let sum: f64 = e.iter().sum();
    e.iter().map(|v| v / sum).collect()
}

/// Per voxel the softmax of its logits in f64, (X,Y,Z,C) like `vol.s`.
pub fn sigma_volume(vol: &Volume) -> Vec<f64> {
    vol.s
        .par_chunks(vol.channels)
        .flat_map_iter(softmax)
        .collect()
}

/// Forward pass in f64 (results rounded to f32 maps).
pub fn forward(vol: &Volume, cameras: &[Camera], far: f32) -> Vec<ProjMaps> {
    let c = vol.channels;
    let sigma = sigma_volume(vol);
    cameras
        .iter()
        .map(|cam| {
            let px: Vec<(f64, Vec<f64>)> = (0..cam.pixels())
                .into_par_iter()
                .map(|p| {
                    let (o, d) = pixel_ray(cam, p as u32 % cam.width, p as u32 / cam.width);
                    let (mut depth, mut trans, mut seg) = (0.0, 1.0, vec![0.0; c]);
                    for st in walk(vol, o, d) {
                        let v = vol.v[st.voxel] as f64;
                        let pk = (1.0 - v) * trans;
                        depth += pk * st.depth;
                        for k in 0..c {
                            seg[k] += pk * sigma[st.voxel * c + k];
                        }
                        trans *= v;
                        if trans < T_STOP {
                            break;
                        }
                    }
                    (depth + trans * far as f64, seg)
                })
                .collect();
            ProjMaps {
                width: cam.width,
                height: cam.height,
                depth: px.iter().map(|p| p.0 as f32).collect(),
                seg: px
                    .iter()
                    .flat_map(|p| p.1.iter().map(|&v| v as f32))
                    .collect(),
            }
        })
        .collect()
}

/// Backward pass in f64: (dL/dV, dL/ds) for `L = sum G depth + sum GS seg`.
pub fn backward(
    vol: &Volume,
    cameras: &[Camera],
    far: f32,
    grad_depth: &[Vec<f32>],
    grad_seg: Option<&[Vec<f32>]>,
) -> (Vec<f64>, Vec<f64>) {
    let c = vol.channels;
    let n = vol.v.len();
    let sigma = sigma_volume(vol);
    let rays: Vec<(usize, usize)> = cameras
        .iter()
        .enumerate()
        .flat_map(|(k, cam)| (0..cam.pixels()).map(move |p| (k, p)))
        .collect();
    rays.par_iter()
        .fold(
            || (vec![0.0; n], vec![0.0; n * c]),
            |(mut gv, mut gs), &(k, p)| {
                let cam = &cameras[k];
                let (o, d) = pixel_ray(cam, p as u32 % cam.width, p as u32 / cam.width);
                let mut steps = walk(vol, o, d);
                let mut ts = Vec::with_capacity(steps.len());
                let mut trans = 1.0;
                for st in &steps {
                    ts.push(trans);
                    trans *= vol.v[st.voxel] as f64;
                    if trans < T_STOP {
                        break;
                    }
                }
                steps.truncate(ts.len());
                let g = grad_depth[k][p] as f64;
                let gsp: Vec<f64> = match grad_seg {
                    Some(gsm) => gsm[k][p * c..(p + 1) * c]
                        .iter()
                        .map(|&x| x as f64)
                        .collect(),
                    None => vec![0.0; c],
                };
                let (mut a, mut e) = (far as f64, vec![0.0; c]);
                for (i, st) in steps.iter().enumerate().rev() {
                    let v = vol.v[st.voxel] as f64;
                    let sg = &sigma[st.voxel * c..(st.voxel + 1) * c];
                    let pk = (1.0 - v) * ts[i];
                    let mut dv = g * (a - st.depth);
                    let dot: f64 = (0..c).map(|q| sg[q] * gsp[q]).sum();
                    for q in 0..c {
                        dv += gsp[q] * (e[q] - sg[q]);
                        gs[st.voxel * c + q] += pk * sg[q] * (gsp[q] - dot);
                        e[q] = (1.0 - v) * sg[q] + v * e[q];
                    }
                    gv[st.voxel] += ts[i] * dv;
                    a = (1.0 - v) * st.depth + v * a;
                }
                (gv, gs)
            },
        )
        .reduce(
            || (vec![0.0; n], vec![0.0; n * c]),
            |(mut a, mut b), (x, y)| {
                a.iter_mut().zip(&x).for_each(|(p, q)| *p += q);
                b.iter_mut().zip(&y).for_each(|(p, q)| *p += q);
                (a, b)
            },
        )
}
