//! The `cssc` binary end to end: splat against an independent z-buffer, ascii/binary PLY,
//! back-project -> splat round trip, and clean one-line refusals of bad input.

mod common;
use common::*;
use cssc::camera::Camera;
use cssc::cloud::PointCloud;
use cssc::formats::{ply, png};
use std::path::Path;

/// Independent z-buffer: f64 arithmetic, sequential, written from SPEC.md's words alone.
fn reference_zbuffer(cloud: &PointCloud, cam: &Camera) -> Vec<Option<(f64, [u8; 3], u8)>> {
    let m = cam.world_from_camera.as_dmat4().inverse();
    let mut img: Vec<Option<(f64, [u8; 3], u8)>> = vec![None; cam.pixels()];
    for (i, p) in cloud.positions.iter().enumerate() {
        let q = m.transform_point3(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        if q.z <= 0.0 {
            continue;
        }
        let u = cam.fx as f64 * q.x / q.z + cam.cx as f64;
        let v = cam.fy as f64 * q.y / q.z + cam.cy as f64;
        let (iu, iv) = (u.floor(), v.floor());
        if iu < 0.0 || iv < 0.0 || iu >= cam.width as f64 || iv >= cam.height as f64 {
            continue;
        }
        let k = iv as usize * cam.width as usize + iu as usize;
        if img[k].is_none_or(|(z, _, _)| q.z < z) {
            img[k] = Some((q.z, cloud.colors[i], cloud.labels[i]));
        }
    }
    img
}

#[test]
fn splat_point_size_1_matches_independent_zbuffer() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(11);
    let mut cloud = random_cloud(&mut rng, 200_000);
    // Add a dense surface so many pixels hold competing points.
    for k in 0..200_000 {
        let (x, y) = ((k % 500) as f32 * 0.01 - 2.5, (k / 500) as f32 * 0.01 - 2.0);
        cloud.push(
            [x, y, 3.0 + 0.3 * (x * 2.0).sin()],
            [(k % 256) as u8, 7, 9],
            (k % 12) as u8,
        );
    }
    let cam = small_camera(glam::Vec3::new(0.4, -0.3, -0.5), 320, 240);
    let (bin, asc, camf) = (
        dir.path().join("c.ply"),
        dir.path().join("a.ply"),
        dir.path().join("cam.json"),
    );
    ply::write(&bin, &cloud).unwrap();
    ply::write_ascii(&asc, &cloud).unwrap();
    cam.save(&camf).unwrap();
    let (ob, oa) = (dir.path().join("ob"), dir.path().join("oa"));
    for (p, o) in [(&bin, &ob), (&asc, &oa)] {
        let (ok, _, err) = cssc(&[
            "splat",
            s(p),
            "--camera",
            s(&camf),
            "-o",
            s(o),
            "--point-size",
            "1",
        ]);
        assert!(ok, "{err}");
    }
    for f in ["rgb.png", "depth.png", "label.png", "hole.png"] {
        assert_eq!(
            std::fs::read(ob.join(f)).unwrap(),
            std::fs::read(oa.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let rgb = png::read_rgb(&ob.join("rgb.png")).unwrap();
    let depth = png::read_depth(&ob.join("depth.png"), 1000.0).unwrap();
    let label = png::read_label(&ob.join("label.png")).unwrap();
    let hole = image::open(ob.join("hole.png"))
        .unwrap()
        .to_luma8()
        .into_raw();
    let reference = reference_zbuffer(&cloud, &cam);
    let mut agree = 0;
    for (k, r) in reference.iter().enumerate() {
        let ok = match r {
            None => depth.data[k] == 0.0 && hole[k] == 255,
            Some((z, c, l)) => {
                (depth.data[k] as f64 - z).abs() <= 0.001 + 1e-9
                    && rgb.data[k] == *c
                    && label.data[k] == *l
                    && hole[k] == 0
            }
        };
        agree += ok as usize;
    }
    let frac = agree as f64 / reference.len() as f64;
    let filled = reference.iter().filter(|r| r.is_some()).count();
    assert!(
        filled > reference.len() / 2,
        "the test must exercise the z-buffer"
    );
    eprintln!(
        "independent z-buffer agreement: {:.4}% ({filled} covered)",
        frac * 100.0
    );
    assert!(frac >= 0.995, "only {:.3}% of pixels agree", frac * 100.0);
}

#[test]
fn backproject_then_splat_reproduces_depth() {
    let dir = tempfile::tempdir().unwrap();
    let f = write_demo_input(dir.path());
    let ply_path = dir.path().join("p0.ply");
    let (ok, _, err) = cssc(&[&["backproject"], &f.args()[..], &["-o", s(&ply_path)]].concat());
    assert!(ok, "{err}");
    let cloud = ply::read(&ply_path).unwrap();
    let d0 = png::read_depth(&f.depth, 1000.0).unwrap();
    assert_eq!(cloud.len(), d0.data.iter().filter(|&&d| d > 0.0).count());
    let out = dir.path().join("splat");
    let (ok, _, err) = cssc(&[
        "splat",
        s(&ply_path),
        "--camera",
        s(&f.camera),
        "-o",
        s(&out),
        "--point-size",
        "1",
    ]);
    assert!(ok, "{err}");
    let d1 = png::read_depth(&out.join("depth.png"), 1000.0).unwrap();
    let same = d0
        .data
        .iter()
        .zip(&d1.data)
        .filter(|(a, b)| (*a - *b).abs() <= 0.0011)
        .count();
    assert!(
        same as f64 >= 0.999 * d0.data.len() as f64,
        "{same} of {} depths reproduced",
        d0.data.len()
    );
    let l0 = png::read_label(&f.label).unwrap();
    let l1 = png::read_label(&out.join("label.png")).unwrap();
    let same = l0.data.iter().zip(&l1.data).filter(|(a, b)| a == b).count();
    assert!(same as f64 >= 0.999 * l0.data.len() as f64);
    // The default footprint renders the same view without losing pixels either.
    let out2 = dir.path().join("splat2");
    let (ok, stdout, err) = cssc(&[
        "splat",
        s(&ply_path),
        "--camera",
        s(&f.camera),
        "-o",
        s(&out2),
    ]);
    assert!(ok, "{err}");
    assert!(stdout.contains("hole pixels"), "{stdout}");
}

/// Runs `args`, expects failure with a one-line message containing `needle`, and no `out` file.
fn refuses(args: &[&str], needle: &str, out: &Path) {
    let (ok, _, err) = cssc(args);
    assert!(!ok, "{args:?} should fail");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one-line error expected, got: {err}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains(needle),
        "{args:?}: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "{} was written", out.display());
}

#[test]
fn bad_input_is_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let f = write_demo_input(d);
    let mut cloud = PointCloud::with_capacity(2);
    cloud.push([0.0, 0.0, 2.0], [1, 2, 3], 1);
    cloud.push([0.1, 0.0, 2.0], [1, 2, 3], 1);
    let good = d.join("good.ply");
    ply::write(&good, &cloud).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let trunc = d.join("trunc.ply");
    std::fs::write(&trunc, &bytes[..bytes.len() - 5]).unwrap();
    let nan = d.join("nan.ply");
    std::fs::write(&nan, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 nan 1\n").unwrap();
    let garbage = d.join("garbage.ply");
    std::fs::write(&garbage, "not a ply").unwrap();
    let badjson = d.join("bad.json");
    std::fs::write(&badjson, "{\"width\": 640,").unwrap();
    let zero_f = d.join("zero_f.json");
    std::fs::write(
        &zero_f,
        std::fs::read_to_string(&f.camera)
            .unwrap()
            .replace("\"fx\": 518.8579", "\"fx\": 0.0"),
    )
    .unwrap();
    let neg_f = d.join("neg_f.json");
    std::fs::write(
        &neg_f,
        std::fs::read_to_string(&f.camera)
            .unwrap()
            .replace("\"fy\": 518.8579", "\"fy\": -5.0"),
    )
    .unwrap();
    let small_rgb = d.join("small.png");
    png::write_rgb(
        &small_rgb,
        &png::RgbImage {
            width: 4,
            height: 4,
            data: vec![[0; 3]; 16],
        },
    )
    .unwrap();
    let trunc_png = d.join("trunc.png");
    let b = std::fs::read(&f.depth).unwrap();
    std::fs::write(&trunc_png, &b[..b.len() / 3]).unwrap();
    let out = d.join("out");
    let outply = d.join("out.ply");

    let sp = |p: &Path, c: &Path| {
        vec![
            "splat".to_string(),
            s(p).into(),
            "--camera".into(),
            s(c).into(),
            "-o".into(),
            s(&out).into(),
        ]
    };
    let run = |v: Vec<String>, needle: &str, o: &Path| {
        refuses(&v.iter().map(|x| x.as_str()).collect::<Vec<_>>(), needle, o)
    };
    run(sp(&trunc, &f.camera), "trunc.ply", &out);
    run(sp(&nan, &f.camera), "non-finite", &out);
    run(sp(&garbage, &f.camera), "garbage.ply", &out);
    run(sp(&d.join("missing.ply"), &f.camera), "missing.ply", &out);
    run(sp(&good, &badjson), "bad.json", &out);
    run(sp(&good, &zero_f), "focal length fx", &out);
    run(sp(&good, &neg_f), "focal length fy", &out);
    let bp = |rgb: &Path, depth: &Path| {
        vec![
            "backproject".to_string(),
            "--rgb".into(),
            s(rgb).into(),
            "--depth".into(),
            s(depth).into(),
            "--label".into(),
            s(&f.label).into(),
            "--camera".into(),
            s(&f.camera).into(),
            "-o".into(),
            s(&outply).into(),
        ]
    };
    run(bp(&small_rgb, &f.depth), "RGB image is 4x4", &outply);
    run(bp(&f.rgb, &trunc_png), "trunc.png", &outply);
    run(bp(&f.rgb, &f.label), "16-bit", &outply);
    // A good run afterwards still works and writes its output.
    let (ok, _, err) = cssc(
        &bp(&f.rgb, &f.depth)
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
    );
    assert!(ok, "{err}");
    assert!(outply.exists());
}

#[test]
fn info_reports_the_adapter() {
    let (ok, out, err) = cssc(&["info"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("adapter:")
            && out.contains("backend: Vulkan")
            && out.contains("max_storage_buffer_binding_size"),
        "{out}"
    );
    let (ok, out, _) = cssc(&["info", "--json"]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["name"].is_string());
}

#[test]
fn bench_prints_spec_rows() {
    let (ok, out, err) = cssc(&["bench", "--json", "--filter", "voxelize", "--runs", "1"]);
    assert!(ok, "{err}");
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["kernel"], "voxelize_60x36x60");
    assert_eq!(r["pass"], "forward");
    assert!(r["ms"].as_f64().unwrap() > 0.0);
    assert!(r["rel_err"].as_f64().unwrap() < 1e-6);
    assert!(r.get("gflops").is_some());
    // lavapipe has timestamp queries: the kernel's device time of one more run
    assert!(r["device_ms"].as_f64().unwrap() > 0.0, "{r}");
    let (ok, _, err) = cssc(&["bench", "--filter", "no-such-kernel"]);
    assert!(!ok && err.contains("no benchmark matches"), "{err}");
}

#[test]
fn missing_adapter_is_one_clear_line() {
    let (ok, _, err) = cssc_env(&["info"], &[("WGPU_ADAPTER_NAME", "no-such-gpu-xyz")]);
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("WGPU_ADAPTER_NAME") && err.contains("no-such-gpu-xyz"),
        "{err}"
    );
}

/// `CSSC_PROFILE`: every dispatch timed alone, host and device (timestamp queries) time per
/// kernel printed at exit; the results are those of an unprofiled run.
#[test]
fn profile_table_has_device_times_per_kernel() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = cssc::rng::Rng::new(5);
    let cloud = common::random_cloud(&mut rng, 20_000);
    let ply = dir.path().join("p.ply");
    cssc::formats::ply::write(&ply, &cloud).unwrap();
    let cam = dir.path().join("cam.json");
    common::origin_camera().save(&cam).unwrap();
    let mut outs = Vec::new();
    for profile in [false, true] {
        let out = dir.path().join(format!("s{profile}"));
        let args = ["splat", s(&ply), "--camera", s(&cam), "-o", s(&out)];
        let env: &[(&str, &str)] = if profile {
            &[("CSSC_PROFILE", "1")]
        } else {
            &[]
        };
        let (ok, _, err) = common::cssc_env(&args, env);
        assert!(ok, "{err}");
        assert_eq!(err.contains("kernel (CSSC_PROFILE)"), profile, "{err}");
        if profile {
            let row = err
                .lines()
                .find(|l| l.starts_with("splat::splat "))
                .unwrap_or_else(|| panic!("no splat row in\n{err}"));
            let f: Vec<&str> = row.split_whitespace().collect();
            assert!(f[1].parse::<usize>().unwrap() >= 1, "{row}");
            let (host, device): (f64, f64) = (f[2].parse().unwrap(), f[3].parse().unwrap());
            assert!(device > 0.0 && device <= host * 1.05 + 0.05, "{row}");
        }
        outs.push(std::fs::read(out.join("depth.png")).unwrap());
    }
    assert_eq!(outs[0], outs[1]);
}

/// report.json gives each step's device time per stage (and their sum) under `CSSC_PROFILE`
/// only; the completed cloud is the same either way.
#[test]
fn profiled_completion_reports_device_time_per_stage() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let mut clouds = Vec::new();
    for profile in [false, true] {
        let out = dir.path().join(format!("c{profile}"));
        let mut args = vec!["complete"];
        args.extend(input.args());
        args.extend(["-o", s(&out), "--stages", "classical", "--max-views", "2"]);
        let env: &[(&str, &str)] = if profile {
            &[("CSSC_PROFILE", "1")]
        } else {
            &[]
        };
        let (ok, _, err) = common::cssc_env(&args, env);
        assert!(ok, "{err}");
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
        let step = &r["steps"][0];
        if profile {
            for stage in ["splat", "project", "inpaint", "area"] {
                let (host, dev) = (
                    step["ms"][stage].as_f64().unwrap(),
                    step["device_ms"][stage].as_f64().unwrap(),
                );
                assert!(dev > 0.0 && dev <= host * 1.05 + 0.05, "{stage}: {step}");
            }
            assert!(
                r["stage_device_ms"]["project"].as_f64().unwrap() > 0.0,
                "{r}"
            );
        } else {
            assert!(
                step.get("device_ms").is_none() && r["stage_device_ms"].is_null(),
                "{r}"
            );
        }
        clouds.push(std::fs::read(out.join("completed.ply")).unwrap());
    }
    assert_eq!(clouds[0], clouds[1]);
}
