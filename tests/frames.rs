//! Frames as sensors and datasets give them (`cssc::frame`, `cssc complete`'s input options): a
//! frame without a pose completes as well as with its true one (rooms of a seed no tuning used),
//! its up axis found within 3 degrees; a tilted pose is warned about; the same frame as SPEC.md
//! JSON, Open3D intrinsics + a pose, ScanNet text files, `--intrinsics` and a Z-up pose gives
//! the same completed.ply; depth at scale 5000 as at 1000; broken depth (zeros, NaNs, flying
//! pixels) completes; colour at twice the depth's resolution lands on the depth's pixels;
//! completed.ply says which points are real; every bad file gives one clear error.

mod common;
use common::{cssc, fresh, read_json, s};
use cssc::formats::ply;
use glam::{Mat4, Vec3};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Three generated rooms (seed 11: no training or tuning used it), built once.
fn rooms() -> &'static PathBuf {
    static ROOMS: OnceLock<PathBuf> = OnceLock::new();
    ROOMS.get_or_init(|| {
        let d = fresh("frames_rooms");
        let (ok, _, err) = cssc(&[
            "dataset",
            "--scenes",
            "3",
            "--seed",
            "11",
            "--config",
            "tiny",
            "--gt-points",
            "150000",
            "-o",
            s(&d),
        ]);
        assert!(ok, "{err}");
        d
    })
}

