//! GPU splatting against its CPU reference on random and adversarial clouds, chunking and
//! banding invariance, and the batched 20-view hole area.

mod common;
use common::*;
use cssc::camera::{action_intrinsics, SceneFrame};
use cssc::cloud::PointCloud;
use cssc::render::region::{holes_in, Region};
use cssc::render::splat::{self, Footprint, GpuCloud};
use cssc::render::{coverage, splat_cpu};
use glam::Vec3;

fn footprints() -> Vec<Footprint> {
    vec![
        Footprint::Square(1),
        Footprint::Square(3),
        Footprint::Square(4),
        Footprint::default(),
    ]
}

#[test]
fn gpu_matches_cpu_on_random_clouds() {
    let mut rng = Rng::new(7);
    let cloud = random_cloud(&mut rng, 50_000);
    let cams = vec![
        origin_camera(),
        small_camera(Vec3::new(1.0, 0.5, -1.0), 160, 120),
        small_camera(Vec3::new(-2.0, -0.3, 0.0), 97, 61),
    ];
    for fp in footprints() {
        let gpu = splat::splat_cloud(ctx(), &cloud, &cams, &fp).unwrap();
        let cpu = splat_cpu::splat(&cloud, &cams, &fp);
        for (k, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
            let a = agreement(g, c);
            // Exact up to float rounding of the projection at pixel borders.
            assert!(a >= 0.999, "{fp:?} camera {k}: agreement {a}");
            assert!(
                g.hole_count() < g.depth.len() as u64,
                "camera {k} got no points"
            );
        }
    }
}

#[test]
fn adversarial_points() {
    let cam = origin_camera();
    let mut c = PointCloud::with_capacity(64);
    let (f, cx, cy) = (cam.fx, cam.cx, cam.cy);
    // Exactly on pixel borders u = 100, v = 50 (x = (u - cx) z / f with z = 2 a power of two).
    for (u, v) in [
        (100.0f32, 50.0f32),
        (101.0, 50.0),
        (320.0, 240.0),
        (0.0, 0.0),
        (639.0, 479.0),
    ] {
        let z = 2.0;
        c.push([(u - cx) * z / f, (v - cy) * z / f, z], [1, 2, 3], 1);
    }
    // Equal depths on one pixel: the lower index must win.
    c.push([0.0, 0.0, 3.0], [10, 10, 10], 2);
    c.push([0.0, 0.0, 3.0], [20, 20, 20], 3);
    // Behind and on the camera plane.
    c.push([0.0, 0.0, -1.0], [30, 30, 30], 4);
    c.push([0.0, 0.0, 0.0], [30, 30, 30], 4);
    // Non-finite coordinates.
    for p in [
        [f32::NAN, 0.0, 1.0],
        [0.0, f32::INFINITY, 1.0],
        [0.0, 0.0, f32::NEG_INFINITY],
        [0.0, 0.0, f32::NAN],
    ] {
        c.push(p, [40, 40, 40], 5);
    }
    // Far outside the image and huge.
    c.push([1e30, 1e30, 1.0], [50, 50, 50], 6);
    c.push([-1e6, 0.0, 1e-30], [50, 50, 50], 6);
    for fp in footprints() {
        let gpu = splat::splat_cloud(ctx(), &c, &[cam], &fp)
            .unwrap()
            .remove(0);
        let cpu = splat_cpu::splat(&c, &[cam], &fp).remove(0);
        // Border points may round to either neighbour; everything else is exact.
        let a = agreement(&gpu, &cpu);
        assert!(a > 0.9999, "{fp:?}: agreement {a}");
        let centre = 240 * 640 + 320;
        let (gc, cc) = (gpu.rgb[centre], cpu.rgb[centre]);
        assert_eq!(gc, cc);
        if fp == Footprint::Square(1) {
            // (320,240) holds the z=2 border point, which is nearer than the z=3 tie pair.
            assert_eq!(gpu.depth[centre], 2.0);
            assert_eq!(
                gpu.hole_count(),
                640 * 480 - 5,
                "only the five border points land"
            );
        }
    }
    // The tie pair alone: lower index wins.
    let mut t = PointCloud::with_capacity(2);
    t.push([0.0, 0.0, 3.0], [10, 10, 10], 2);
    t.push([0.0, 0.0, 3.0], [20, 20, 20], 3);
    let g = splat::splat_cloud(ctx(), &t, &[cam], &Footprint::Square(1))
        .unwrap()
        .remove(0);
    assert_eq!(g.label[240 * 640 + 320], 2);
    t.positions.swap(0, 1);
    t.colors.swap(0, 1);
    t.labels.swap(0, 1);
    let g = splat::splat_cloud(ctx(), &t, &[cam], &Footprint::Square(1))
        .unwrap()
        .remove(0);
    assert_eq!(g.label[240 * 640 + 320], 3);
}

