//! Camera files as sensors and datasets write them: SPEC.md's JSON (its pose optional), Open3D's
//! `PinholeCameraIntrinsic` and `PinholeCameraParameters` JSON (column-major matrices, the
//! latter with a world-to-camera extrinsic), ScanNet's `intrinsic_depth.txt` (a 4x4 or 3x3 matrix
//! of text numbers), the TUM RGB-D cameras by name (`fr1`, `fr2`, `fr3`), and intrinsics given
//! as `fx,fy,cx,cy`; pose files as a 4x4 camera-to-world matrix of text numbers (ScanNet's
//! `pose/*.txt`, row-major) or SPEC.md's JSON. A file none of them reads is refused naming each
//! format tried and what it missed.

use anyhow::{anyhow, bail, Context, Result};
use glam::Mat4;
use serde_json::Value;
use std::path::Path;

/// Intrinsics as a file gives them: the image size where it says (ScanNet's and `--intrinsics`
/// do not: the depth image's then).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub size: Option<(u32, u32)>,
}

impl Pinhole {
    /// Intrinsics of a `width` x `height` image.
    pub fn sized(fx: f32, fy: f32, cx: f32, cy: f32, width: u32, height: u32) -> Pinhole {
        Pinhole {
            fx,
            fy,
            cx,
            cy,
            size: Some((width, height)),
        }
    }
}

/// A camera as read: its intrinsics, its pose if the file holds one (camera to world), the
/// format it was read as, and the depth scale the format implies (TUM's 5000 units a metre).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFile {
    pub pinhole: Pinhole,
    pub pose: Option<Mat4>,
    pub format: &'static str,
    pub depth_scale: Option<f32>,
}

/// The TUM RGB-D benchmark's colour cameras (its depth images are registered to them), from the
/// dataset's calibration page: (name, fx, fy, cx, cy), 640x480, depth 5000 units a metre.
pub const TUM: [(&str, f32, f32, f32, f32); 3] = [
    ("fr1", 517.3, 516.5, 318.6, 255.3),
    ("fr2", 520.9, 521.0, 325.1, 249.7),
    ("fr3", 535.4, 539.2, 320.1, 247.6),
];

/// TUM's depth images: units per metre.
pub const TUM_DEPTH_SCALE: f32 = 5000.0;

/// A camera by TUM name, or from a file of any of the formats (module docs).
pub fn read(spec: &str) -> Result<CameraFile> {
    if let Some(&(name, fx, fy, cx, cy)) = TUM.iter().find(|t| t.0 == spec) {
        return Ok(CameraFile {
            pinhole: Pinhole {
                fx,
                fy,
                cx,
                cy,
                size: Some((640, 480)),
            },
            pose: None,
            format: match name {
                "fr1" => "TUM RGB-D fr1",
                "fr2" => "TUM RGB-D fr2",
                _ => "TUM RGB-D fr3",
            },
            depth_scale: Some(TUM_DEPTH_SCALE),
        });
    }
    let path = Path::new(spec);
    let what = path.display();
    let text = std::fs::read_to_string(path).with_context(|| {
        format!("{what}: cannot read (a camera file, or one of the TUM cameras fr1, fr2, fr3)")
    })?;
    if text.trim_start().starts_with('{') {
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("{what}: invalid camera JSON"))?;
        return json(&v).map_err(|e| anyhow!("{what}: {e}"));
    }
    let m = numbers(&text).map_err(|e| anyhow!("{what}: not a camera file: {e}"))?;
    let k = match m.len() {
        16 => [m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]],
        9 => [m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]],
        n => bail!(
            "{what}: a text camera (ScanNet's intrinsic_depth.txt) is a 4x4 or 3x3 matrix; this has {n} numbers"
        ),
    };
    Ok(CameraFile {
        pinhole: from_k(&k, None).map_err(|e| anyhow!("{what}: ScanNet intrinsics: {e}"))?,
        pose: None,
        format: "ScanNet intrinsics (text matrix)",
        depth_scale: None,
    })
}

