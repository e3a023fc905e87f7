//! Analytic box scenes and their exact CPU ray caster.
//!
//! A scene is a list of axis-aligned boxes, each with a label and a base color. A ray hits a box
//! at its entry face from outside, or at its exit face from inside (so a room is one box seen from
//! within). Shading is a fixed function of the face normal and a world-space checker, so colors
//! are deterministic and vary across surfaces.

use crate::camera::Camera;
use crate::labels;
use crate::render::ViewMaps;
use glam::Vec3;
use rayon::prelude::*;

/// One axis-aligned box.
#[derive(Clone, Copy, Debug)]
pub struct AaBox {
    pub min: Vec3,
    pub max: Vec3,
    pub label: u8,
    pub color: [u8; 3],
}

/// A hit: ray parameter, point, outward normal of the face seen, box index.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    pub point: Vec3,
    pub normal: Vec3,
    pub index: usize,
}

/// A scene of boxes.
#[derive(Clone, Debug, Default)]
pub struct BoxScene {
    pub boxes: Vec<AaBox>,
}

impl BoxScene {
    /// A 6 x 2.8 x 6.5 m room (x in [-3, 3], y in [0, 2.8], z in [-3, 3.5]) with furniture
    /// that occludes parts of the floor and walls from the default input view.
    pub fn demo_room() -> Self {
        let b = |min: [f32; 3], max: [f32; 3], label: &str, color: [u8; 3]| AaBox {
            min: Vec3::from(min),
            max: Vec3::from(max),
            label: labels::parse(label).unwrap(),
            color,
        };
        BoxScene {
            boxes: vec![
                b([-3.0, 0.0, -3.0], [3.0, 2.8, 3.5], "wall", [200, 190, 170]),
                b([-3.0, -0.1, -3.0], [3.0, 0.0, 3.5], "floor", [150, 110, 70]),
                b(
                    [-3.0, 2.8, -3.0],
                    [3.0, 2.9, 3.5],
                    "ceiling",
                    [235, 235, 235],
                ),
                b(
                    [-1.2, 0.9, -3.02],
                    [0.2, 2.0, -2.99],
                    "window",
                    [120, 180, 230],
                ),
                b([-0.9, 0.0, -0.6], [0.4, 0.75, 0.3], "table", [90, 140, 60]),
                b(
                    [1.2, 0.0, -3.0],
                    [2.6, 1.9, -2.4],
                    "furniture",
                    [60, 90, 110],
                ),
                b([-2.9, 0.0, -1.9], [-1.9, 0.8, 0.2], "sofa", [150, 60, 150]),
                b([0.6, 0.0, 0.6], [1.1, 0.9, 1.1], "chair", [200, 50, 40]),
                b(
                    [-0.3, 0.75, -0.3],
                    [-0.1, 0.95, -0.1],
                    "objects",
                    [230, 200, 20],
                ),
            ],
        }
    }

    /// Nearest hit along `origin + t * dir` with `t > t_min`.
    pub fn first_hit(&self, origin: Vec3, dir: Vec3, t_min: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (k, b) in self.boxes.iter().enumerate() {
            let inv = dir.recip();
            let t0 = (b.min - origin) * inv;
            let t1 = (b.max - origin) * inv;
            let tn = t0.min(t1);
            let tf = t0.max(t1);
            let near = tn.max_element();
            let far = tf.min_element();
            if !(near <= far) {
                continue;
            }
            let (t, axis_t) = if near > t_min {
                (near, tn)
            } else if far > t_min {
                (far, tf)
            } else {
                continue;
            };
            if best.is_some_and(|h| h.t <= t) {
                continue;
            }
            // The face is the axis whose slab bound equals t.
            let axis = (0..3)
                .min_by(|&a, &c| {
                    (axis_t[a] - t)
                        .abs()
                        .partial_cmp(&(axis_t[c] - t).abs())
                        .unwrap()
                })
                .unwrap();
            let mut n = Vec3::ZERO;
            // Entering: normal faces the ray; exiting (inside a room): normal faces inwards.
            n[axis] = if dir[axis] > 0.0 { -1.0 } else { 1.0 };
            best = Some(Hit {
                t,
                point: origin + dir * t,
                normal: n,
                index: k,
            });
        }
        best
    }