#[test]
fn empty_cloud_is_all_holes() {
    let cams = vec![
        origin_camera(),
        small_camera(Vec3::new(0.0, 0.0, -1.0), 31, 17),
    ];
    for fp in footprints() {
        let g = GpuCloud::upload(ctx(), &PointCloud::default()).unwrap();
        let r = splat::splat(ctx(), &g, &cams, &fp).unwrap();
        assert_eq!(r.hole_counts(ctx()).unwrap(), vec![640 * 480, 31 * 17]);
        let maps = r.read_maps(ctx()).unwrap();
        assert!(maps.iter().all(|m| m.hole_count() == m.depth.len() as u64));
    }
}

#[test]
fn chunked_and_banded_splats_are_identical() {
    let mut rng = Rng::new(99);
    let cloud = random_cloud(&mut rng, 20_000);
    let cams = vec![
        origin_camera(),
        small_camera(Vec3::new(1.0, 0.5, -1.0), 160, 120),
    ];
    for fp in [Footprint::Square(1), Footprint::default()] {
        let whole = GpuCloud::upload(ctx(), &cloud).unwrap();
        let reference = splat::splat(ctx(), &whole, &cams, &fp).unwrap();
        let ref_maps = reference.read_maps(ctx()).unwrap();
        // 7 chunks of points, z-buffers of at most 50,000 pixels (640x480 needs 7 bands).
        let chunked = GpuCloud::upload_packed(ctx(), &cloud.packed(), 3008).unwrap();
        assert_eq!(chunked.num_chunks(), 7);
        let r = splat::splat_with_limit(ctx(), &chunked, &cams, &fp, 50_000).unwrap();
        assert_eq!(r.read_maps(ctx()).unwrap(), ref_maps, "{fp:?}");
        assert_eq!(
            r.hole_counts(ctx()).unwrap(),
            reference.hole_counts(ctx()).unwrap()
        );
    }
}

#[test]
fn batched_action_views_report_hole_area() {
    let mut rng = Rng::new(5);
    let mut cloud = random_cloud(&mut rng, 30_000);
    for p in &mut cloud.positions {
        p[2] -= 2.5; // centre the cloud on the origin
    }
    let frame = SceneFrame::new(Vec3::ZERO, Vec3::new(0.0, 0.3, 2.5));
    let cams = frame.action_cameras(action_intrinsics(224));
    let g = GpuCloud::upload(ctx(), &cloud).unwrap();
    let r = splat::splat(ctx(), &g, &cams, &Footprint::default()).unwrap();
    let counts = r.hole_counts(ctx()).unwrap();
    let maps = r.read_maps(ctx()).unwrap();
    let cpu = splat_cpu::splat(&cloud, &cams, &Footprint::default());
    assert_eq!(counts.len(), 20);
    for k in 0..20 {
        assert_eq!(counts[k], maps[k].hole_count(), "view {k}");
        assert!(agreement(&maps[k], &cpu[k]) > 0.999, "view {k}");
    }
    assert_eq!(r.hole_area(ctx()).unwrap(), counts.iter().sum::<u64>());
}