/// `fx,fy,cx,cy` (`--intrinsics`).
pub fn from_list(s: &str) -> Result<Pinhole> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| anyhow!("--intrinsics {s:?}: expected four numbers fx,fy,cx,cy"))?;
    let [fx, fy, cx, cy] = v[..] else {
        bail!(
            "--intrinsics {s:?}: expected four numbers fx,fy,cx,cy, found {}",
            v.len()
        );
    };
    let p = Pinhole {
        fx,
        fy,
        cx,
        cy,
        size: None,
    };
    check(&p).map_err(|e| anyhow!("--intrinsics {s:?}: {e}"))?;
    Ok(p)
}

/// A camera-to-world pose from a file: 16 text numbers (row-major 4x4, ScanNet's `pose/*.txt`)
/// or JSON (SPEC.md's camera file, or `{"world_from_camera": [16 numbers, row-major]}`).
pub fn read_pose(path: &Path) -> Result<Mat4> {
    let what = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("{what}: cannot read"))?;
    let m = if text.trim_start().starts_with('{') {
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("{what}: invalid pose JSON"))?;
        let list = v["world_from_camera"].as_array().ok_or_else(|| {
            anyhow!("{what}: a pose JSON needs world_from_camera (16 numbers, row-major)")
        })?;
        list.iter()
            .map(|x| x.as_f64().map(|x| x as f32))
            .collect::<Option<Vec<f32>>>()
            .ok_or_else(|| anyhow!("{what}: world_from_camera has a non-number"))?
    } else {
        numbers(&text).map_err(|e| anyhow!("{what}: not a pose file: {e}"))?
    };
    pose_of(&m).map_err(|e| anyhow!("{what}: {e}"))
}

/// A row-major 4x4 camera-to-world matrix, checked.
fn pose_of(m: &[f32]) -> Result<Mat4> {
    if m.len() != 16 {
        bail!(
            "a pose is a 4x4 matrix (16 numbers, row-major), found {}",
            m.len()
        );
    }
    if m.iter().any(|v| !v.is_finite()) {
        bail!("the pose has non-finite entries (ScanNet marks frames without a pose with -inf)");
    }
    let mut a = [0f32; 16];
    a.copy_from_slice(m);
    let p = Mat4::from_cols_array(&a).transpose();
    let r = glam::Mat3::from_mat4(p);
    let ortho = (r.transpose() * r - glam::Mat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0f32, |a, b| a.max(b.abs()));
    if ortho > 1e-3 || r.determinant() < 0.0 {
        bail!("the pose's rotation is not a rotation (R^T R differs from I by {ortho:.2e}, or det < 0)");
    }
    if (p.row(3) - glam::Vec4::W).abs().max_element() > 1e-6 {
        bail!("the pose's last row must be 0 0 0 1");
    }
    Ok(p)
}

/// Whitespace-separated numbers (`inf`, `-inf` and `nan` included, as ScanNet writes them).
fn numbers(text: &str) -> Result<Vec<f32>> {
    text.split_whitespace()
        .map(|w| {
            w.parse::<f32>()
                .map_err(|_| anyhow!("{w:?} is not a number"))
        })
        .collect()
}

fn check(p: &Pinhole) -> Result<()> {
    for (n, v) in [("fx", p.fx), ("fy", p.fy)] {
        if !(v.is_finite() && v > 0.0) {
            bail!("focal length {n} = {v} must be positive and finite");
        }
    }
    for (n, v) in [("cx", p.cx), ("cy", p.cy)] {
        if !v.is_finite() {
            bail!("principal point {n} = {v} is not finite");
        }
    }
    Ok(())
}

/// Intrinsics from a row-major 3x3 K.
fn from_k(k: &[f32; 9], size: Option<(u32, u32)>) -> Result<Pinhole> {
    if k[1].abs() > 1e-6 || k[3].abs() > 1e-6 || k[6].abs() > 1e-6 || k[7].abs() > 1e-6 {
        bail!("the intrinsic matrix has skew or a non-pinhole last row: {k:?}");
    }
    let p = Pinhole {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        size,
    };
    check(&p)?;
    Ok(p)
}

