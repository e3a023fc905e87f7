//! The benchmark's ceiling rows (`cssc::benchmark::oracle`): the ground truth's maps, the
//! oracle fill, the true volume and the ceiling's visibility, on fixtures with known answers;
//! then `oracle-inpaint` and `ceiling` end to end on a generated room.

mod common;

use cssc::benchmark::oracle::{ceiling, oracle_fill, slack, true_volume_arrays, truth_maps};
use cssc::camera::{Camera, Intrinsics};
use cssc::cloud::{pack_attr, PointCloud};
use cssc::render::splat::{splat_cloud, Footprint};
use cssc::render::ViewMaps;
use cssc::rng::Rng;
use cssc::volume::voxelize::Voxels;
use glam::Vec3;
use std::collections::HashSet;

/// Jittered samples (about `step` apart) of the square `centre + a u + b v`, |a|,|b| <= half.
fn square(
    rng: &mut Rng,
    centre: Vec3,
    u: Vec3,
    v: Vec3,
    half: f32,
    step: f32,
    label: u8,
) -> PointCloud {
    let mut c = PointCloud::with_capacity(0);
    let n = (2.0 * half / step) as i32;
    for i in 0..n {
        for j in 0..n {
            let a = -half + (i as f32 + rng.range(0.1, 0.9)) * step;
            let b = -half + (j as f32 + rng.range(0.1, 0.9)) * step;
            let p = centre + a * u + b * v;
            c.push(
                p.to_array(),
                [10 * label, (i % 250) as u8, (j % 250) as u8],
                label,
            );
        }
    }
    c
}

fn camera(eye: Vec3, target: Vec3, w: u32, h: u32, f: f32) -> Camera {
    Camera::look_at(
        eye,
        target,
        Vec3::Y,
        Intrinsics::centred(w, h, w as f32 * f),
    )
    .unwrap()
}

