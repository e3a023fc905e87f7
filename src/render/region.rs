//! Which hole pixels can be recovered: those where the completed volume `Vc` shows a surface
//! and that surface lies in the region the ground truth covers, the input camera's frustum
//! between its near and far planes (the cut that makes `gt.ply`:
//! [`crate::cloud::PointCloud::frustum_cut`]). A hole that looks past the input camera's
//! frustum, or through it at nothing, shows a part of the room the ground truth does not have
//! and no fill rule fills; `Area^h`, `R_hole` and the 7% stop count the recoverable holes only.
//!
//! How it works: per pixel of a view, `Vc` projected there gives the class mass `m` of the
//! non-empty classes and the composited depth `Dc`; where `m` reaches the fill rule's least
//! mass, the hit depth given a hit, `(Dc - (1 - m) far) / m` (the classical fill's own depth),
//! places the surface point on the pixel's ray, and the pixel is recoverable when the input
//! camera frames that point ([`Camera::frames`], the rule of the cut). The mask is made once per
//! scene for the 20 action views ([`Region::surface_mask`]) and the splat's `resolve` and
//! `count_holes` count the holes it marks apart (`recoverable_mask` in `shaders/splat.wgsl`);
//! [`holes_in`] is the CPU count the tests compare with.

use super::ViewMaps;
use crate::camera::Camera;
use glam::{DVec3, Mat4, Vec3};

/// The input camera's frustum between `near` and `far` (metres of camera depth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    camera: Camera,
    camera_from_world: Mat4,
    near: f32,
    far: f32,
}

impl Region {
    /// The frustum of `cam` between `near` and `far`.
    pub fn frustum(cam: &Camera, near: f32, far: f32) -> Region {
        Region {
            camera: *cam,
            camera_from_world: cam.camera_from_world(),
            near,
            far,
        }
    }

    /// Whether the world point `p` is inside.
    pub fn contains(&self, p: Vec3) -> bool {
        self.camera.frames(
            self.camera_from_world.transform_point3(p),
            self.near,
            self.far,
        )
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
                z > 0.0 && self.contains(m.transform_point3(q).as_vec3())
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
            (Vec3::new(0.0, 0.0, 3.0), true),
            (Vec3::new(0.0, 0.0, 0.05), false),
            (Vec3::new(0.0, 0.0, 6.5), false),
            (Vec3::new(0.0, 0.0, -1.0), false),
            // 60 degrees across: the edge at z = 3 lies 3 tan(30) = 1.73 to the side
            (Vec3::new(1.6, 0.0, 3.0), true),
            (Vec3::new(1.9, 0.0, 3.0), false),
            (Vec3::new(0.0, -1.9, 3.0), false),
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