/// A JSON camera of any of the JSON formats; the error names each format tried.
fn json(v: &Value) -> Result<CameraFile> {
    if v.get("fx").is_some() || v.get("world_from_camera").is_some() {
        return spec_json(v).map_err(|e| anyhow!("SPEC.md camera JSON: {e}"));
    }
    if v.get("class_name").and_then(Value::as_str) == Some("PinholeCameraParameters") {
        return open3d_parameters(v).map_err(|e| anyhow!("Open3D PinholeCameraParameters: {e}"));
    }
    if v.get("intrinsic_matrix").is_some() {
        return open3d_intrinsic(v).map_err(|e| anyhow!("Open3D PinholeCameraIntrinsic: {e}"));
    }
    bail!(
        "not a camera file: tried SPEC.md's camera JSON (missing field fx), Open3D's \
         PinholeCameraIntrinsic (missing field intrinsic_matrix) and PinholeCameraParameters \
         (missing class_name \"PinholeCameraParameters\")"
    )
}

fn field(v: &Value, k: &str) -> Result<f64> {
    v.get(k)
        .ok_or_else(|| anyhow!("missing field {k}"))?
        .as_f64()
        .ok_or_else(|| anyhow!("field {k} is not a number"))
}

fn size(v: &Value) -> Result<(u32, u32)> {
    let (w, h) = (field(v, "width")?, field(v, "height")?);
    if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0) {
        bail!("width and height must be whole numbers of pixels, found {w} x {h}");
    }
    Ok((w as u32, h as u32))
}

fn spec_json(v: &Value) -> Result<CameraFile> {
    let p = Pinhole {
        fx: field(v, "fx")? as f32,
        fy: field(v, "fy")? as f32,
        cx: field(v, "cx")? as f32,
        cy: field(v, "cy")? as f32,
        size: Some(size(v)?),
    };
    check(&p)?;
    let pose = match v.get("world_from_camera") {
        None | Some(Value::Null) => None,
        Some(list) => {
            let m: Vec<f32> = list
                .as_array()
                .ok_or_else(|| anyhow!("world_from_camera must be a list of 16 numbers"))?
                .iter()
                .map(|x| x.as_f64().map(|x| x as f32))
                .collect::<Option<_>>()
                .ok_or_else(|| anyhow!("world_from_camera has a non-number"))?;
            Some(pose_of(&m)?)
        }
    };
    Ok(CameraFile {
        pinhole: p,
        pose,
        format: "SPEC.md camera JSON",
        depth_scale: None,
    })
}

/// Open3D's matrices are column-major lists.
fn column_major(v: &Value, k: &str, n: usize) -> Result<Vec<f32>> {
    let list = v
        .get(k)
        .ok_or_else(|| anyhow!("missing field {k}"))?
        .as_array()
        .ok_or_else(|| anyhow!("field {k} must be a list of {n} numbers"))?;
    if list.len() != n {
        bail!("field {k} needs {n} numbers, found {}", list.len());
    }
    let m: Vec<f32> = list
        .iter()
        .map(|x| x.as_f64().map(|x| x as f32))
        .collect::<Option<_>>()
        .ok_or_else(|| anyhow!("field {k} has a non-number"))?;
    // to row-major
    let s = (n as f64).sqrt() as usize;
    Ok((0..n).map(|i| m[(i % s) * s + i / s]).collect())
}

fn open3d_intrinsic(v: &Value) -> Result<CameraFile> {
    let k = column_major(v, "intrinsic_matrix", 9)?;
    let k: [f32; 9] = k.try_into().expect("nine numbers");
    Ok(CameraFile {
        pinhole: from_k(&k, Some(size(v)?))?,
        pose: None,
        format: "Open3D PinholeCameraIntrinsic JSON",
        depth_scale: None,
    })
}