/// Depth of the ray through pixel `i`'s centre where it meets the plane `(p - q) . n = 0`.
fn plane_depth_at(cam: &Camera, i: usize, q: Vec3, n: Vec3) -> f32 {
    let (x, y) = (
        (i % cam.width as usize) as f32 + 0.5,
        (i / cam.width as usize) as f32 + 0.5,
    );
    let dir = Vec3::new((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
    let m = cam.camera_from_world();
    let (qc, nc) = (m.transform_point3(q), m.transform_vector3(n));
    qc.dot(nc) / dir.dot(nc)
}

#[test]
fn truth_maps_lie_on_the_surface_and_take_its_samples() {
    let ctx = common::ctx();
    let mut rng = Rng::new(3);
    // a plane tilted 55 degrees away from the camera, sampled about as densely as gt.ply is
    let n = Vec3::new(0.0, (55f32).to_radians().sin(), -(55f32).to_radians().cos()).normalize();
    let u = Vec3::X;
    let v = n.cross(u).normalize();
    let q = Vec3::new(0.0, 0.0, 3.0);
    let gt = square(&mut rng, q, u, v, 1.2, 0.012, 4);
    let cam = camera(Vec3::ZERO, q, 96, 72, 1.6);
    let dense = &splat_cloud(ctx, &gt, &[cam], &Footprint::default()).unwrap()[0];
    let tm = truth_maps(&gt, &cam, 6.0, dense).unwrap();
    let colors: HashSet<[u8; 3]> = gt.colors.iter().copied().collect();
    let (mut filled, mut worst, mut naive_worst) = (0, 0f32, 0f32);
    for i in 0..cam.pixels() {
        if tm.depth[i] == 0.0 {
            assert_eq!(
                dense.depth[i], 0.0,
                "pixel {i}: the splat covers it, the maps do not"
            );
            continue;
        }
        filled += 1;
        let z = plane_depth_at(&cam, i, q, n);
        worst = worst.max((tm.depth[i] - z).abs() / z);
        naive_worst = naive_worst.max((dense.depth[i] - z).abs() / z);
        assert_eq!(tm.label[i], 4);
        assert!(
            colors.contains(&tm.rgb[i]),
            "pixel {i}: a color no sample has"
        );
    }
    assert!(filled > cam.pixels() / 2, "{filled} pixels show the plane");
    // exact up to the samples' f32 positions and the fit's f64 arithmetic, where the splat's
    // own depth (a sample's depth spread over its footprint) is off by far more
    assert!(worst < 1e-3, "relative depth error {worst}");
    assert!(
        naive_worst > 10.0 * worst,
        "splat {naive_worst} vs fit {worst}"
    );
}

#[test]
fn the_oracle_fills_exactly_the_holes_the_truth_covers() {
    let truth = ViewMaps::from_packed(
        4,
        1,
        vec![0.0, 2.0, 3.0, 4.0],
        &[
            0,
            pack_attr([1, 2, 3], 5),
            pack_attr([4, 5, 6], 6),
            pack_attr([7, 8, 9], 7),
        ],
    );
    let depth = [0.0, 0.0, 1.5, 0.0];
    let attr = [9, 9, pack_attr([0, 0, 0], 2), 9];
    let f = oracle_fill(&depth, &attr, &truth).unwrap();
    let (d, a, mask, conf) = (f.depth, f.attr, f.mask, f.confidence);
    // pixel 0: a hole the truth does not cover; 1 and 3: holes it fills; 2: P's own point
    assert_eq!(mask, vec![0, 1, 0, 1]);
    assert_eq!(d, vec![0.0, 2.0, 1.5, 4.0]);
    assert_eq!(
        a,
        vec![
            9,
            pack_attr([1, 2, 3], 5),
            pack_attr([0, 0, 0], 2),
            pack_attr([7, 8, 9], 7)
        ]
    );
    assert_eq!(conf, vec![0.0, 1.0, 0.0, 1.0]);
    assert!(oracle_fill(&depth[..3], &attr, &truth).is_err());
}

#[test]
fn the_true_volume_is_opaque_where_the_truth_is() {
    let vox = Voxels {
        occupancy: vec![0.0, 1.0, 1.0],
        labels: vec![0.0, 3.0, 11.0],
    };
    let (v, s) = true_volume_arrays(&vox);
    let c = cssc::labels::CHANNELS;
    assert_eq!(v, vec![1.0, 0.0, 0.0]);
    for (voxel, class) in [(0, 0), (1, 3), (2, 11)] {
        let row = &s[voxel * c..(voxel + 1) * c];
        let best = (0..c).max_by(|&a, &b| row[a].total_cmp(&row[b])).unwrap();
        assert_eq!(best, class);
        assert_eq!(row.iter().filter(|&&x| x != 0.0).count(), 1);
    }
}

#[test]
fn the_ceiling_keeps_what_some_view_sees() {
    let ctx = common::ctx();
    let mut rng = Rng::new(5);
    // a wall 4 m ahead and a panel 2 m ahead that hides its middle from v0
    let wall = square(
        &mut rng,
        Vec3::new(0.0, 0.0, 4.0),
        Vec3::X,
        Vec3::Y,
        1.5,
        0.02,
        1,
    );
    let panel = square(
        &mut rng,
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::X,
        Vec3::Y,
        0.4,
        0.01,
        2,
    );
    let mut gt = wall.clone();
    gt.extend(&panel);
    let v0 = camera(Vec3::ZERO, Vec3::new(0.0, 0.0, 4.0), 128, 96, 0.8);
    let side = camera(
        Vec3::new(2.5, 0.0, 1.0),
        Vec3::new(0.0, 0.0, 4.0),
        128,
        96,
        0.8,
    );
    // the wall's shadow of the panel from v0: |x|, |y| < 0.8 at 4 m, less a margin of pixels
    let margin = 3.0 * 4.0 / v0.fx;
    let shadowed = |p: [f32; 3]| p[0].abs() < 0.8 - margin && p[1].abs() < 0.8 - margin;
    let lit = |p: [f32; 3]| p[0].abs() > 0.8 + margin || p[1].abs() > 0.8 + margin;
    let wall_in_frame = |p: [f32; 3]| {
        v0.frames(
            v0.camera_from_world().transform_point3(Vec3::from(p)),
            0.1,
            6.0,
        )
    };
    let seen_from_v0 = ceiling(ctx, &gt, &v0, &[], 6.0).unwrap();
    let kept: HashSet<[u32; 3]> = seen_from_v0
        .positions
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect();
    let has = |p: &[f32; 3]| kept.contains(&p.map(f32::to_bits));
    assert!(panel.positions.iter().all(has), "v0 sees the whole panel");
    for p in wall.positions.iter().filter(|p| wall_in_frame(**p)) {
        if shadowed(*p) {
            assert!(!has(p), "{p:?} is behind the panel");
        } else if lit(*p) {
            assert!(has(p), "{p:?} is in plain view");
        }
    }
    // the side view looks behind the panel: part of its shadow is seen now
    let both = ceiling(ctx, &gt, &v0, &[side], 6.0).unwrap();
    let behind = |c: &PointCloud| {
        c.positions
            .iter()
            .filter(|p| p[2] > 3.9 && shadowed(**p))
            .count()
    };
    assert_eq!(behind(&seen_from_v0), 0);
    assert!(
        behind(&both) > 100,
        "{} shadowed points seen from the side",
        behind(&both)
    );
    assert!(both.len() > seen_from_v0.len());
    assert!(slack(4.0) > 0.0);
}

#[test]
fn oracle_rows_end_to_end_fill_from_the_ground_truth() {
    // one room with ground truth about as dense as the benchmark's (400,000 samples)
    let data = common::fresh("oracle_rooms");
    let (ok, _, err) = common::cssc(&[
        "dataset",
        "--scenes",
        "1",
        "--seed",
        "4",
        "--view-size",
        "16",
        "--gt-points",
        "300000",
        "-o",
        common::s(&data),
    ]);
    assert!(ok, "{err}");
    let out = common::fresh("oracle_bench");
    let mut args = common::benchmark_args(&data, &out, "input,oracle-inpaint,ceiling").to_vec();
    args.extend(["--scenes", "1", "--config", "tiny", "--max-views", "4"]);
    let (ok, _, err) = common::cssc(&args);
    assert!(ok, "{err}");
    let scene = out.join("scenes").join("scene_0000");
    let gt = cssc::formats::ply::read(&data.join("scene_0000").join("gt.ply")).unwrap();
    let gt_bits: HashSet<[u32; 3]> = gt.positions.iter().map(|p| p.map(f32::to_bits)).collect();
    // the ceiling is ground truth, nothing else
    let c = cssc::formats::ply::read(&scene.join("ceiling").join("completed.ply")).unwrap();
    assert!(!c.is_empty());
    assert!(c
        .positions
        .iter()
        .all(|p| gt_bits.contains(&p.map(f32::to_bits))));
    // every point the oracle filled lies on the ground truth with its label
    let o = cssc::formats::ply::read(&scene.join("oracle-inpaint").join("completed.ply")).unwrap();
    let filled: Vec<usize> = (0..o.len()).filter(|&i| o.source[i] > 0).collect();
    assert!(filled.len() > 1000, "{} points filled", filled.len());
    let q: Vec<[f32; 3]> = filled.iter().map(|&i| o.positions[i]).collect();
    let tree = cssc::eval::knn_cpu::Tree::new(&gt.positions).unwrap();
    let nn = tree.nearest(&q).unwrap();
    // distances to the nearest sample, against those of the input's points (noise-free
    // back-projections of the rendered depth: exact surface points, as far from the samples
    // as the sampling leaves them)
    let p0 = cssc::formats::ply::read(&scene.join("input").join("completed.ply")).unwrap();
    let quantiles = |d2: &[f32]| {
        let mut d: Vec<f32> = d2.iter().map(|x| x.sqrt()).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        [d[d.len() / 2], d[d.len() * 9 / 10]]
    };
    let (mine, exact) = (
        quantiles(&nn.d2),
        quantiles(&tree.nearest(&p0.positions).unwrap().d2),
    );
    assert!(
        mine[0] <= 1.5 * exact[0] && mine[1] <= 1.5 * exact[1],
        "filled points {mine:?} m from the samples (median, 90%), exact surface points {exact:?}"
    );
    // labels: those of the nearest sample, as often as the input's exact labels have them
    let agree = |c: &cssc::cloud::PointCloud, idx: &[usize]| {
        let pts: Vec<[f32; 3]> = idx.iter().map(|&i| c.positions[i]).collect();
        let nn = tree.nearest(&pts).unwrap();
        let same = (0..idx.len())
            .filter(|&k| gt.labels[nn.index[k] as usize] == c.labels[idx[k]])
            .count();
        same as f64 / idx.len() as f64
    };
    let all_p0: Vec<usize> = (0..p0.len()).collect();
    let (mine, exact) = (agree(&o, &filled), agree(&p0, &all_p0));
    assert!(
        mine >= exact - 0.03,
        "filled points' labels agree with the nearest sample's at {mine:.3}, the input's at {exact:.3}"
    );
    let r = |row: &str| common::read_json(&scene.join(row).join("result.json"));
    let c02 = |row: &str| r(row)["metrics"]["completeness"]["0.02"].as_f64().unwrap();
    assert_eq!(r("ceiling")["views"], 20);
    // the oracle spends the budget; the benchmark records it
    assert_eq!(r("oracle-inpaint")["views"], 4);
    assert_eq!(
        common::read_json(&out.join("benchmark.json"))["max_views"],
        4
    );
    assert!(c02("ceiling") >= c02("oracle-inpaint"));
    assert!(c02("oracle-inpaint") > c02("input"));
}
