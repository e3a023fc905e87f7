//! Which hole pixels can be recovered: those where the completed volume `Vc` shows a surface
//! and that surface lies in the region the ground truth covers, the input camera's frustum
//! between its near and far planes (the cut that makes `gt.ply`:
//! [`crate::cloud::PointCloud::frustum_cut`]). A hole that looks past the input camera's
//! frustum, or through it at nothing, shows a part of the room the ground truth does not have
//! and no fill rule fills; `Area^h`, `R_hole` and the 7% stop count the recoverable holes only.
//!
//! How it works: the frustum is six planes in world coordinates, each `n . p + w >= 0` inside.
//! Per pixel of a view, `Vc` projected there gives the class mass `m` of the non-empty classes
//! and the composited depth `Dc`; where `m` reaches the fill rule's least mass, the hit depth
//! given a hit, `(Dc - (1 - m) far) / m` (the classical fill's own depth), places the surface
//! point on the pixel's ray, and the pixel is recoverable when that point is inside all six
//! planes. The mask is made once per scene for the 20 action views ([`Region::surface_mask`],
//! f64) and the splat's `resolve` and `count_holes` count the holes it marks apart
//! (`recoverable_mask` in `shaders/splat.wgsl`); [`holes_in`] is the CPU count the tests
//! compare with.

use super::ViewMaps;
use crate::camera::Camera;
use glam::{DMat4, DVec3, DVec4};

/// The input camera's frustum between `near` and `far` (metres of camera depth), as six
/// inward planes in world coordinates (`[nx, ny, nz, w]`, unit normals).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    pub planes: [[f64; 4]; 6],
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
            let len = wn.length().max(1e-300);
            [wn.x / len, wn.y / len, wn.z / len, off / len]
        });
        Region { planes }
    }

    /// Whether the world point `p` is inside (on a plane counts).
    pub fn contains(&self, p: DVec3) -> bool {
        self.planes
            .iter()
            .all(|q| q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3] >= 0.0)
    }

    /// Per pixel of `cam` (row-major), whether `Vc` projected there (composited depth `depth`,
    /// class probabilities `seg`, `channels` per pixel, class 0 empty) shows a surface of at
    /// least `min_mass` non-empty mass whose hit point lies inside the region.
    pub fn surface_mask(
        &self,
        cam: &Camera,
        depth: &[f32],
        seg: &[f32],
        channels: usize,
        far: f32,
        min_mass: f32,
    ) -> Vec<bool> {
        let m = cam.world_from_camera.as_dmat4();
        let w = cam.width as usize;
        (0..depth.len())
            .map(|p| {
                let mass: f64 = seg[p * channels + 1..(p + 1) * channels]
                    .iter()
                    .map(|&s| s as f64)
                    .sum();
                if mass < min_mass as f64 || mass <= 0.0 {
                    return false;
                }
                let z = (depth[p] as f64 - (1.0 - mass) * far as f64) / mass;
                let q = DVec3::new(
                    ((p % w) as f64 + 0.5 - cam.cx as f64) / cam.fx as f64 * z,
                    ((p / w) as f64 + 0.5 - cam.cy as f64) / cam.fy as f64 * z,
                    z,
                );
                z > 0.0 && self.contains(m.transform_point3(q))
            })
            .collect()
    }
}

/// The recoverable holes of `maps` (depth 0) by `mask` (one flag a pixel).
pub fn holes_in(mask: &[bool], maps: &ViewMaps) -> u64 {
    mask.iter()
        .zip(&maps.depth)
        .filter(|(m, d)| **m && **d == 0.0)
        .count() as u64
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
    fn the_frustum_holds_what_the_input_camera_sees_between_its_planes() {
        let input = cam(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0));
        let r = Region::frustum(&input, 0.1, 6.0);
        for (p, inside) in [
            (DVec3::new(0.0, 0.0, 3.0), true),
            (DVec3::new(0.0, 0.0, 0.05), false),
            (DVec3::new(0.0, 0.0, 6.5), false),
            (DVec3::new(0.0, 0.0, -1.0), false),
            // 60 degrees across: the edge at z = 3 lies 3 tan(30) = 1.73 to the side
            (DVec3::new(1.6, 0.0, 3.0), true),
            (DVec3::new(1.9, 0.0, 3.0), false),
            (DVec3::new(0.0, -1.9, 3.0), false),
        ] {
            assert_eq!(r.contains(p), inside, "{p}");
        }
    }

    #[test]
    fn a_surface_counts_where_it_is_massive_enough_and_inside() {
        let input = cam(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0));
        let r = Region::frustum(&input, 0.1, 6.0);
        // a view from the side of the frustum, its centre ray along -x through z = 3
        let side = cam(Vec3::new(3.0, 0.0, 3.0), Vec3::new(0.0, 0.0, 3.0));
        let n = 16 * 16;
        let far = 6.0;
        let centre = 8 * 16 + 8;
        // three maps: a surface 3 m along every ray (at x ~ 0: inside), 0.5 m along (x = 2.5:
        // outside), and no surface at all
        let c = 3;
        let one = |z: f32, mass: f32| {
            let depth = vec![mass * z + (1.0 - mass) * far; n];
            let seg: Vec<f32> = (0..n)
                .flat_map(|_| [1.0 - mass, mass * 0.5, mass * 0.5])
                .collect();
            r.surface_mask(&side, &depth, &seg, c, far, 0.5)
        };
        assert!(one(3.0, 1.0)[centre]);
        assert!(one(3.0, 0.6)[centre], "the hit depth given a hit");
        assert!(!one(0.5, 1.0)[centre]);
        assert!(!one(3.0, 0.4)[centre], "too little mass");
    }
}
