//! The upright frame of a frame without a pose, from its depth: the floor plane (a robust fit:
//! RANSAC, then least squares on its inliers; the floor-labelled pixels where labels are given),
//! gravity as the floor's normal, the yaw from the walls (the dominant direction of the vertical
//! surfaces' normals, modulo 90 degrees: a Manhattan frame), and the camera's height above the
//! floor. The world it gives: Y up, the floor at y = 0, the camera above the origin, X and Z along
//! the walls (Z the wall direction nearest the camera's view), so the method's floor and wall
//! rules, action views and axis-aligned grids see the room as they expect.
//!
//! Also the check of a given pose: the angle between its up axis and the floor's normal.

use super::camera::Pinhole;
use crate::formats::png::{DepthImage, LabelImage};
use crate::labels;
use anyhow::{bail, Result};
use glam::{Mat3, Mat4, Vec3, Vec4};
use serde_json::{json, Value};

/// A floor plane in camera coordinates (OpenCV axes): `normal · p = -height`... precisely,
/// points `p` on the floor satisfy `normal · p + height = 0`, with `normal` pointing from the
/// floor towards the camera and `height` the camera's height above it (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Floor {
    pub normal: Vec3,
    pub height: f32,
    /// Points within 2 cm of the plane, of `points` sampled.
    pub inliers: usize,
    pub points: usize,
    /// Root-mean-square distance of the inliers to the fitted plane (m).
    pub rms: f32,
    /// Whether the floor-labelled pixels were the candidates.
    pub labels_used: bool,
}

impl Floor {
    /// Good enough to judge a given pose by: a thousand inliers, a flat fit.
    pub fn confident(&self) -> bool {
        self.inliers >= 1000 && self.rms < 0.02
    }
}

/// An estimated pose and how it was found.
#[derive(Clone, Copy, Debug)]
pub struct Estimate {
    pub world_from_camera: Mat4,
    pub floor: Floor,
    /// The walls' direction relative to the camera's horizontal view (degrees, in (-45, 45]).
    pub yaw_deg: f32,
    /// How strongly the vertical surfaces agree on that direction (0 none .. 1 all).
    pub wall_agreement: f32,
}

impl Estimate {
    pub fn to_json(&self) -> Value {
        json!({
            "floor": floor_json(&self.floor),
            "yaw_deg": self.yaw_deg,
            "wall_agreement": self.wall_agreement,
        })
    }
}

pub fn floor_json(f: &Floor) -> Value {
    json!({
        "normal_camera": f.normal.to_array(),
        "camera_height_m": f.height,
        "inliers": f.inliers,
        "points": f.points,
        "rms_m": f.rms,
        "labels_used": f.labels_used,
    })
}

/// Every `stride`-th valid pixel back-projected (camera coordinates), with its pixel index.
fn samples(depth: &DepthImage, cam: &Pinhole, stride: u32) -> Vec<(usize, Vec3)> {
    let (w, h) = (depth.width, depth.height);
    let mut out = Vec::new();
    for y in (0..h).step_by(stride as usize) {
        for x in (0..w).step_by(stride as usize) {
            let i = (y * w + x) as usize;
            let z = depth.data[i];
            if z > 0.0 {
                let p = Vec3::new(
                    (x as f32 + 0.5 - cam.cx) * z / cam.fx,
                    (y as f32 + 0.5 - cam.cy) * z / cam.fy,
                    z,
                );
                out.push((i, p));
            }
        }
    }
    out
}

/// A deterministic generator for the fit (xorshift64*).
struct Draw(u64);

impl Draw {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545F4914F6CDD1D) >> 33) as usize % n.max(1)
    }
}

