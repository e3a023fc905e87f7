//! Back-projection on the GPU against its CPU reference, masks, and the round trip
//! back-project -> splat at the same camera reproducing the depth image.

mod common;
use common::*;
use cssc::formats::png::{DepthImage, LabelImage, RgbImage};
use cssc::render::backproject::{backproject, RgbdInput};
use cssc::render::backproject_cpu;
use cssc::render::splat::{splat_cloud, Footprint};
use cssc::scene::analytic::{demo_cloud, demo_input_camera, demo_view};

#[test]
fn gpu_matches_cpu_and_round_trips() {
    let (cam, gt) = demo_view(10.0);
    let mut depth = gt.depth_image();
    // Missing and invalid depths are skipped.
    let mut rng = Rng::new(3);
    for _ in 0..5000 {
        let i = rng.below(depth.data.len() as u64) as usize;
        depth.data[i] = [0.0, f32::NAN, -1.0, f32::INFINITY][rng.below(4) as usize];
    }
    let rgb = gt.rgb_image();
    let label = gt.label_image();
    let inp = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: Some(&label),
        mask: None,
    };
    let g = backproject(ctx(), &inp, &cam).unwrap();
    let c = backproject_cpu::backproject(&inp, &cam).unwrap();
    assert_eq!(g.len(), c.len());
    let valid = depth
        .data
        .iter()
        .filter(|d| d.is_finite() && **d > 0.0)
        .count();
    assert_eq!(g.len(), valid);
    assert_eq!(g.colors, c.colors);
    assert_eq!(g.labels, c.labels);
    for (a, b) in g.positions.iter().zip(&c.positions) {
        for k in 0..3 {
            assert!(
                (a[k] - b[k]).abs() <= 1e-5 * (1.0 + b[k].abs()),
                "{a:?} vs {b:?}"
            );
        }
    }
    // Round trip: every valid pixel comes back with its depth, color and label.
    let maps = splat_cloud(ctx(), &g, &[cam], &Footprint::Square(1))
        .unwrap()
        .remove(0);
    let mut same = 0;
    for i in 0..depth.data.len() {
        let d = depth.data[i];
        if d.is_finite() && d > 0.0 {
            if (maps.depth[i] - d).abs() < 1e-3
                && maps.rgb[i] == rgb.data[i]
                && maps.label[i] == label.data[i]
            {
                same += 1;
            }
        } else {
            assert!(maps.is_hole(i), "pixel {i} had no depth but got a point");
        }
    }
    assert!(
        same as f64 >= 0.999 * valid as f64,
        "{same} of {valid} pixels round-trip"
    );
}

#[test]
fn mask_selects_pixels_in_order() {
    let cam = small_camera(glam::Vec3::new(0.0, 0.0, -1.0), 40, 30);
    let n = cam.pixels();
    let depth = DepthImage {
        width: 40,
        height: 30,
        data: (0..n).map(|i| 1.0 + i as f32 * 1e-3).collect(),
    };
    let rgb = RgbImage {
        width: 40,
        height: 30,
        data: (0..n).map(|i| [i as u8, 0, 0]).collect(),
    };
    let label = LabelImage {
        width: 40,
        height: 30,
        data: (0..n).map(|i| (i % 12) as u8).collect(),
    };
    let mask: Vec<u8> = (0..n).map(|i| (i % 7 == 0) as u8).collect();
    let inp = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: Some(&label),
        mask: Some(&mask),
    };
    let g = backproject(ctx(), &inp, &cam).unwrap();
    assert_eq!(g.len(), n.div_ceil(7));
    let want: Vec<u8> = (0..n)
        .filter(|i| i % 7 == 0)
        .map(|i| (i % 12) as u8)
        .collect();
    assert_eq!(g.labels, want);
    assert_eq!(
        backproject_cpu::backproject(&inp, &cam).unwrap().labels,
        want
    );
}

#[test]
fn mismatched_sizes_are_refused() {
    let cam = demo_input_camera();
    let depth = DepthImage {
        width: 640,
        height: 480,
        data: vec![1.0; 640 * 480],
    };
    let rgb = RgbImage {
        width: 320,
        height: 240,
        data: vec![[0; 3]; 320 * 240],
    };
    let inp = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: None,
        mask: None,
    };
    let e = format!("{:#}", backproject(ctx(), &inp, &cam).unwrap_err());
    assert!(e.contains("RGB image is 320x240"), "{e}");
}

#[test]
fn splat_maps_chain_into_backprojection_on_the_gpu() {
    use cssc::render::backproject::backproject_buffers;
    use cssc::render::splat::{splat, GpuCloud};
    let (cam, p0) = demo_cloud(10.0);
    let other = small_camera(glam::Vec3::new(0.5, 1.4, 2.5), 160, 120);
    let other = cssc::camera::Camera::look_at(
        other.position(),
        glam::Vec3::new(0.0, 0.8, -1.0),
        glam::Vec3::Y,
        other.intrinsics(),
    )
    .unwrap();
    let g = GpuCloud::upload(ctx(), &p0).unwrap();
    let r = splat(ctx(), &g, &[cam, other], &Footprint::default()).unwrap();
    let maps = r.read_maps(ctx()).unwrap();
    let (depth, attr, offset) = r.buffers(1).unwrap();
    assert_eq!(offset % 1024, 0);
    // Copy camera 1's slice into its own buffers, as the scheduler will, and back-project it.
    let n = other.pixels() as u64;
    let (db, ab) = (ctx().scratch(n * 4), ctx().scratch(n * 4));
    ctx().copy(depth, offset * 4, &db, 0, n * 4);
    ctx().copy(attr, offset * 4, &ab, 0, n * 4);
    let (pts, count) = backproject_buffers(ctx(), &db, &ab, None, &other).unwrap();
    let via_gpu =
        cssc::cloud::PointCloud::from_packed(&ctx().read::<[u32; 4]>(&pts, count).unwrap());
    let m = &maps[1];
    let want = backproject_cpu::backproject(
        &RgbdInput {
            depth: &m.depth_image(),
            rgb: Some(&m.rgb_image()),
            label: Some(&m.label_image()),
            mask: None,
        },
        &other,
    )
    .unwrap();
    assert!(count > 1000);
    assert_eq!(via_gpu.len(), want.len());
    assert_eq!(via_gpu.labels, want.labels);
    // Growing a resident cloud: the new points appended to an empty one, GPU copies only.
    let mut grown = GpuCloud::upload_packed(ctx(), &[], GpuCloud::chunk_capacity(ctx())).unwrap();
    grown.append(ctx(), &pts, count).unwrap();
    assert_eq!(grown.len(), count);
}