#[test]
fn hole_counts_alone_equal_the_splats() {
    let mut rng = Rng::new(31);
    let mut cloud = random_cloud(&mut rng, 20_000);
    // Points the footprints must skip: non-finite, behind the camera, far off to the side.
    for p in [
        [f32::NAN, 0.0, 2.0],
        [0.0, f32::INFINITY, 2.0],
        [0.0, 0.0, -1.0],
        [1e6, 0.0, 1.0],
    ] {
        cloud.push(p, [9, 9, 9], 2);
    }
    let cams = vec![
        origin_camera(),
        small_camera(Vec3::new(1.0, 0.5, -1.0), 160, 120),
        small_camera(Vec3::new(-2.0, -0.3, 0.0), 97, 61),
    ];
    let whole = GpuCloud::upload(ctx(), &cloud).unwrap();
    let chunked = GpuCloud::upload_packed(ctx(), &cloud.packed(), 3008).unwrap();
    let empty = GpuCloud::upload(ctx(), &PointCloud::default()).unwrap();
    for fp in footprints() {
        let reference = splat::splat(ctx(), &whole, &cams, &fp)
            .unwrap()
            .hole_counts(ctx())
            .unwrap();
        let partly = |(&h, c): (&u64, &cssc::camera::Camera)| h > 0 && h < c.pixels() as u64;
        assert!(
            reference.iter().zip(&cams).any(partly),
            "{fp:?}: {reference:?}"
        );
        let cpu: Vec<u64> = splat_cpu::splat(&cloud, &cams, &fp)
            .iter()
            .map(|m| m.hole_count())
            .collect();
        let counts = coverage::hole_counts(ctx(), &whole, &cams, &fp).unwrap();
        assert_eq!(counts, reference, "{fp:?}");
        for (k, (&g, &c)) in counts.iter().zip(&cpu).enumerate() {
            // Exact up to float rounding of the projection at pixel borders.
            let px = cams[k].pixels() as f64;
            assert!(
                (g as f64 - c as f64).abs() <= 1e-3 * px,
                "{fp:?} camera {k}: {g} vs {c}"
            );
        }
        // Chunks of points and bands of rows (640x480 in 7 bands) give the same counts.
        let banded = coverage::hole_counts_with_limit(ctx(), &chunked, &cams, &fp, 50_000).unwrap();
        assert_eq!(banded, reference, "{fp:?} chunked and banded");
        let none = coverage::hole_counts(ctx(), &empty, &cams, &fp).unwrap();
        assert_eq!(
            none,
            cams.iter().map(|c| c.pixels() as u64).collect::<Vec<_>>()
        );
    }
}

/// The coverage of a growing cloud (`Area(P_i)` after each step's merge) equals covering the
/// whole cloud at once after every append: appends that land in the cells of earlier points
/// (their density counts and radii change), appends of nothing, appends that move the density
/// table to another size, chunks filled and begun, and bands of rows.
#[test]
fn coverage_of_a_growing_cloud_equals_covering_it_whole() {
    let mut rng = Rng::new(47);
    let mut cloud = random_cloud(&mut rng, 14_000);
    cloud.push([f32::NAN, 0.0, 2.0], [9, 9, 9], 2);
    let cams = vec![
        origin_camera(),
        small_camera(Vec3::new(1.0, 0.5, -1.0), 160, 120),
        small_camera(Vec3::new(-2.0, -0.3, 0.0), 97, 61),
    ];
    let packed = cloud.packed();
    // Density tables of 8192, 16384, 16384 (nothing appended), then 32768 entries three times;
    // 3500 points start as two chunks, the appends go into the second.
    let sizes = [3500, 5000, 5000, 9000, 12000, packed.len()];
    // recoverable holes: a fixed pattern of pixels per camera
    let masks: Vec<Vec<bool>> = cams
        .iter()
        .map(|c| (0..c.pixels()).map(|i| (i / 7) % 3 != 0).collect())
        .collect();
    for fp in footprints() {
        let mut grown = GpuCloud::upload_packed(ctx(), &packed[..sizes[0]], 3008).unwrap();
        let mut cov = coverage::Coverage::with_limit(ctx(), &cams, &fp, 50_000)
            .unwrap()
            .with_recoverable(ctx(), Some(&masks))
            .unwrap();
        let mut prev: Option<(usize, cssc::render::region::Holes)> = None;
        for &n in &sizes {
            if n > grown.len() {
                let new = ctx().upload(&packed[grown.len()..n]);
                grown.append(ctx(), &new, n - grown.len()).unwrap();
            }
            let counts = cov.update(ctx(), &grown).unwrap();
            assert_eq!(cov.points(), n);
            let whole = GpuCloud::upload(ctx(), &PointCloud::from_packed(&packed[..n])).unwrap();
            let reference = splat::splat_in(ctx(), &whole, &cams, &fp, Some(&masks))
                .unwrap()
                .holes(ctx())
                .unwrap();
            assert_eq!(counts, reference, "{fp:?} at {n} points");
            assert!(
                counts.recoverable[1] < counts.all[1],
                "{fp:?} at {n} points: {counts:?}"
            );
            if let Some((pn, p)) = &prev {
                // Appended points change the counts; nothing appended changes nothing.
                assert_eq!(p == &counts, n == *pn, "{fp:?} at {n} points");
            }
            prev = Some((n, counts));
        }
        assert_eq!(grown.num_chunks(), 2);
        let small = GpuCloud::upload_packed(ctx(), &packed[..10], 3008).unwrap();
        let err = cov.update(ctx(), &small).unwrap_err().to_string();
        assert!(err.contains("growing cloud"), "{err}");
    }
}