/// The least-squares plane through `pts` (normal: the covariance's smallest eigenvector).
fn fit(pts: &[Vec3]) -> (Vec3, f32) {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().fold(glam::DVec3::ZERO, |a, p| a + p.as_dvec3()) / n;
    let mut m = glam::DMat3::ZERO;
    for p in pts {
        let d = p.as_dvec3() - c;
        m += glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    // the smallest eigenvector by inverse iteration on the (shifted) covariance
    let shift = m + glam::DMat3::IDENTITY * (m.determinant().abs().cbrt() * 1e-9 + 1e-12);
    let inv = shift.inverse();
    let mut v = glam::DVec3::new(0.3, -0.9, 0.2).normalize();
    for _ in 0..50 {
        v = (inv * v).normalize();
    }
    let normal = v.as_vec3();
    (normal, -(normal.dot(c.as_vec3())))
}

/// The floor of `depth` seen through `cam` (module docs); `labels` (the frame's, where given)
/// narrow the candidates to the floor class.
pub fn find_floor(depth: &DepthImage, cam: &Pinhole, labels: Option<&LabelImage>) -> Result<Floor> {
    let all = samples(depth, cam, 2);
    if all.len() < 300 {
        bail!(
            "the depth has {} valid samples: too few to find the floor",
            all.len()
        );
    }
    let floor_class = labels::NAMES
        .iter()
        .position(|&n| n == "floor")
        .unwrap_or(2) as u8;
    let labelled: Vec<Vec3> = match labels {
        Some(l) if l.data.len() == depth.data.len() => all
            .iter()
            .filter(|(i, _)| l.data[*i] == floor_class)
            .map(|p| p.1)
            .collect(),
        _ => Vec::new(),
    };
    let labels_used = labelled.len() >= 500;
    let pts: Vec<Vec3> = all.iter().map(|p| p.1).collect();
    let candidates: &[Vec3] = if labels_used { &labelled } else { &pts };
    const TOL: f32 = 0.02;
    let mut rng = Draw(0x9E3779B97F4A7C15);
    let mut best: Option<(usize, Vec3, f32)> = None;
    for _ in 0..400 {
        let (a, b, c) = (
            candidates[rng.below(candidates.len())],
            candidates[rng.below(candidates.len())],
            candidates[rng.below(candidates.len())],
        );
        let n = (b - a).cross(c - a);
        if n.length() < 1e-6 {
            continue;
        }
        let mut n = n.normalize();
        let mut d = -n.dot(a);
        if d < 0.0 {
            // the normal points from the floor towards the camera (the camera is above it)
            n = -n;
            d = -d;
        }
        // a floor is within 60 degrees of the image's up (-y) and has the scene above it
        if n.dot(Vec3::NEG_Y) < 0.5 || d < 0.1 {
            continue;
        }
        let inl = candidates
            .iter()
            .filter(|p| (n.dot(**p) + d).abs() < TOL)
            .count();
        if best.is_some_and(|b| inl <= b.0) {
            continue;
        }
        if !labels_used {
            let below = pts.iter().filter(|p| n.dot(**p) + d < -0.05).count();
            if below * 20 > pts.len() {
                continue;
            }
        }
        best = Some((inl, n, d));
    }
    let Some((_, n, d)) = best else {
        bail!(
            "no floor plane in the depth (no large plane below the camera with the scene above it)"
        );
    };
    // refine by least squares on the inliers, the band narrowing to the fit's own spread (so
    // the foot of a wall, within 2 cm of the floor, does not tilt it)
    let (mut n, mut d, mut tol) = (n, d, TOL);
    for _ in 0..4 {
        let inl: Vec<Vec3> = candidates
            .iter()
            .copied()
            .filter(|p| (n.dot(*p) + d).abs() < tol)
            .collect();
        if inl.len() < 3 {
            break;
        }
        let (m, e) = fit(&inl);
        (n, d) = if m.dot(n) < 0.0 { (-m, -e) } else { (m, e) };
        let rms =
            (inl.iter().map(|p| (n.dot(*p) + d).powi(2)).sum::<f32>() / inl.len() as f32).sqrt();
        tol = (3.0 * rms).clamp(0.004, TOL);
    }
    let inl: Vec<f32> = candidates
        .iter()
        .map(|p| n.dot(*p) + d)
        .filter(|r| r.abs() < TOL)
        .collect();
    if inl.len() < 200 {
        bail!(
            "the floor found has {} points within 2 cm: too few to trust",
            inl.len()
        );
    }
    let rms = (inl.iter().map(|r| r * r).sum::<f32>() / inl.len() as f32).sqrt();
    Ok(Floor {
        normal: n,
        height: d,
        inliers: inl.len(),
        points: candidates.len(),
        rms,
        labels_used,
    })
}

/// The walls' direction: per sampled pixel the normal of the surface (from its neighbours'
/// back-projections), those of vertical surfaces (within 10 degrees of horizontal normals) voted
/// into 4 x their angle about `up` (so directions 90 degrees apart agree). Returns the angle (in
/// (-45, 45] degrees, from the camera's horizontal view direction) and the agreement.
pub fn wall_yaw(depth: &DepthImage, cam: &Pinhole, up: Vec3) -> (f32, f32) {
    let (w, h) = (depth.width as i64, depth.height as i64);
    let p = |x: i64, y: i64| -> Option<Vec3> {
        if x < 0 || y < 0 || x >= w || y >= h {
            return None;
        }
        let z = depth.data[(y * w + x) as usize];
        (z > 0.0).then(|| {
            Vec3::new(
                (x as f32 + 0.5 - cam.cx) * z / cam.fx,
                (y as f32 + 0.5 - cam.cy) * z / cam.fy,
                z,
            )
        })
    };
    let fwd = (Vec3::Z - up * up.dot(Vec3::Z)).normalize_or_zero();
    let side = up.cross(fwd);
    let (mut c, mut s, mut wsum) = (0f64, 0f64, 0f64);
    const STEP: i64 = 3;
    for y in (STEP..h - STEP).step_by(2) {
        for x in (STEP..w - STEP).step_by(2) {
            let (Some(o), Some(a), Some(b)) = (p(x, y), p(x + STEP, y), p(x, y + STEP)) else {
                continue;
            };
            let (da, db) = (a - o, b - o);
            // a depth jump is an edge, not a surface
            if da.length() > 0.05 * o.z.max(1.0) || db.length() > 0.05 * o.z.max(1.0) {
                continue;
            }
            let n = da.cross(db).normalize_or_zero();
            if n == Vec3::ZERO || n.dot(up).abs() > 0.17 {
                continue;
            }
            let t = n.dot(side).atan2(n.dot(fwd)) as f64;
            c += (4.0 * t).cos();
            s += (4.0 * t).sin();
            wsum += 1.0;
        }
    }
    if wsum < 50.0 {
        return (0.0, 0.0);
    }
    let yaw = (s.atan2(c) / 4.0).to_degrees() as f32;
    (yaw, ((c * c + s * s).sqrt() / wsum) as f32)
}

/// The upright frame of a frame without a pose (module docs).
pub fn estimate(
    depth: &DepthImage,
    cam: &Pinhole,
    labels: Option<&LabelImage>,
) -> Result<Estimate> {
    let floor = find_floor(depth, cam, labels)?;
    let up = floor.normal;
    let (yaw_deg, wall_agreement) = wall_yaw(depth, cam, up);
    // world axes in camera coordinates: Y up; Z the wall direction nearest the horizontal view
    let fwd = (Vec3::Z - up * up.dot(Vec3::Z)).normalize_or_zero();
    let fwd = if fwd == Vec3::ZERO {
        // looking straight down or up: any horizontal direction (the image's down)
        (Vec3::Y - up * up.dot(Vec3::Y)).normalize()
    } else {
        fwd
    };
    let z = Mat3::from_axis_angle(up, yaw_deg.to_radians()) * fwd;
    let z = (z - up * up.dot(z)).normalize();
    let x = up.cross(z);
    // camera_from_world rotation has the world axes as columns; world_from_camera its transpose
    let r = Mat3::from_cols(x, up, z).transpose();
    let world_from_camera = Mat4::from_cols(
        r.x_axis.extend(0.0),
        r.y_axis.extend(0.0),
        r.z_axis.extend(0.0),
        Vec4::new(0.0, floor.height, 0.0, 1.0),
    );
    Ok(Estimate {
        world_from_camera,
        floor,
        yaw_deg,
        wall_agreement,
    })
}

/// The angle (degrees) between a pose's up axis (world +Y) and the floor's normal.
pub fn up_disagreement(world_from_camera: &Mat4, floor: &Floor) -> f32 {
    // world +Y in camera coordinates: the second row of the pose's rotation
    let r = Mat3::from_mat4(*world_from_camera);
    let up = r.transpose() * Vec3::Y;
    up.normalize()
        .dot(floor.normal)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The depth a camera `height` above a floor, pitched down by `pitch` degrees, sees of the
    /// floor and of a wall `wall` m ahead turned by `yaw` degrees.
    pub(super) fn room(pitch: f32, yaw: f32, height: f32, wall: f32) -> (DepthImage, Pinhole) {
        let cam = Pinhole::sized(200.0, 200.0, 80.0, 60.0, 160, 120);
        let (w, h) = (160u32, 120u32);
        // world: Y up, camera at (0, height, 0) looking along +Z pitched down, yawed by `yaw`
        let rot =
            Mat3::from_rotation_y(yaw.to_radians()) * Mat3::from_rotation_x(pitch.to_radians());
        // camera axes (OpenCV) in world: x right, y down, z forward
        let (cx, cy, cz) = (rot * Vec3::X, rot * -Vec3::Y, rot * Vec3::Z);
        let eye = Vec3::new(0.0, height, 0.0);
        let data = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
                let d = (cx * (u - cam.cx) / cam.fx + cy * (v - cam.cy) / cam.fy + cz).normalize();
                let mut t = f32::INFINITY;
                if d.y < -1e-4 {
                    t = t.min(-eye.y / d.y);
                }
                if d.z > 1e-4 {
                    t = t.min((wall - eye.z) / d.z);
                }
                if !t.is_finite() {
                    return 0.0;
                }
                // depth is the camera z of the hit
                (d * t).dot(cz)
            })
            .collect();
        (
            DepthImage {
                width: w,
                height: h,
                data,
            },
            cam,
        )
    }

    #[test]
    fn the_floor_and_the_walls_give_the_upright_frame() {
        for (pitch, yaw) in [(20.0f32, 0.0f32), (35.0, 12.0), (10.0, -30.0)] {
            let (d, cam) = room(pitch, yaw, 1.4, 3.0);
            let e = estimate(&d, &cam, None).unwrap();
            assert!(
                (e.floor.height - 1.4).abs() < 0.01,
                "{pitch} {yaw}: {:?}",
                e.floor
            );
            // world vectors in camera coordinates (the camera's axes in the world)
            let rot =
                Mat3::from_rotation_y(yaw.to_radians()) * Mat3::from_rotation_x(pitch.to_radians());
            let (ax, ay, az) = (rot * Vec3::X, rot * -Vec3::Y, rot * Vec3::Z);
            let cam_of = |v: Vec3| Vec3::new(v.dot(ax), v.dot(ay), v.dot(az));
            let err = cam_of(Vec3::Y)
                .dot(e.floor.normal)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            assert!(err < 0.5, "{pitch} {yaw}: up off by {err} degrees");
            // the wall's normal lands on a world axis of the estimate (X or Z, either sign)
            let r = Mat3::from_mat4(e.world_from_camera);
            let n = r * cam_of(Vec3::NEG_Z);
            assert!(
                n.y.abs() < 0.01 && n.x.abs().max(n.z.abs()) > 0.9998,
                "{pitch} {yaw}: {n:?} {e:?}"
            );
            // the camera 1.4 m above the floor, at the origin
            let pos = e.world_from_camera.transform_point3(Vec3::ZERO);
            assert!((pos - Vec3::new(0.0, 1.4, 0.0)).length() < 0.02);
            // a pose 20 degrees off is told apart
            let tilted = e.world_from_camera * Mat4::from_rotation_x(20f32.to_radians());
            assert!((up_disagreement(&tilted, &e.floor) - 20.0).abs() < 1.0);
            assert!(up_disagreement(&e.world_from_camera, &e.floor) < 0.5);
        }
    }
}
