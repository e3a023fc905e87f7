//! `cssc voxelize` and `cssc project` from files: the projected voxelized input reproduces the
//! input depth to voxel accuracy, gradients are written, SSCNet's TSDF is placed and encoded,
//! and bad volumes are refused in one line.

mod common;
use common::*;
use std::path::Path;

use cssc::formats::{npy, ply, png};
use cssc::scene::analytic;
use cssc::volume::Grid;

/// `cssc project V S --grid G --camera C -o OUT [extra...]`.
fn project(
    v: &Path,
    logits: &Path,
    grid: &Path,
    cam: &Path,
    out: &Path,
    extra: &[&str],
) -> (bool, String, String) {
    let mut args = vec![
        "project",
        s(v),
        s(logits),
        "--grid",
        s(grid),
        "--camera",
        s(cam),
        "-o",
        s(out),
    ];
    args.extend_from_slice(extra);
    cssc(&args)
}

#[test]
fn voxelize_then_project_reproduces_input_depth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (cam, cloud) = analytic::demo_cloud(6.0);
    let depth = analytic::demo_view(6.0).1.depth_image();
    let (pp, gp, cp) = (d.join("p.ply"), d.join("grid.json"), d.join("cam.json"));
    ply::write(&pp, &cloud).unwrap();
    cam.save(&cp).unwrap();
    let grid = Grid {
        origin: [-3.1, -0.1, -3.1],
        voxel_size: 0.1,
        dims: [62, 30, 68],
    };
    grid.save(&gp).unwrap();
    let (occ, lab, empty, logits, gt) = (
        d.join("occ.npy"),
        d.join("lab.npy"),
        d.join("v.npy"),
        d.join("s.npy"),
        d.join("gt.npy"),
    );
    let (ok, _, err) = cssc(&[
        "voxelize",
        s(&pp),
        "--grid",
        s(&gp),
        "-o",
        s(&occ),
        "--labels",
        s(&lab),
        "--empty",
        s(&empty),
        "--logits",
        s(&logits),
        "--gt",
        s(&gt),
        "--factor",
        "2",
    ]);
    assert!(ok, "{err}");
    assert_eq!(npy::read(&gt).unwrap().shape, vec![31, 15, 34]);
    assert_eq!(npy::read(&logits).unwrap().shape, vec![62, 30, 68, 12]);
    let out = d.join("proj");
    let (ok, _, err) = project(&empty, &logits, &gp, &cp, &out, &[]);
    assert!(ok, "{err}");
    let pd = npy::read(&out.join("depth.npy")).unwrap();
    assert_eq!(pd.shape, vec![480, 640]);
    assert_eq!(
        npy::read(&out.join("seg.npy")).unwrap().shape,
        vec![480, 640, 12]
    );
    // Every ray enters the occupied voxel holding its surface point at or before that point,
    // early by at most the voxel's extent along the ray (large at grazing angles).
    let mut errs: Vec<f32> = vec![];
    let mut late = 0;
    for (a, b) in pd.data.iter().zip(&depth.data) {
        if *b > 0.0 {
            errs.push(b - a);
            late += (*a > *b + 0.01) as usize;
        }
    }
    errs.sort_by(f32::total_cmp);
    let median = errs[errs.len() / 2];
    eprintln!(
        "projected depth: median early {median:.3} m, {late} late of {}",
        errs.len()
    );
    assert!(
        late as f64 <= 0.01 * errs.len() as f64,
        "{late} rays passed their surface"
    );
    assert!(
        (0.0..0.15).contains(&median),
        "median {median} (voxels are 0.1 m)"
    );
    // Gradients.
    let g = d.join("g.npy");
    npy::write(&g, &[480, 640], &vec![1.0; 480 * 640]).unwrap();
    let (ok, _, err) = project(&empty, &logits, &gp, &cp, &out, &["--grad-depth", s(&g)]);
    assert!(ok, "{err}");
    let gv = npy::read(&out.join("grad_v.npy")).unwrap();
    assert_eq!(gv.shape, vec![62, 30, 68]);
    assert!(gv.data.iter().any(|&x| x != 0.0));
    assert!(npy::read(&out.join("grad_s.npy"))
        .unwrap()
        .data
        .iter()
        .all(|&x| x == 0.0));
    // Bad volumes: wrong shape, out-of-range probabilities, bad grid.
    let bad = d.join("bad.npy");
    npy::write(&bad, &[2, 2, 2], &[0.5; 8]).unwrap();
    let out2 = d.join("proj2");
    let (ok, _, err) = project(&bad, &logits, &gp, &cp, &out2, &[]);
    assert!(
        !ok && err.trim().lines().count() == 1 && err.contains("bad.npy"),
        "{err}"
    );
    let v = npy::read(&empty).unwrap();
    npy::write(
        &bad,
        &v.shape,
        &v.data.iter().map(|x| x * 2.0).collect::<Vec<_>>(),
    )
    .unwrap();
    let (ok, _, err) = project(&bad, &logits, &gp, &cp, &out2, &[]);
    assert!(!ok && err.contains("probability"), "{err}");
    let badgrid = d.join("badgrid.json");
    std::fs::write(
        &badgrid,
        r#"{"origin":[0,0,0],"voxel_size":0,"dims":[62,30,68]}"#,
    )
    .unwrap();
    let (ok, _, err) = project(&empty, &logits, &badgrid, &cp, &out2, &[]);
    assert!(!ok && err.contains("voxel_size"), "{err}");
    assert!(!out2.exists());
    // SSCNet's TSDF with its own grid placement.
    let (dp, tp, gout) = (
        d.join("depth.png"),
        d.join("tsdf.npy"),
        d.join("sscnet_grid.json"),
    );
    png::write_depth(&dp, &depth).unwrap();
    let (ok, _, err) = cssc(&[
        "voxelize",
        "--tsdf",
        "--depth",
        s(&dp),
        "--camera",
        s(&cp),
        "-o",
        s(&tp),
        "--grid-out",
        s(&gout),
    ]);
    assert!(ok, "{err}");
    let t = npy::read(&tp).unwrap();
    assert_eq!(t.shape, vec![240, 144, 240]);
    assert!(t
        .data
        .iter()
        .all(|v| v.abs() >= 0.001 - 1e-7 && v.abs() <= 1.0));
    assert!(
        t.data.iter().filter(|v| v.abs() > 0.5).count() > 10_000,
        "a surface band must show"
    );
    let g = Grid::load(&gout).unwrap();
    assert_eq!(g.dims, [240, 144, 240]);
}
