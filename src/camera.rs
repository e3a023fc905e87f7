//! Pinhole cameras (OpenCV axes: x right, y down, z forward; depth = camera z), their JSON file
//! format of SPEC.md, and the method's 20-view action space around the scene centre.

use anyhow::{bail, Context, Result};
use glam::{DMat4, Mat4, Vec3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// SSCNet / NYU default intrinsics.
pub const DEFAULT_WIDTH: u32 = 640;
pub const DEFAULT_HEIGHT: u32 = 480;
pub const DEFAULT_F: f32 = 518.8579;

/// Largest image side cssc reads or renders (8192 x 8192 is 67 M pixels, 1 GiB of points; a
/// 4096 x 4096 input completes end to end on lavapipe, docs/inputs.md).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// A pinhole camera with its pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Camera-to-world rigid transform.
    pub world_from_camera: Mat4,
}

#[derive(Serialize, Deserialize)]
struct CameraFile {
    width: u32,
    height: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    world_from_camera: Vec<f32>,
}

/// A camera as the kernels see it (`shaders/include/pinhole.wgsl`): the rows of a 3x4 pose
/// and the intrinsics.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuPinhole {
    pub m: [[f32; 4]; 3],
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
    pub _p: [u32; 2],
}

impl GpuPinhole {
    fn new(cam: &Camera, pose: Mat4) -> Self {
        GpuPinhole {
            m: [0, 1, 2].map(|i| pose.row(i).to_array()),
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
            width: cam.width,
            height: cam.height,
            _p: [0; 2],
        }
    }

    /// With the pose `world_from_camera` (rays and back-projection).
    pub fn world_from_camera(cam: &Camera) -> Self {
        Self::new(cam, cam.world_from_camera)
    }

    /// With the pose `camera_from_world` (projecting points).
    pub fn camera_from_world(cam: &Camera) -> Self {
        Self::new(cam, cam.camera_from_world())
    }
}

impl Camera {
    /// The default 640x480 camera at `world_from_camera`.
    pub fn default_at(world_from_camera: Mat4) -> Self {
        Intrinsics::default_input().with_pose(world_from_camera)
    }

