//! One RGB-D frame as it comes from a sensor or a dataset, made into what the method reads: the
//! camera from any of the camera formats ([`camera`]), its pose given (and checked against the
//! floor) or found from the depth itself ([`pose`]), the depth at any scale or in metres with
//! missing values and flying pixels dropped ([`depth`]), the colour and labels resampled into
//! the depth camera where their resolution differs. [`Info`] records what was done, for the
//! report.

pub mod camera;
pub mod depth;
pub mod pose;

use crate::camera::{Camera, Intrinsics};
use crate::formats::png::{self, DepthImage, LabelImage, RgbImage};
use anyhow::{anyhow, bail, Result};
use camera::Pinhole;
use glam::{Mat4, Vec4};
use serde_json::{json, Value};
use std::path::Path;

/// Where a frame's files are and how to read them (`cssc complete`'s input options).
#[derive(Clone, Debug, Default)]
pub struct Source<'a> {
    pub rgb: Option<&'a Path>,
    pub depth: Option<&'a Path>,
    pub label: Option<&'a Path>,
    /// A camera file of any format, or a TUM camera's name.
    pub camera: Option<&'a str>,
    /// `fx,fy,cx,cy` instead of a camera file.
    pub intrinsics: Option<&'a str>,
    /// A pose file (camera to world), over the camera file's own pose.
    pub pose: Option<&'a Path>,
    /// The colour camera, where the colour image is not the depth image's resolution.
    pub rgb_camera: Option<&'a str>,
    /// Depth units a metre (default: the camera format's, else 1000).
    pub depth_scale: Option<f32>,
    /// Find the pose from the depth even where one is given.
    pub estimate_pose: bool,
    /// The given pose's world has Z up (ScanNet, many SLAM systems): turn it to Y up.
    pub pose_z_up: bool,
    /// Keep the depth's flying pixels.
    pub keep_flying: bool,
}

/// Which pose a frame's camera carries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseSource {
    /// The camera or pose file's.
    Given,
    /// The camera or pose file's, its world turned from Z up to Y up.
    GivenZUp,
    /// Found from the depth ([`pose::estimate`]).
    Estimated,
}

/// What making the frame did (`report.json`'s `input`).
#[derive(Clone, Debug)]
pub struct Info {
    pub camera_format: String,
    pub pose: PoseSource,
    pub estimate: Option<pose::Estimate>,
    /// For a given pose: the floor found and its angle to the pose's up axis (degrees).
    pub check: Option<(pose::Floor, f32)>,
    pub depth_scale: f32,
    pub depth_missing: usize,
    pub flying_dropped: usize,
    /// How the colour (and labels) came to the depth camera, where they were resampled.
    pub resampled: Option<String>,
    pub warnings: Vec<String>,
}

impl Info {
    pub fn to_json(&self, camera: &Camera) -> Value {
        json!({
            "camera_format": self.camera_format,
            "pose": match self.pose {
                PoseSource::Given => "given",
                PoseSource::GivenZUp => "given (its Z-up world turned to Y up)",
                PoseSource::Estimated => "estimated from the depth",
            },
            "world_from_camera": camera.world_from_camera.transpose().to_cols_array(),
            "estimate": self.estimate.map(|e| e.to_json()),
            "given_pose_check": self.check.map(|(f, a)| json!({"floor": pose::floor_json(&f), "up_disagreement_deg": a})),
            "depth_scale": self.depth_scale,
            "depth_missing_pixels": self.depth_missing,
            "flying_pixels_dropped": self.flying_dropped,
            "resampled": self.resampled,
            "warnings": self.warnings,
        })
    }
}

/// A frame ready for the method.
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthImage,
    pub label: Option<LabelImage>,
    pub camera: Camera,
    pub info: Info,
}

/// A Z-up world turned to Y up: (x, y, z) -> (x, z, -y).
pub fn y_up_from_z_up() -> Mat4 {
    Mat4::from_cols(Vec4::X, -Vec4::Z, Vec4::Y, Vec4::W)
}

fn intrinsics(p: &Pinhole, (w, h): (u32, u32)) -> Intrinsics {
    Intrinsics {
        width: w,
        height: h,
        fx: p.fx,
        fy: p.fy,
        cx: p.cx,
        cy: p.cy,
    }
}

/// Whether two image sizes have the same shape (aspect within 1%): one is the other scaled.
fn same_shape(a: (u32, u32), b: (u32, u32)) -> bool {
    let r = |s: (u32, u32)| s.0 as f64 / s.1 as f64;
    (r(a) / r(b) - 1.0).abs() < 0.01
}