    /// Shaded color of a hit.
    pub fn shade(&self, h: &Hit) -> [u8; 3] {
        let light = Vec3::new(0.3, 0.8, 0.5).normalize();
        let lambert = 0.55 + 0.45 * h.normal.dot(light).abs();
        let c = (h.point * 4.0).floor();
        let checker = if (c.x + c.y + c.z).rem_euclid(2.0) < 1.0 {
            1.0
        } else {
            0.85
        };
        self.boxes[h.index]
            .color
            .map(|v| (v as f32 * lambert * checker).round().clamp(0.0, 255.0) as u8)
    }

    /// Exact depth / color / label maps at `cam` (depth = camera z; 0 where nothing is hit
    /// or beyond `far`).
    pub fn render(&self, cam: &Camera, far: f32) -> ViewMaps {
        let rot = glam::Mat3::from_mat4(cam.world_from_camera);
        let origin = cam.position();
        let w = cam.width as usize;
        let mut m = ViewMaps::empty(cam.width, cam.height);
        let rows: Vec<_> = (0..cam.height as usize)
            .into_par_iter()
            .map(|j| {
                let mut row = Vec::with_capacity(w);
                for i in 0..w {
                    let d = Vec3::new(
                        (i as f32 + 0.5 - cam.cx) / cam.fx,
                        (j as f32 + 0.5 - cam.cy) / cam.fy,
                        1.0,
                    );
                    let hit = self.first_hit(origin, rot * d, 1e-4);
                    row.push(match hit {
                        Some(h) if h.t <= far => (h.t, self.shade(&h), self.boxes[h.index].label),
                        _ => (0.0, [0; 3], 0),
                    });
                }
                row
            })
            .collect();
        for (j, row) in rows.into_iter().enumerate() {
            for (i, (d, c, l)) in row.into_iter().enumerate() {
                m.depth[j * w + i] = d;
                m.rgb[j * w + i] = c;
                m.label[j * w + i] = l;
            }
        }
        m
    }

    /// Whether `p` is the first surface seen from `eye` (within `tol` meters).
    pub fn visible_from(&self, eye: Vec3, p: Vec3, tol: f32) -> bool {
        let d = p - eye;
        let len = d.length();
        match self.first_hit(eye, d / len, 1e-4) {
            Some(h) => h.t >= len - tol,
            None => true,
        }
    }
}

impl BoxScene {
    /// `n` points sampled uniformly by area over every box face (seeded, deterministic), with
    /// the face's shaded color and the box's label.
    pub fn sample_surface(&self, n: usize, seed: u64) -> crate::cloud::PointCloud {
        // Faces: (box, axis, side); area of the face = product of the other two extents.
        let mut faces = Vec::new();
        for (k, b) in self.boxes.iter().enumerate() {
            let ext = b.max - b.min;
            for axis in 0..3 {
                let area = ext[(axis + 1) % 3] * ext[(axis + 2) % 3];
                for side in 0..2 {
                    faces.push((k, axis, side, area as f64));
                }
            }
        }
        let total: f64 = faces.iter().map(|f| f.3).sum();
        let mut state = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut cloud = crate::cloud::PointCloud::with_capacity(n);
        let mut acc = Vec::with_capacity(faces.len());
        let mut run = 0.0;
        for f in &faces {
            run += f.3 / total;
            acc.push(run);
        }
        for _ in 0..n {
            let r = next();
            let fi = acc.partition_point(|&a| a < r).min(faces.len() - 1);
            let (k, axis, side, _) = faces[fi];
            let b = &self.boxes[k];
            let mut p = Vec3::ZERO;
            for a in 0..3 {
                p[a] = b.min[a] + (b.max[a] - b.min[a]) * next() as f32;
            }
            p[axis] = if side == 0 { b.min[axis] } else { b.max[axis] };
            let mut normal = Vec3::ZERO;
            normal[axis] = if side == 0 { -1.0 } else { 1.0 };
            let hit = Hit {
                t: 0.0,
                point: p,
                normal,
                index: k,
            };
            cloud.push(p.to_array(), self.shade(&hit), b.label);
        }
        cloud
    }
}

/// The default input camera of [`BoxScene::demo_room`]: 640x480 NYU intrinsics near the front
/// wall, looking down into the room.
pub fn demo_input_camera() -> Camera {
    Camera::look_at(
        Vec3::new(0.3, 1.6, 3.1),
        Vec3::new(-0.2, 0.7, -1.0),
        Vec3::Y,
        crate::camera::Intrinsics::default_input(),
    )
    .expect("valid look-at")
}