    /// A camera at `eye` looking at `target` with world `up` (Y up by default), OpenCV axes.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3, intr: Intrinsics) -> Result<Self> {
        let f = (target - eye).normalize_or_zero();
        let r = f.cross(up).normalize_or_zero();
        if f == Vec3::ZERO || r == Vec3::ZERO {
            bail!("look_at: eye equals target or view direction is parallel to up");
        }
        let d = f.cross(r);
        let m = Mat4::from_cols(r.extend(0.0), d.extend(0.0), f.extend(0.0), eye.extend(1.0));
        Ok(intr.with_pose(m))
    }

    /// World-to-camera transform, inverted in f64 for accuracy.
    pub fn camera_from_world(&self) -> Mat4 {
        self.world_from_camera.as_dmat4().inverse().as_mat4()
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }

    /// Whether a point in this camera's frame (`q`, camera coordinates) lies in its frustum:
    /// depth in `[near, far]` and its projection inside the image. The rule that cuts
    /// `gt.ply` ([`crate::cloud::PointCloud::frustum_cut`]).
    pub fn frames(&self, q: Vec3, near: f32, far: f32) -> bool {
        let (u, v) = (self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy);
        q.z >= near
            && q.z <= far
            && u >= 0.0
            && v >= 0.0
            && u < self.width as f32
            && v < self.height as f32
    }

    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Camera centre in world coordinates.
    pub fn position(&self) -> Vec3 {
        self.world_from_camera.w_axis.truncate()
    }

    /// Check the camera is usable; `what` names it in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            bail!("{what}: image size {}x{} is empty", self.width, self.height);
        }
        if self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            bail!(
                "{what}: image size {}x{} exceeds the {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE} image limit",
                self.width,
                self.height
            );
        }
        for (n, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{what}: focal length {n} = {v} must be positive and finite");
            }
        }
        for (n, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                bail!("{what}: principal point {n} = {v} is not finite");
            }
        }
        let m = self.world_from_camera.to_cols_array();
        if m.iter().any(|v| !v.is_finite()) {
            bail!("{what}: world_from_camera has non-finite entries");
        }
        let dm: DMat4 = self.world_from_camera.as_dmat4();
        let bottom = dm.row(3);
        if (bottom - glam::DVec4::new(0.0, 0.0, 0.0, 1.0))
            .abs()
            .max_element()
            > 1e-6
        {
            bail!("{what}: world_from_camera's last row must be 0 0 0 1");
        }
        let det = dm.determinant();
        if !(det.abs() > 1e-9) {
            bail!("{what}: world_from_camera is singular");
        }
        Ok(())
    }

    /// Read a camera JSON file (SPEC.md format) and validate it.
    pub fn load(path: &Path) -> Result<Self> {
        let what = path.display().to_string();
        let text = std::fs::read_to_string(path).with_context(|| format!("{what}: cannot read"))?;
        let f: CameraFile =
            serde_json::from_str(&text).with_context(|| format!("{what}: invalid camera JSON"))?;
        if f.world_from_camera.len() != 16 {
            bail!(
                "{what}: world_from_camera needs 16 numbers (row-major 4x4), found {}",
                f.world_from_camera.len()
            );
        }
        let mut a = [0f32; 16];
        a.copy_from_slice(&f.world_from_camera);
        let cam = Camera {
            width: f.width,
            height: f.height,
            fx: f.fx,
            fy: f.fy,
            cx: f.cx,
            cy: f.cy,
            world_from_camera: Mat4::from_cols_array(&a).transpose(),
        };
        cam.validate(&what)?;
        Ok(cam)
    }

    /// The JSON text of this camera (row-major matrix).
    pub fn to_json(&self) -> String {
        let f = CameraFile {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            world_from_camera: self.world_from_camera.transpose().to_cols_array().to_vec(),
        };
        serde_json::to_string_pretty(&f).expect("camera serializes")
    }

    /// Write the camera JSON atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::write(path, self.to_json().as_bytes())
    }
}

/// Image size and pinhole intrinsics without a pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// A `width`x`height` image with focal length `f` (pixels) and the principal point at the
    /// image centre.
    pub fn centred(width: u32, height: u32, f: f32) -> Self {
        Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }

    /// Square `size`x`size` image with horizontal field of view `hfov_deg`.
    pub fn square_fov(size: u32, hfov_deg: f32) -> Self {
        Self::centred(
            size,
            size,
            size as f32 / 2.0 / (hfov_deg.to_radians() / 2.0).tan(),
        )
    }

    /// The default 640x480 intrinsics (SPEC.md: the SSCNet/NYU camera).
    pub fn default_input() -> Self {
        Self::centred(DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_F)
    }

    pub fn with_pose(self, world_from_camera: Mat4) -> Camera {
        Camera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            world_from_camera,
        }
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f32 {
        (2.0 * (self.width as f32 / 2.0 / self.fx).atan()).to_degrees()
    }
}

/// Radius of the action-space sphere (SPEC.md: a = 3 m).
pub const ACTION_RADIUS: f32 = 3.0;
/// Polar angles of the two rings, degrees.
pub const ACTION_THETA: [f32; 2] = [90.0, 70.0];
/// Azimuths of each ring, degrees, ascending.
pub const ACTION_PHI: [f32; 10] = [
    -50.0, -40.0, -30.0, -20.0, -10.0, 10.0, 20.0, 30.0, 40.0, 50.0,
];
/// Number of action views.
pub const NUM_ACTIONS: usize = 20;