/// Read and make the frame (module docs).
pub fn load(s: &Source) -> Result<Frame> {
    let (Some(rgb_path), Some(depth_path)) = (s.rgb, s.depth) else {
        bail!("a frame needs --rgb and --depth");
    };
    let (pinhole, file_pose, format, scale) = match (s.camera, s.intrinsics) {
        (Some(_), Some(_)) => bail!("give --camera or --intrinsics, not both"),
        (None, None) => bail!(
            "give the camera: --camera FILE (SPEC.md JSON, Open3D intrinsics JSON, ScanNet's intrinsic_depth.txt), --camera fr1|fr2|fr3 (TUM RGB-D) or --intrinsics fx,fy,cx,cy"
        ),
        (Some(c), None) => {
            let f = camera::read(c)?;
            (f.pinhole, f.pose, f.format.to_string(), f.depth_scale)
        }
        (None, Some(list)) => (camera::from_list(list)?, None, "--intrinsics".to_string(), None),
    };
    let scale = s.depth_scale.or(scale).unwrap_or(1000.0);
    let (mut depth, missing) = depth::read(depth_path, scale)?;
    let size = (depth.width, depth.height);
    if let Some(want) = pinhole.size {
        // the camera's own limits first (its size is refused naming the limit)
        intrinsics(&pinhole, want)
            .with_pose(Mat4::IDENTITY)
            .validate(&format!("camera ({format})"))?;
        if want != size {
            bail!(
                "{}: the depth image is {}x{} but the camera ({format}) is {}x{}",
                depth_path.display(),
                size.0,
                size.1,
                want.0,
                want.1
            );
        }
    }
    let flying = if s.keep_flying {
        0
    } else {
        depth::drop_flying(&mut depth)
    };
    let mut warnings = Vec::new();
    // colour and labels in the depth camera
    let rgb_cam = s.rgb_camera.map(|c| match camera::read(c) {
        Ok(f) => Ok(f.pinhole),
        Err(e) => camera::from_list(c).map_err(|_| e),
    });
    let rgb_cam = rgb_cam.transpose()?;
    let mut rgb = png::read_rgb(rgb_path)?;
    let mut resampled = None;
    if (rgb.width, rgb.height) != size || rgb_cam.is_some() {
        if let Some(c) = &rgb_cam {
            if let Some(cs) = c.size {
                if cs != (rgb.width, rgb.height) {
                    bail!(
                        "{}: the RGB image is {}x{} but --rgb-camera is {}x{}",
                        rgb_path.display(),
                        rgb.width,
                        rgb.height,
                        cs.0,
                        cs.1
                    );
                }
            }
        }
        if rgb_cam.is_none() && !same_shape((rgb.width, rgb.height), size) {
            bail!(
                "{}: the RGB image is {}x{} but the depth is {}x{}, another shape: give --rgb-camera with the colour camera's intrinsics",
                rgb_path.display(),
                rgb.width,
                rgb.height,
                size.0,
                size.1
            );
        }
        let how = match &rgb_cam {
            Some(_) => format!(
                "colour {}x{} resampled into the depth camera through --rgb-camera",
                rgb.width, rgb.height
            ),
            None => {
                let w = format!(
                    "the RGB image is {}x{}, the depth {}x{}: resampled assuming the same field of view (give --rgb-camera for the colour camera's own intrinsics)",
                    rgb.width, rgb.height, size.0, size.1
                );
                warnings.push(w.clone());
                w
            }
        };
        rgb = depth::resample_rgb(&rgb, &pinhole, rgb_cam.as_ref(), size);
        resampled = Some(how);
    }
    let label = match s.label {
        Some(p) => {
            let l = png::read_label(p)?;
            // labels on the depth image's pixels stay; those on the colour's come its way
            let ls = (l.width, l.height);
            let on_colour = rgb_cam.and_then(|c| c.size) == Some(ls);
            Some(if ls == size {
                l
            } else if on_colour || same_shape(ls, size) {
                depth::resample_labels(&l, &pinhole, rgb_cam.filter(|_| on_colour).as_ref(), size)
            } else {
                bail!(
                    "{}: the label image is {}x{} but the depth is {}x{}",
                    p.display(),
                    ls.0,
                    ls.1,
                    size.0,
                    size.1
                );
            })
        }
        None => None,
    };
    let intr = intrinsics(&pinhole, size);
    // the pose: given (and checked against the floor), or found
    let given = match s.pose {
        Some(p) => Some(camera::read_pose(p)?),
        None => file_pose,
    };
    let (pose, source, estimate, check) = match given {
        Some(g) if !s.estimate_pose => {
            let (g, src) = if s.pose_z_up {
                (y_up_from_z_up() * g, PoseSource::GivenZUp)
            } else {
                (g, PoseSource::Given)
            };
            let check = pose::find_floor(&depth, &pinhole, label.as_ref())
                .ok()
                .map(|f| (f, pose::up_disagreement(&g, &f)));
            if let Some((f, a)) = check {
                if f.confident() && a > 10.0 {
                    warnings.push(format!(
                        "the given pose's up axis is {a:.1} degrees from the floor found in the depth ({} points within 2 cm, rms {:.1} cm): the method's floor and wall rules and its views assume world Y up; pass --estimate-pose to use the floor's frame instead{}",
                        f.inliers,
                        100.0 * f.rms,
                        if s.pose_z_up { "" } else { ", or --pose-z-up if the pose's world has Z up" }
                    ));
                }
            }
            (g, src, None, check)
        }
        _ => {
            let e = pose::estimate(&depth, &pinhole, label.as_ref()).map_err(|e| {
                anyhow!(
                    "{}: no pose was given and none could be found from the depth: {e}; give one (world_from_camera in the camera file, or --pose)",
                    depth_path.display()
                )
            })?;
            (e.world_from_camera, PoseSource::Estimated, Some(e), None)
        }
    };
    let camera = intr.with_pose(pose);
    camera.validate(&format!("camera ({format})"))?;
    for w in &warnings {
        crate::warn(w);
    }
    Ok(Frame {
        rgb,
        depth,
        label,
        camera,
        info: Info {
            camera_format: format,
            pose: source,
            estimate,
            check,
            depth_scale: scale,
            depth_missing: missing,
            flying_dropped: flying,
            resampled,
            warnings,
        },
    })
}