/// The true pose of a room's camera (SPEC.md JSON, row-major).
fn true_pose(room: &Path) -> Mat4 {
    let v = read_json(&room.join("camera.json"));
    let m: Vec<f32> = v["world_from_camera"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    Mat4::from_cols_array(&m.try_into().unwrap()).transpose()
}

fn rows(m: &Mat4) -> String {
    let a = m.transpose().to_cols_array();
    a.chunks(4)
        .map(|r| {
            r.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `cssc complete` of `room`'s input with `args` (tiny, classical stages, greedy, 3 views): its
/// stderr.
fn complete(room: &Path, out: &Path, args: &[&str]) -> String {
    complete_rgb(room, &room.join("input_rgb.png"), out, args)
}

/// The same with another colour image.
fn complete_rgb(room: &Path, rgb: &Path, out: &Path, args: &[&str]) -> String {
    let label = room.join("input_label.png");
    let mut a = vec![
        "complete",
        "--rgb",
        s(rgb),
        "--label",
        s(&label),
        "-o",
        s(out),
        "--config",
        "tiny",
        "--stages",
        "classical",
        "--planner",
        "greedy",
        "--max-views",
        "3",
    ];
    a.extend_from_slice(args);
    let (ok, _, err) = cssc(&a);
    assert!(ok, "{a:?}: {err}");
    err
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_frame_without_a_pose_completes_as_with_its_true_one() {
    let (mut cd, mut c2) = ([0.0; 2], [0.0; 2]);
    for k in 0..3 {
        let room = rooms().join(format!("scene_{k:04}"));
        let dir = fresh(&format!("frames_pose_{k}"));
        std::fs::create_dir_all(&dir).unwrap();
        let mut cam = read_json(&room.join("camera.json"));
        cam.as_object_mut().unwrap().remove("world_from_camera");
        let nopose = dir.join("nopose.json");
        std::fs::write(&nopose, cam.to_string()).unwrap();
        let depth = room.join("input_depth.png");
        let with = dir.join("true");
        complete(
            &room,
            &with,
            &[
                "--depth",
                s(&depth),
                "--camera",
                s(&room.join("camera.json")),
            ],
        );
        let est = dir.join("estimated");
        complete(&room, &est, &["--depth", s(&depth), "--camera", s(&nopose)]);
        let rep = read_json(&est.join("report.json"));
        assert_eq!(rep["input"]["pose"], "estimated from the depth");
        let m: Vec<f32> = rep["input"]["world_from_camera"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        let t_est = Mat4::from_cols_array(&m.try_into().unwrap()).transpose();
        let t_true = true_pose(&room);
        // the up axis within 3 degrees: world +Y in camera coordinates
        let up = |t: &Mat4| glam::Mat3::from_mat4(*t).transpose() * Vec3::Y;
        let err = up(&t_est)
            .dot(up(&t_true))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(err < 3.0, "scene {k}: up off by {err} degrees");
        // the completion, mapped back to the true world (the README's recipe), scored
        let mut c = ply::read(&est.join("completed.ply")).unwrap();
        let back = t_true * t_est.inverse();
        for p in &mut c.positions {
            *p = back.transform_point3(Vec3::from(*p)).to_array();
        }
        let gt = ply::read(&room.join("gt.ply")).unwrap();
        let backend = cssc::eval::Backend::fastest(common::ctx());
        let a = cssc::eval::evaluate(
            &ply::read(&with.join("completed.ply")).unwrap(),
            &gt,
            None,
            backend,
        )
        .unwrap();
        let b = cssc::eval::evaluate(&c, &gt, None, backend).unwrap();
        eprintln!(
            "scene {k}: up {err:.2} deg, cd_l1 {:.4} -> {:.4}, C_0.02 {:.2} -> {:.2}",
            a.cd_l1, b.cd_l1, a.completeness[0], b.completeness[0]
        );
        cd[0] += a.cd_l1;
        cd[1] += b.cd_l1;
        c2[0] += a.completeness[0];
        c2[1] += b.completeness[0];
    }
    assert!(
        cd[1] <= 1.05 * cd[0],
        "cd_l1 {} without the pose against {} with it",
        cd[1] / 3.0,
        cd[0] / 3.0
    );
    assert!(
        (c2[1] - c2[0]).abs() / 3.0 <= 2.0,
        "C_0.02 {} against {}",
        c2[1] / 3.0,
        c2[0] / 3.0
    );
}

#[test]
fn a_tilted_pose_is_warned_about() {
    let room = rooms().join("scene_0000");
    let dir = fresh("frames_tilted");
    std::fs::create_dir_all(&dir).unwrap();
    let tilted = true_pose(&room) * Mat4::from_rotation_x(20f32.to_radians());
    let pose = dir.join("pose.txt");
    std::fs::write(&pose, rows(&tilted)).unwrap();
    let err = complete(
        &room,
        &dir.join("out"),
        &[
            "--depth",
            s(&room.join("input_depth.png")),
            "--camera",
            s(&room.join("camera.json")),
            "--pose",
            s(&pose),
        ],
    );
    assert!(
        err.contains("warning: the given pose's up axis is") && err.contains("--estimate-pose"),
        "{err}"
    );
    let rep = read_json(&dir.join("out/report.json"));
    let a = rep["input"]["given_pose_check"]["up_disagreement_deg"]
        .as_f64()
        .unwrap();
    assert!((a - 20.0).abs() < 3.0, "{a}");
    // the true pose is not warned about
    let err = complete(
        &room,
        &dir.join("out2"),
        &[
            "--depth",
            s(&room.join("input_depth.png")),
            "--camera",
            s(&room.join("camera.json")),
        ],
    );
    assert!(!err.contains("warning: the given pose"), "{err}");
}

#[test]
fn every_camera_format_gives_the_same_completion() {
    let room = rooms().join("scene_0001");
    let dir = fresh("frames_formats");
    std::fs::create_dir_all(&dir).unwrap();
    let cam = read_json(&room.join("camera.json"));
    let (fx, fy, cx, cy) = ["fx", "fy", "cx", "cy"]
        .map(|k| cam[k].as_f64().unwrap())
        .into();
    let pose = true_pose(&room);
    let pose_txt = dir.join("pose.txt");
    std::fs::write(&pose_txt, rows(&pose)).unwrap();
    let o3d = dir.join("intrinsic.json");
    std::fs::write(
        &o3d,
        format!(
            r#"{{"width":640,"height":480,"intrinsic_matrix":[{fx},0,0,0,{fy},0,{cx},{cy},1]}}"#
        ),
    )
    .unwrap();
    let scannet = dir.join("intrinsic_depth.txt");
    std::fs::write(
        &scannet,
        format!("{fx} 0 {cx} 0\n0 {fy} {cy} 0\n0 0 1 0\n0 0 0 1\n"),
    )
    .unwrap();
    // the pose in a Z-up world (as ScanNet's): --pose-z-up turns it back
    let z_up = cssc::frame::y_up_from_z_up().inverse() * pose;
    let pose_z = dir.join("pose_z_up.txt");
    std::fs::write(&pose_z, rows(&z_up)).unwrap();
    let list = format!("{fx},{fy},{cx},{cy}");
    let depth = room.join("input_depth.png");
    let spec = dir.join("spec");
    complete(
        &room,
        &spec,
        &[
            "--depth",
            s(&depth),
            "--camera",
            s(&room.join("camera.json")),
        ],
    );
    let want = bytes(&spec.join("completed.ply"));
    for (name, args) in [
        ("open3d", vec!["--camera", s(&o3d), "--pose", s(&pose_txt)]),
        (
            "scannet",
            vec!["--camera", s(&scannet), "--pose", s(&pose_txt)],
        ),
        (
            "intrinsics",
            vec!["--intrinsics", &list, "--pose", s(&pose_txt)],
        ),
        (
            "z_up",
            vec!["--camera", s(&scannet), "--pose", s(&pose_z), "--pose-z-up"],
        ),
    ] {
        let out = dir.join(name);
        let mut a = vec!["--depth", s(&depth)];
        a.extend(args);
        complete(&room, &out, &a);
        assert!(
            bytes(&out.join("completed.ply")) == want,
            "{name}: another completed.ply"
        );
    }
    // depth at scale 5000 (TUM's): the same depths, the same completion
    let mm = image::open(&depth).unwrap().to_luma16();
    let five = image::ImageBuffer::from_fn(mm.width(), mm.height(), |x, y| {
        image::Luma([mm.get_pixel(x, y).0[0] * 5])
    });
    let d5 = dir.join("depth_5000.png");
    five.save(&d5).unwrap();
    let out = dir.join("scale5000");
    complete(
        &room,
        &out,
        &[
            "--depth",
            s(&d5),
            "--depth-scale",
            "5000",
            "--camera",
            s(&room.join("camera.json")),
        ],
    );
    let (a, b) = (
        ply::read(&spec.join("completed.ply")).unwrap(),
        ply::read(&out.join("completed.ply")).unwrap(),
    );
    assert_eq!(a.len(), b.len(), "scale 5000: another number of points");
    let worst = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| (Vec3::from(*p) - Vec3::from(*q)).length())
        .fold(0f32, f32::max);
    assert!(worst < 1e-5, "scale 5000: points moved by {worst} m");
}

#[test]
fn broken_depth_and_colour_at_another_resolution_complete() {
    let room = rooms().join("scene_0002");
    let dir = fresh("frames_broken");
    std::fs::create_dir_all(&dir).unwrap();
    let cam = room.join("camera.json");
    // depth in metres as float32 .npy: 10% zeros, 10% NaN or inf, noisy edges
    let mm = image::open(room.join("input_depth.png"))
        .unwrap()
        .to_luma16();
    let (w, h) = mm.dimensions();
    let mut rng = common::Rng::new(9);
    let mut d: Vec<f32> = mm.pixels().map(|p| p.0[0] as f32 / 1000.0).collect();
    let src = d.clone();
    for i in 0..d.len() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        let u = rng.uniform_f64();
        if u < 0.1 {
            d[i] = 0.0;
        } else if u < 0.15 {
            d[i] = f32::NAN;
        } else if u < 0.2 {
            d[i] = f32::INFINITY;
        } else if x > 0 && y > 0 && (src[i] - src[i - 1]).abs() > 0.2 {
            // a flying pixel between the two sides of an edge
            d[i] = 0.5 * (src[i] + src[i - 1]);
        }
    }
    let npy = dir.join("depth.npy");
    cssc::formats::npy::write(&npy, &[h as usize, w as usize], &d).unwrap();
    let out = dir.join("npy");
    complete(&room, &out, &["--depth", s(&npy), "--camera", s(&cam)]);
    let rep = read_json(&out.join("report.json"));
    let missing = rep["input"]["depth_missing_pixels"].as_u64().unwrap();
    assert!(missing as f64 > 0.18 * (w * h) as f64, "{missing} missing");
    assert!(rep["input"]["flying_pixels_dropped"].as_u64().unwrap() > 0);
    assert!(rep["output_points"].as_u64().unwrap() > rep["input_points"].as_u64().unwrap());
    // colour at twice the depth's resolution (each pixel a 2x2 block), with its camera and
    // without (by the size ratio): the same colours on the depth's pixels, the same completion
    let rgb = image::open(room.join("input_rgb.png")).unwrap().to_rgb8();
    let big = image::ImageBuffer::from_fn(2 * w, 2 * h, |x, y| *rgb.get_pixel(x / 2, y / 2));
    let big_path = dir.join("rgb_2x.png");
    big.save(&big_path).unwrap();
    let v = read_json(&cam);
    let c2 = dir.join("rgb_camera.json");
    std::fs::write(
        &c2,
        format!(
            r#"{{"width":{},"height":{},"intrinsic_matrix":[{},0,0,0,{},0,{},{},1]}}"#,
            2 * w,
            2 * h,
            2.0 * v["fx"].as_f64().unwrap(),
            2.0 * v["fy"].as_f64().unwrap(),
            2.0 * v["cx"].as_f64().unwrap(),
            2.0 * v["cy"].as_f64().unwrap()
        ),
    )
    .unwrap();
    let depth = room.join("input_depth.png");
    let plain = dir.join("plain");
    complete(&room, &plain, &["--depth", s(&depth), "--camera", s(&cam)]);
    let want = bytes(&plain.join("completed.ply"));
    let with_cam = dir.join("rgb2x_cam");
    complete_rgb(
        &room,
        &big_path,
        &with_cam,
        &[
            "--depth",
            s(&depth),
            "--camera",
            s(&cam),
            "--rgb-camera",
            s(&c2),
        ],
    );
    assert!(
        bytes(&with_cam.join("completed.ply")) == want,
        "through --rgb-camera"
    );
    let ratio = dir.join("rgb2x_ratio");
    let err = complete_rgb(
        &room,
        &big_path,
        &ratio,
        &["--depth", s(&depth), "--camera", s(&cam)],
    );
    assert!(err.contains("warning: the RGB image is 1280x960"), "{err}");
    assert!(
        bytes(&ratio.join("completed.ply")) == want,
        "by the size ratio"
    );
}

#[test]
fn completed_ply_says_which_points_are_real() {
    let room = rooms().join("scene_0000");
    let out = fresh("frames_source");
    complete(
        &room,
        &out,
        &[
            "--depth",
            s(&room.join("input_depth.png")),
            "--camera",
            s(&room.join("camera.json")),
        ],
    );
    let c = ply::read(&out.join("completed.ply")).unwrap();
    assert!(c.has_sources());
    let rep = read_json(&out.join("report.json"));
    let steps = rep["steps"].as_array().unwrap();
    let observed = c.source.iter().filter(|&&s| s == 0).count();
    assert_eq!(observed as u64, rep["input_points"].as_u64().unwrap());
    for (k, st) in steps.iter().enumerate() {
        let n = c.source.iter().filter(|&&s| s as usize == k + 1).count();
        assert_eq!(
            n as u64,
            st["points_added"].as_u64().unwrap(),
            "step {}",
            k + 1
        );
    }
    assert!(c.source.iter().all(|&s| s as usize <= steps.len()));
    for (s, q) in c.source.iter().zip(&c.confidence) {
        if *s == 0 {
            assert_eq!(*q, 1.0);
        } else {
            assert!(*q > 0.0 && *q <= 1.0, "a filled point's confidence {q}");
        }
    }
    // a robot keeps what was seen: the observed points are the input's
    let strip = out.join("source.png");
    let (ok, _, err) = cssc(&[
        "view",
        s(&out.join("completed.ply")),
        "--color",
        "source",
        "-o",
        s(&strip),
        "--tile",
        "64x48",
    ]);
    assert!(ok, "{err}");
    let img = image::open(&strip).unwrap().to_rgb8();
    let grey = img.pixels().filter(|p| p.0 == [158, 158, 158]).count();
    assert!(grey > 500, "observed points drawn grey: {grey}");
    // a cloud without sources is refused by --color source, naming the file
    let (ok, _, err) = cssc(&[
        "view",
        s(&room.join("gt.ply")),
        "--color",
        "source",
        "-o",
        s(&out.join("x.png")),
    ]);
    assert!(
        !ok && err.contains("gt.ply") && err.contains("no source"),
        "{err}"
    );
}

#[test]
fn bad_files_give_one_clear_error() {
    let room = rooms().join("scene_0000");
    let dir = fresh("frames_bad");
    std::fs::create_dir_all(&dir).unwrap();
    let w = |name: &str, text: &str| -> String {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let depth = room.join("input_depth.png").display().to_string();
    let cam = room.join("camera.json").display().to_string();
    let no_fx = w(
        "no_fx.json",
        r#"{"width":640,"height":480,"fy":1,"cx":1,"cy":1}"#,
    );
    let o3d = w(
        "o3d.json",
        r#"{"width":640,"height":480,"intrinsic_matrix":[1,2,3]}"#,
    );
    let txt = w("k.txt", "500 0 320\n0 500\n");
    let pose = w(
        "pose.txt",
        "-inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf",
    );
    let npy = dir.join("bad.npy");
    cssc::formats::npy::write(&npy, &[4, 5, 6], &[0.0; 120]).unwrap();
    let npy = npy.display().to_string();
    for (args, needle) in [
        (
            vec!["--depth", &depth, "--camera", &no_fx],
            "missing field fx",
        ),
        (
            vec!["--depth", &depth, "--camera", &o3d],
            "Open3D PinholeCameraIntrinsic: field intrinsic_matrix needs 9 numbers",
        ),
        (
            vec!["--depth", &depth, "--camera", &txt],
            "4x4 or 3x3 matrix",
        ),
        (
            vec!["--depth", &depth, "--camera", &cam, "--pose", &pose],
            "non-finite",
        ),
        (
            vec!["--depth", &npy, "--camera", &cam],
            "(height, width) float32",
        ),
        (
            vec!["--depth", &depth, "--intrinsics", "1,2"],
            "expected four numbers",
        ),
        (vec!["--depth", &depth, "--camera", "fr7"], "fr1, fr2, fr3"),
    ] {
        let out = dir.join("out");
        let rgb = room.join("input_rgb.png");
        let mut a = vec![
            "complete",
            "--rgb",
            s(&rgb),
            "-o",
            s(&out),
            "--config",
            "tiny",
        ];
        a.extend(args.iter().copied());
        let (ok, _, err) = cssc(&a);
        assert!(!ok, "{a:?} should fail");
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error")).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!out.exists());
    }
}
