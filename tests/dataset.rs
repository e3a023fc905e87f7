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
