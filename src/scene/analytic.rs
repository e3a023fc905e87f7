//! Analytic box scenes and their exact CPU ray caster.
//!
//! A scene is a list of axis-aligned boxes, each with a label and a base color. A ray hits a box
//! at its entry face from outside, or at its exit face from inside (so a room is one box seen from
//! within). Shading is a fixed function of the face normal and a world-space checker, so colors
//! are deterministic and vary across surfaces.

use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::labels;
use crate::mesh::Mesh;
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
    /// The faces of every box of a box scene, two triangles each, in the box's color.
    pub fn mesh(&self) -> Mesh {
        let mut m = Mesh::default();
        for b in &self.boxes {
            let mat = m.materials.len() as u32;
            m.materials.push(crate::mesh::Material {
                color: b.color,
                texture: None,
            });
            let c = |x: usize, y: usize, z: usize| {
                [
                    [b.min.x, b.max.x][x],
                    [b.min.y, b.max.y][y],
                    [b.min.z, b.max.z][z],
                ]
            };
            let faces = [
                [c(0, 0, 0), c(0, 1, 0), c(0, 1, 1), c(0, 0, 1)],
                [c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1)],
                [c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)],
                [c(0, 1, 0), c(1, 1, 0), c(1, 1, 1), c(0, 1, 1)],
                [c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0)],
                [c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)],
            ];
            for f in faces {
                let v0 = m.positions.len() as u32;
                for p in f {
                    m.positions.push(p);
                    m.colors.push(b.color);
                    m.uvs.push([0.0, 0.0]);
                }
                for t in [[v0, v0 + 1, v0 + 2], [v0, v0 + 2, v0 + 3]] {
                    m.triangles.push(t);
                    m.tri_material.push(mat);
                    m.tri_label.push(b.label);
                }
            }
        }
        m
    }

    /// The embedded default scene (`scenes/demo_room.json`).
    pub fn demo_room() -> Self {
        Self::from_json(DEMO_ROOM, "scenes/demo_room.json")
            .expect("the embedded scene parses")
            .0
    }

    /// The boxes of a scene file (objects and camera are optional and ignored here).
    pub fn boxes_from_json(text: &str, what: &str) -> anyhow::Result<Vec<AaBox>> {
        use anyhow::Context;
        #[derive(serde::Deserialize)]
        struct Boxes {
            #[serde(default)]
            boxes: Vec<BoxFile>,
        }
        let f: Boxes =
            serde_json::from_str(text).with_context(|| format!("{what}: invalid scene JSON"))?;
        f.boxes
            .iter()
            .enumerate()
            .map(|(i, b)| b.to_box(what, i))
            .collect()
    }

    /// Parse a box-scene JSON (`{"boxes":[{"min","max","label","color"}], "camera":{"eye",
    /// "target"}}`): the scene and its input camera (640x480 default intrinsics, Y up).
    pub fn from_json(text: &str, what: &str) -> anyhow::Result<(Self, Camera)> {
        use anyhow::Context;
        let f: SceneFile =
            serde_json::from_str(text).with_context(|| format!("{what}: invalid scene JSON"))?;
        let boxes = f
            .boxes
            .iter()
            .enumerate()
            .map(|(i, b)| b.to_box(what, i))
            .collect::<anyhow::Result<Vec<_>>>()?;
        if boxes.is_empty() {
            anyhow::bail!("{what}: the scene has no boxes");
        }
        let cam = Camera::look_at(
            Vec3::from(f.camera.eye),
            Vec3::from(f.camera.target),
            Vec3::Y,
            crate::camera::Intrinsics::default_input(),
        )
        .with_context(|| format!("{what}: camera"))?;
        Ok((BoxScene { boxes }, cam))
    }

    /// Nearest hit along `origin + t * dir` with `t > t_min`.
    pub fn first_hit(&self, origin: Vec3, dir: Vec3, t_min: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let inv = dir.recip();
        for (k, b) in self.boxes.iter().enumerate() {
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
            // The face is the axis whose slab bound equals t (the first of equals).
            let off = (axis_t - Vec3::splat(t)).abs();
            let mut axis = 0;
            for a in 1..3 {
                if off[a] < off[axis] {
                    axis = a;
                }
            }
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
        let mut rng = crate::rng::Rng::new(seed);
        let mut next = move || rng.uniform_f64();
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

/// The embedded default scene file.
pub const DEMO_ROOM: &str = include_str!("../../scenes/demo_room.json");
/// A second layout, kept for checking the method (never for tuning it).
pub const HELDOUT_ROOM: &str = include_str!("../../scenes/heldout_room.json");

#[derive(serde::Deserialize)]
struct SceneFile {
    boxes: Vec<BoxFile>,
    camera: CameraFile,
}

#[derive(serde::Deserialize)]
struct BoxFile {
    min: [f32; 3],
    max: [f32; 3],
    label: String,
    color: [u8; 3],
}

impl BoxFile {
    fn to_box(&self, what: &str, i: usize) -> anyhow::Result<AaBox> {
        let label = labels::parse(&self.label)
            .ok_or_else(|| anyhow::anyhow!("{what}: box {i}: unknown class {:?}", self.label))?;
        let (min, max) = (Vec3::from(self.min), Vec3::from(self.max));
        if !(min.is_finite() && max.is_finite() && min.cmplt(max).all()) {
            anyhow::bail!("{what}: box {i}: min must be below max and finite");
        }
        Ok(AaBox {
            min,
            max,
            label,
            color: self.color,
        })
    }
}

#[derive(serde::Deserialize)]
struct CameraFile {
    eye: [f32; 3],
    target: [f32; 3],
}

/// The input camera of [`BoxScene::demo_room`]: 640x480 NYU intrinsics near the front wall,
/// looking down into the room.
pub fn demo_input_camera() -> Camera {
    BoxScene::from_json(DEMO_ROOM, "scenes/demo_room.json")
        .expect("the embedded scene parses")
        .1
}

/// The demo room seen from its input camera (nothing beyond `far` meters): the camera and the
/// exact maps.
pub fn demo_view(far: f32) -> (Camera, ViewMaps) {
    let cam = demo_input_camera();
    let maps = BoxScene::demo_room().render(&cam, far);
    (cam, maps)
}

/// The demo input view (nothing beyond `far`) back-projected with its labels.
pub fn demo_cloud(far: f32) -> (Camera, PointCloud) {
    let (cam, m) = demo_view(far);
    let (d, c, l) = (m.depth_image(), m.rgb_image(), m.label_image());
    let cloud = crate::render::backproject_cpu::backproject(
        &crate::render::backproject::RgbdInput {
            depth: &d,
            rgb: Some(&c),
            label: Some(&l),
            mask: None,
        },
        &cam,
    )
    .expect("the demo view matches its camera");
    (cam, cloud)
}

/// The ground-truth cloud of `scene` for input camera `cam` (the seed's recipe): `n` surface
/// samples cut to the camera's frustum between 0.1 m and 6 m.
pub fn ground_truth(
    scene: &BoxScene,
    cam: &Camera,
    n: usize,
    seed: u64,
) -> crate::cloud::PointCloud {
    scene.sample_surface(n, seed).frustum_cut(cam, 0.1, 6.0)
}
