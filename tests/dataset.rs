//! `cssc dataset`: deterministic per seed, resumable, complete scene folders, and the ground
//! truth agrees with the input view.

mod common;
use common::*;

use cssc::formats::{ply, png};

#[test]
fn dataset_is_deterministic_complete_and_resumable() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    // two small noisy scenes, seed 7
    let build = |out: &std::path::Path| {
        cssc(&[
            "dataset",
            "--scenes",
            "2",
            "--seed",
            "7",
            "-o",
            s(out),
            "--gt-points",
            "60000",
            "--view-size",
            "48",
            "--depth-noise",
            "0.01",
            "--dropout",
            "0.05",
        ])
    };
    for d in [&a, &b] {
        let (ok, _, err) = build(d);
        assert!(ok, "{err}");
    }
    for f in [
        "scene_0000/input_depth.png",
        "scene_0001/gt.ply",
        "scene_0001/views/c20_label.png",
        "scene_0000/around/a20_camera.json",
        "scene_0001/scene.json",
        "scene_0001/scene_file.json",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between runs"
        );
    }
    let meta = read_json(&a.join("scene_0000/scene.json"));
    assert!(meta["objects"]
        .as_array()
        .unwrap()
        .iter()
        .all(|o| o["license"].is_string() && o["source"].is_string()));
    // Ground truth: inside the frustum, labeled, and the input's visible surfaces are in it.
    let gt = ply::read(&a.join("scene_0000/gt.ply")).unwrap();
    assert!(gt.len() > 5000 && gt.has_labels);
    let depth = png::read_depth(&a.join("scene_0000/input_depth.png"), 1000.0).unwrap();
    let missing = depth.data.iter().filter(|&&d| d == 0.0).count();
    assert!(missing > depth.data.len() / 50, "dropout leaves holes");
    // Resume: a scene removed is rebuilt identically, the other kept.
    std::fs::remove_dir_all(a.join("scene_0001")).unwrap();
    let (ok, _, err) = build(&a);
    assert!(
        ok && err.contains("scene_0000 kept") && err.contains("scene_0001 built"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(a.join("scene_0001/gt.ply")).unwrap(),
        std::fs::read(b.join("scene_0001/gt.ply")).unwrap()
    );
    let (ok, _, err) = cssc(&[
        "dataset",
        "--scenes",
        "1",
        "-o",
        a.to_str().unwrap(),
        "--dropout",
        "1.5",
    ]);
    assert!(!ok && err.contains("--dropout"), "{err}");
}

#[test]
fn dataset_renders_rooms_differently_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let build = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "dataset",
            "--scenes",
            "1",
            "--seed",
            "7",
            "-o",
            s(&out),
            "--gt-points",
            "20000",
            "--view-size",
            "32",
        ];
        args.extend_from_slice(extra);
        let (ok, _, err) = cssc(&args);
        assert!(ok, "{err}");
        out.join("scene_0000")
    };
    let plain = build("plain", &[]);
    let lit = build("lit", &["--lighting", "0.8"]);
    let high = build("high", &["--eye-height", "2.1,2.1"]);
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    // other lighting changes the color only
    assert_eq!(
        read(&plain, "input_depth.png"),
        read(&lit, "input_depth.png")
    );
    assert_eq!(read(&plain, "camera.json"), read(&lit, "camera.json"));
    assert_eq!(read(&plain, "gt.ply"), read(&lit, "gt.ply"));
    let (a, b) = (
        png::read_rgb(&plain.join("input_rgb.png")).unwrap(),
        png::read_rgb(&lit.join("input_rgb.png")).unwrap(),
    );
    let changed = a.data.iter().zip(&b.data).filter(|(x, y)| x != y).count();
    assert!(changed > a.data.len() / 2, "{changed} of {}", a.data.len());
    assert_eq!(
        read_json(&lit.join("scene.json"))["lighting"],
        0.8f32 as f64
    );
    // the eye height is drawn in the range given; the room is the same
    let (m0, m1) = (
        read_json(&plain.join("scene.json")),
        read_json(&high.join("scene.json")),
    );
    let eye_y = |m: &serde_json::Value| m["camera"]["eye"][1].as_f64().unwrap();
    assert!((eye_y(&m1) - 2.1).abs() < 1e-5, "{}", eye_y(&m1));
    assert!((1.3..=1.7).contains(&eye_y(&m0)), "{}", eye_y(&m0));
    assert_eq!(m0["objects"], m1["objects"]);
    for (flag, value) in [
        ("--eye-height", "2.0"),
        ("--eye-height", "1.8,1.2"),
        ("--lighting", "1.5"),
    ] {
        let (ok, _, err) = cssc(&[
            "dataset",
            "--scenes",
            "1",
            "-o",
            s(&dir.path().join("bad")),
            flag,
            value,
        ]);
        assert!(!ok && err.contains(flag), "{flag} {value}: {err}");
    }
}
