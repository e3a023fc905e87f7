//! Which hole pixels can be recovered: those whose ray passes through the region the ground
//! truth covers, the input camera's frustum between its near and far planes (the cut that
//! makes `gt.ply`: [`crate::cloud::PointCloud::frustum_cut`]). A hole whose ray never enters it
//! looks past the input camera's frustum, where the ground truth has nothing and nothing
//! should be filled; `Area^h`, `R_hole` and the 7% stop count the recoverable holes only.
//!
//! How it works: the frustum is six planes in world coordinates, each `n . p + w >= 0` inside.
//! A pixel's ray `o + t d` (from the camera centre through the pixel centre, `t >= 0`) is
//! clipped against each plane in turn; it meets the frustum when the interval of `t` that is
//! left is not empty. The splat's `resolve` and `count_holes` run the same test in f32 on
//! every hole pixel (`ray_meets_region` in `shaders/splat.wgsl`); [`Region::meets`] here is
//! its f64 reference, and [`Region::mask`] the per-pixel mask the step pictures show.

use crate::camera::Camera;
use glam::{DMat4, DVec3, DVec4};

/// The input camera's frustum between `near` and `far` (metres of camera depth), as six
/// inward planes in world coordinates (`[nx, ny, nz, w]`, unit normals).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    pub planes: [[f32; 4]; 6],
}

impl Region {
    /// The frustum of `cam` between `near` and `far`: depth in `[near, far]` and the
    /// projection inside the image, `0 <= u <= width`, `0 <= v <= height`.
    pub fn frustum(cam: &Camera, near: f32, far: f32) -> Region {
        let (fx, fy, cx, cy) = (cam.fx as f64, cam.fy as f64, cam.cx as f64, cam.cy as f64);
        let (w, h) = (cam.width as f64, cam.height as f64);
        // camera-frame planes: n . q + w >= 0 inside
        let local = [
            DVec4::new(0.0, 0.0, 1.0, -(near as f64)),
            DVec4::new(0.0, 0.0, -1.0, far as f64),
            DVec4::new(fx, 0.0, cx, 0.0),
            DVec4::new(-fx, 0.0, w - cx, 0.0),
            DVec4::new(0.0, fy, cy, 0.0),
            DVec4::new(0.0, -fy, h - cy, 0.0),
        ];
        // q = R p + t: n . (R p + t) + w = (R^T n) . p + (n . t + w)
        let m: DMat4 = cam.world_from_camera.as_dmat4().inverse();
        let planes = local.map(|l| {
            let n = l.truncate();
            let wn = m.transpose().transform_vector3(n);
            let off = n.dot(m.w_axis.truncate()) + l.w;
            let len = wn.length().max(1e-30);
            [
                (wn.x / len) as f32,
                (wn.y / len) as f32,
                (wn.z / len) as f32,
                (off / len) as f32,
            ]
        });
        Region { planes }
    }

    /// Whether the ray `o + t d`, `t >= 0`, meets the region (f64).
    pub fn meets(&self, o: DVec3, d: DVec3) -> bool {
        let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
        for p in &self.planes {
            let n = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let a = n.dot(o) + p[3] as f64;
            let b = n.dot(d);
            if b.abs() < 1e-12 {
                if a < 0.0 {
                    return false;
                }
            } else if b > 0.0 {
                lo = lo.max(-a / b);
            } else {
                hi = hi.min(-a / b);
            }
        }
        lo <= hi
    }

    /// Per pixel of `cam` (row-major), whether its ray through the pixel centre meets the
    /// region.
    pub fn mask(&self, cam: &Camera) -> Vec<bool> {
        let m = cam.world_from_camera.as_dmat4();
        let o = m.w_axis.truncate();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut out = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let dc = DVec3::new(
                    (i as f64 + 0.5 - cam.cx as f64) / cam.fx as f64,
                    (j as f64 + 0.5 - cam.cy as f64) / cam.fy as f64,
                    1.0,
                );
                out.push(self.meets(o, m.transform_vector3(dc)));
            }
        }
        out
    }

    /// The recoverable holes of `maps` (depth 0) at `cam`.
    pub fn holes_in(&self, cam: &Camera, maps: &super::ViewMaps) -> u64 {
        self.mask(cam)
            .iter()
            .zip(&maps.depth)
            .filter(|(m, d)| **m && **d == 0.0)
            .count() as u64
    }
}

/// Hole pixels per camera: all of them, and those that can be recovered (equal to `all` when
/// no region was given).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Holes {
    pub all: Vec<u64>,
    pub recoverable: Vec<u64>,
}

impl Holes {
    /// `Area^h` summed over the cameras: (all, recoverable).
    pub fn area(&self) -> (u64, u64) {
        (self.all.iter().sum(), self.recoverable.iter().sum())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use glam::Vec3;

    fn cam(eye: Vec3, target: Vec3) -> Camera {
        Camera::look_at(eye, target, Vec3::Y, Intrinsics::square_fov(16, 60.0)).unwrap()
    }

    #[test]
    fn rays_through_the_frustum_meet_it_and_others_do_not() {
        let input = cam(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0));
        let r = Region::frustum(&input, 0.1, 6.0);
        // the input camera's own rays all meet it
        assert!(r.mask(&input).iter().all(|&m| m));
        // a camera behind the input one looking away sees none of it
        let away = cam(Vec3::new(0.0, 0.0, -1.0), Vec3::new(0.0, 0.0, -5.0));
        assert!(r.mask(&away).iter().all(|&m| !m));
        // a camera far to the side looking across it: the middle rays cross it, the rays at
        // the edges of its view pass above, below, in front of and beyond it
        let side = cam(Vec3::new(10.0, 0.0, 3.0), Vec3::new(0.0, 0.0, 3.0));
        let m = r.mask(&side);
        assert!(m[8 * 16 + 8] && !m[0] && !m[15] && !m[16 * 16 - 1]);
        // a ray from inside the frustum meets it; one starting past the far plane, going
        // sideways, does not
        assert!(r.meets(DVec3::new(0.0, 0.0, 5.9), DVec3::X));
        assert!(!r.meets(DVec3::new(0.0, 0.0, 6.1), DVec3::X));
    }
}