fn open3d_parameters(v: &Value) -> Result<CameraFile> {
    let intr = v
        .get("intrinsic")
        .ok_or_else(|| anyhow!("missing field intrinsic"))?;
    let mut c = open3d_intrinsic(intr).map_err(|e| anyhow!("intrinsic: {e}"))?;
    // Open3D's extrinsic is world to camera
    let e = column_major(v, "extrinsic", 16)?;
    let camera_from_world = pose_of(&e).map_err(|e| anyhow!("extrinsic: {e}"))?;
    let world_from_camera = camera_from_world.inverse();
    let rows = world_from_camera.transpose().to_cols_array();
    c.pose = Some(pose_of(&rows)?);
    c.format = "Open3D PinholeCameraParameters JSON";
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("cssc-cam-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn every_format_reads_the_same_intrinsics() {
        let want = Pinhole::sized(500.0, 510.0, 320.5, 240.25, 640, 480);
        let spec = tmp(
            "spec.json",
            r#"{"width":640,"height":480,"fx":500,"fy":510,"cx":320.5,"cy":240.25}"#,
        );
        let c = read(spec.to_str().unwrap()).unwrap();
        assert_eq!((c.pinhole, c.pose), (want, None));
        let o3d = tmp(
            "o3d.json",
            r#"{"width":640,"height":480,"intrinsic_matrix":[500,0,0,0,510,0,320.5,240.25,1]}"#,
        );
        assert_eq!(read(o3d.to_str().unwrap()).unwrap().pinhole, want);
        let scannet = tmp(
            "intrinsic_depth.txt",
            "500 0 320.5 0\n0 510 240.25 0\n0 0 1 0\n0 0 0 1\n",
        );
        let c = read(scannet.to_str().unwrap()).unwrap();
        assert_eq!(c.pinhole, Pinhole { size: None, ..want });
        assert_eq!(
            from_list("500,510,320.5,240.25").unwrap(),
            Pinhole { size: None, ..want }
        );
        let tum = read("fr1").unwrap();
        assert_eq!(tum.depth_scale, Some(5000.0));
        assert_eq!(tum.pinhole.fx, 517.3);
    }

    #[test]
    fn poses_read_the_same_from_text_and_open3d() {
        // a camera 1.5 m up, turned 90 degrees about +Y
        let rows = "0 0 1 2\n0 1 0 1.5\n-1 0 0 -3\n0 0 0 1\n";
        let p = read_pose(&tmp("pose.txt", rows)).unwrap();
        assert_eq!(
            p.transform_point3(glam::Vec3::ZERO),
            glam::vec3(2.0, 1.5, -3.0)
        );
        // Open3D: the extrinsic (world to camera), column-major
        let e = p.inverse().to_cols_array();
        let json = format!(
            r#"{{"class_name":"PinholeCameraParameters","extrinsic":{:?},"intrinsic":{{"width":640,"height":480,"intrinsic_matrix":[500,0,0,0,500,0,320,240,1]}}}}"#,
            e
        );
        let c = read(tmp("params.json", &json).to_str().unwrap()).unwrap();
        let q = c.pose.unwrap();
        assert!(
            (q - p).to_cols_array().iter().all(|d| d.abs() < 1e-5),
            "{q:?}"
        );
    }

    #[test]
    fn bad_files_name_the_format_and_the_field() {
        let e = |text: &str| {
            format!(
                "{:#}",
                read(tmp("bad", text).to_str().unwrap()).unwrap_err()
            )
        };
        assert!(e(r#"{"width":640}"#).contains("missing field fx"));
        assert!(e(r#"{"width":640,"height":480,"fx":1,"fy":1,"cx":0}"#)
            .contains("SPEC.md camera JSON: missing field cy"));
        assert!(e(r#"{"width":640,"height":480,"intrinsic_matrix":[1,2]}"#)
            .contains("Open3D PinholeCameraIntrinsic: field intrinsic_matrix needs 9 numbers"));
        assert!(e("1 2 3").contains("4x4 or 3x3 matrix"));
        assert!(e("1 two 3").contains("\"two\" is not a number"));
        let pe = format!(
            "{:#}",
            read_pose(&tmp("p.txt", "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n"))
                .unwrap_err()
        );
        assert!(pe.contains("non-finite"), "{pe}");
        assert!(from_list("1,2,3").is_err());
        assert!(read("fr9").is_err());
    }
}