#[test]
fn recoverable_holes_are_counted_where_the_mask_says() {
    // a sparse cloud about the origin seen from v0; each action view's "Vc" a surface 2.5 m
    // deep at every pixel, so its recoverable pixels are those whose surface point lies in v0's
    // frustum: part of every view looks past it
    let mut rng = Rng::new(9);
    let mut cloud = random_cloud(&mut rng, 3000);
    for p in &mut cloud.positions {
        p[2] -= 2.5;
    }
    let v0 = Vec3::new(0.0, 0.3, 2.5);
    let input = cssc::camera::Camera::look_at(
        v0,
        Vec3::ZERO,
        Vec3::Y,
        cssc::camera::Intrinsics::default_input(),
    )
    .unwrap();
    let region = Region::frustum(&input, 0.1, 6.0);
    let cams = SceneFrame::new(Vec3::ZERO, v0).action_cameras(action_intrinsics(96));
    let masks: Vec<Vec<bool>> = cams
        .iter()
        .map(|c| {
            let n = c.pixels();
            let seg: Vec<f32> = (0..n).flat_map(|_| [0.0, 1.0]).collect();
            region.surface_mask(c, &vec![2.5; n], &seg, 2, 6.0, 0.5)
        })
        .collect();
    for (k, m) in masks.iter().enumerate() {
        let inside = m.iter().filter(|&&x| x).count();
        assert!(
            inside > 0 && inside < m.len(),
            "view {k}: {inside} of {}",
            m.len()
        );
    }
    let g = GpuCloud::upload(ctx(), &cloud).unwrap();
    for fp in footprints() {
        let sp = splat::splat_in(ctx(), &g, &cams, &fp, Some(&masks)).unwrap();
        let holes = sp.holes(ctx()).unwrap();
        let maps = sp.read_maps(ctx()).unwrap();
        for k in 0..cams.len() {
            assert_eq!(holes.all[k], maps[k].hole_count(), "view {k}");
            let cpu = holes_in(&masks[k], &maps[k]);
            assert_eq!(holes.recoverable[k], cpu, "{fp:?} view {k}");
            assert!(cpu > 0 && cpu < holes.all[k], "{fp:?} view {k}: {holes:?}");
        }
        // the counts alone (the coverage), in bands of a few rows, give the same
        let cov = coverage::Coverage::with_limit(ctx(), &cams, &fp, 5000)
            .unwrap()
            .with_recoverable(ctx(), Some(&masks))
            .unwrap()
            .update(ctx(), &g)
            .unwrap();
        assert_eq!(cov, holes, "{fp:?}");
        // without masks every hole counts
        let plain = splat::splat(ctx(), &g, &cams, &fp)
            .unwrap()
            .holes(ctx())
            .unwrap();
        assert_eq!(plain.recoverable, plain.all);
        assert_eq!(plain.all, holes.all);
    }
    // a mask of the wrong size is refused
    let short = vec![vec![true; 10]; cams.len()];
    let err = splat::splat_in(ctx(), &g, &cams, &Footprint::default(), Some(&short))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("mask of 10 pixels"), "{err}");
}