/// The scene frame the action space lives in: origin at the scene centre, Y up, the input view
/// `v0` in its z-y plane (azimuth 0).
#[derive(Clone, Copy, Debug)]
pub struct SceneFrame {
    /// World-from-scene transform.
    pub world_from_scene: Mat4,
}

impl SceneFrame {
    /// Frame centred at `centre` (world), upright, with `v0_position` at azimuth 0.
    pub fn new(centre: Vec3, v0_position: Vec3) -> Self {
        let mut z = v0_position - centre;
        z.y = 0.0;
        let z = if z.length() < 1e-6 {
            Vec3::Z
        } else {
            z.normalize()
        };
        let y = Vec3::Y;
        let x = y.cross(z);
        let m = Mat4::from_cols(
            x.extend(0.0),
            y.extend(0.0),
            z.extend(0.0),
            centre.extend(1.0),
        );
        Self {
            world_from_scene: m,
        }
    }

    /// Camera centre of action `k` (0-based: c1 = 0) in world coordinates.
    pub fn action_position(&self, k: usize) -> Vec3 {
        let theta = ACTION_THETA[k / 10].to_radians();
        let phi = ACTION_PHI[k % 10].to_radians();
        let a = ACTION_RADIUS;
        let local = Vec3::new(
            a * theta.sin() * phi.sin(),
            a * theta.cos(),
            a * theta.sin() * phi.cos(),
        );
        self.world_from_scene.transform_point3(local)
    }

    /// The 20 action cameras `c1..c20`, each looking at the scene centre.
    pub fn action_cameras(&self, intr: Intrinsics) -> Vec<Camera> {
        let centre = self.world_from_scene.w_axis.truncate();
        (0..NUM_ACTIONS)
            .map(|k| {
                Camera::look_at(self.action_position(k), centre, Vec3::Y, intr)
                    .expect("action views never look along Y")
            })
            .collect()
    }
}

/// Intrinsics of the 224x224 action views: the input camera's horizontal field of view.
pub fn action_intrinsics(size: u32) -> Intrinsics {
    Intrinsics::square_fov(size, Intrinsics::default_input().hfov_deg())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_uses_opencv_axes() {
        let c = Camera::look_at(
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::ZERO,
            Vec3::Y,
            Intrinsics::default_input(),
        )
        .unwrap();
        let m = c.camera_from_world();
        let p = m.transform_point3(Vec3::ZERO);
        assert!((p - Vec3::new(0.0, 0.0, 3.0)).length() < 1e-5);
        // world up appears upwards in the image: camera y (down) is negative.
        let up = m.transform_point3(Vec3::new(0.0, 1.0, 0.0));
        assert!(up.y < 0.0);
        let right = m.transform_point3(Vec3::new(1.0, 0.0, 0.0));
        assert!(right.x > 0.0);
    }

    #[test]
    fn action_space_layout() {
        let f = SceneFrame::new(Vec3::ZERO, Vec3::new(0.0, 0.5, 2.0));
        let cams = f.action_cameras(action_intrinsics(224));
        assert_eq!(cams.len(), 20);
        for (k, c) in cams.iter().enumerate() {
            assert!((c.position().length() - 3.0).abs() < 1e-4);
            let fwd = c.world_from_camera.z_axis.truncate();
            assert!(fwd.dot(-c.position().normalize()) > 0.9999, "view {k}");
        }
        // c1..c10 on the equator, phi ascending (x grows with phi).
        assert!(cams[0].position().y.abs() < 1e-5);
        assert!(cams[0].position().x < cams[9].position().x);
        assert!((cams[10].position().y - 3.0 * 70f32.to_radians().cos()).abs() < 1e-4);
    }

    #[test]
    fn json_roundtrip_is_row_major() {
        let mut c = Camera::default_at(Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0)));
        c.fx = 500.0;
        let text = c.to_json();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["world_from_camera"][3].as_f64(), Some(1.0));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.json");
        c.save(&p).unwrap();
        assert_eq!(Camera::load(&p).unwrap(), c);
    }
}
