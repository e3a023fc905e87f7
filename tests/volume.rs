//! Voxelization, SSCNet's ground-truth downsampling and TSDF encoding: GPU against CPU
//! references and hand-computed cases.

mod common;
use common::*;
use cssc::camera::{Camera, Intrinsics};
use cssc::cloud::PointCloud;
use cssc::formats::png::DepthImage;
use cssc::volume::{tsdf, tsdf_cpu, voxelize, voxelize_cpu, Grid};
use glam::Mat4;

#[test]
fn voxelize_matches_cpu_in_one_pass_and_in_slabs() {
    let mut rng = Rng::new(5);
    let mut cloud = PointCloud::with_capacity(60_000);
    for _ in 0..60_000 {
        let p = [
            rng.range(-0.2, 2.2),
            rng.range(-0.2, 1.2),
            rng.range(-0.2, 2.2),
        ];
        cloud.push(p, [0; 3], rng.below(12) as u8);
    }
    let grid = Grid {
        origin: [0.0, 0.0, 0.0],
        voxel_size: 0.05,
        dims: [40, 20, 40],
    };
    let cpu = voxelize_cpu::voxelize(&cloud, &grid);
    let one = voxelize::voxelize(ctx(), &cloud, &grid).unwrap();
    let slabs = voxelize::voxelize_in_slabs(ctx(), &cloud, &grid, 7).unwrap();
    assert_eq!(one, cpu);
    assert_eq!(slabs, cpu);
    let occ = cpu.occupancy.iter().filter(|&&o| o == 1.0).count();
    assert!(occ > grid.voxels() / 2 && occ < grid.voxels());
    // A voxel with two chair points and one sofa point is a chair; unknown alone stays 0.
    let mut c = PointCloud::with_capacity(4);
    c.push([0.01, 0.01, 0.01], [0; 3], 5);
    c.push([0.02, 0.01, 0.01], [0; 3], 7);
    c.push([0.03, 0.01, 0.01], [0; 3], 5);
    c.push([0.11, 0.01, 0.01], [0; 3], 0);
    let v = voxelize::voxelize(ctx(), &c, &grid).unwrap();
    assert_eq!((v.labels[0], v.occupancy[0]), (5.0, 1.0));
    let k = grid.index(2, 0, 0);
    assert_eq!((v.labels[k], v.occupancy[k]), (0.0, 1.0));
}

#[test]
fn downsample_follows_sscnet_rule() {
    let grid = Grid {
        origin: [0.0; 3],
        voxel_size: 0.02,
        dims: [8, 4, 4],
    };
    let mut labels = vec![0.0f32; grid.voxels()];
    // Block 0 (x 0..4): 2 chair voxels of 64 -> 96.9% empty -> empty.
    labels[grid.index(0, 0, 0)] = 5.0;
    labels[grid.index(1, 2, 3)] = 5.0;
    // Block 1 (x 4..8): 3 chair + 1 sofa -> 93.75% empty -> chair.
    for (x, y, z, l) in [
        (4, 0, 0, 5.0),
        (5, 1, 1, 5.0),
        (6, 2, 2, 5.0),
        (7, 3, 3, 7.0),
    ] {
        labels[grid.index(x, y, z)] = l;
    }
    let gpu = voxelize::downsample_labels(ctx(), &labels, &grid, 4).unwrap();
    assert_eq!(gpu, vec![0.0, 5.0]);
    assert_eq!(
        voxelize_cpu::downsample_labels(&labels, &grid, 4).unwrap(),
        gpu
    );
    assert!(voxelize::downsample_labels(ctx(), &labels, &grid, 3).is_err());
}

fn wall_case() -> (DepthImage, Camera, Grid) {
    // Camera at the origin looking down +z (identity pose), an 8x8 image, a wall at z = 0.45.
    let intr = Intrinsics {
        width: 8,
        height: 8,
        fx: 8.0,
        fy: 8.0,
        cx: 4.0,
        cy: 4.0,
    };
    let cam = intr.with_pose(Mat4::IDENTITY);
    let mut depth = DepthImage {
        width: 8,
        height: 8,
        data: vec![0.45; 64],
    };
    depth.data[8 + 6] = 0.0; // missing depth at pixel (6, 1)
    let grid = Grid {
        origin: [-0.3, -0.2, 0.1],
        voxel_size: 0.1,
        dims: [6, 4, 6],
    };
    (depth, cam, grid)
}

#[test]
fn tsdf_hand_computed_wall() {
    let (depth, cam, grid) = wall_case();
    let gpu = tsdf::encode(ctx(), &depth, &cam, &grid, 2).unwrap();
    let cpu = tsdf_cpu::encode(&depth, &cam, &grid, 2).unwrap();
    for (i, (a, b)) in gpu.iter().zip(&cpu).enumerate() {
        assert!((a - b).abs() < 1e-6, "voxel {i}: gpu {a} cpu {b}");
    }
    // Along the centre column (x 3, y 2): free space far (0.001), free near (0.5), on the
    // surface (1), behind near (-0.5), behind far (-0.001).
    let col: Vec<f32> = (0..6).map(|z| gpu[grid.index(3, 2, z)]).collect();
    let want = [0.001, 0.001, 0.5, 1.0, -0.5, -0.001];
    for (z, (a, b)) in col.iter().zip(want).enumerate() {
        assert!((a - b).abs() < 1e-5, "z {z}: {a} vs {b} (column {col:?})");
    }
    // Outside the view: SSCNet's 1 -> flipped 0.001.
    assert!((gpu[grid.index(0, 0, 0)] - 0.001).abs() < 1e-6);
    // Voxel (4, 0, 4), centre (0.15, -0.15, 0.55), projects to u = 6.18, v = 1.82: the
    // missing pixel (6, 1): SSCNet's -1 -> flipped -0.001.
    assert!(
        (gpu[grid.index(4, 0, 4)] + 0.001).abs() < 1e-6,
        "{}",
        gpu[grid.index(4, 0, 4)]
    );
}

#[test]
fn tsdf_missing_depth_and_grid_placement() {
    let (mut depth, cam, grid) = wall_case();
    depth.data = vec![0.0; 64];
    let gpu = tsdf::encode(ctx(), &depth, &cam, &grid, 2).unwrap();
    // Every voxel in view sees missing depth: -0.001; outside the view 0.001.
    assert!(gpu.iter().all(|&v| (v.abs() - 0.001).abs() < 1e-7));
    assert!(gpu.iter().any(|&v| v < 0.0) && gpu.iter().any(|&v| v > 0.0));
    // SSCNet placement: 240x144x240 at 2 cm centred 2.4 m ahead, floor at the bottom.
    let eye = Camera::look_at(
        glam::Vec3::new(1.0, 1.5, 3.0),
        glam::Vec3::new(1.0, 1.0, 0.0),
        glam::Vec3::Y,
        Intrinsics::default_input(),
    )
    .unwrap();
    let g = tsdf::sscnet_grid(&eye, 0.0, [240, 144, 240], 0.02);
    assert!((g.origin[0] - (1.0 - 2.4)).abs() < 1e-5);
    assert!((g.origin[2] - (3.0 - 4.8)).abs() < 1e-5);
    assert!((g.origin[1] + 0.01).abs() < 1e-6);
}

#[test]
fn fused_volume_keeps_the_observed_geometry_and_takes_the_nets_classes() {
    use cssc::complete::config::Config;
    use cssc::complete::fuse::fuse;
    use cssc::complete::stages::{volume_grid, ObservedVolume, VolumeCompleter, CHANNELS};
    use cssc::render::backproject::{backproject, RgbdInput};
    let (cam, m) = cssc::scene::analytic::demo_view(6.0);
    let (depth, rgb, label) = (m.depth_image(), m.rgb_image(), m.label_image());
    let p0 = backproject(
        ctx(),
        &RgbdInput {
            depth: &depth,
            rgb: Some(&rgb),
            label: Some(&label),
            mask: None,
        },
        &cam,
    )
    .unwrap();
    let fine = volume_grid(&Config::tiny(), &p0, &cam).unwrap();
    // a coarse box over the fine grid's lower half in x
    let coarse = Grid {
        origin: fine.origin,
        voxel_size: fine.voxel_size * 4.0,
        dims: [fine.dims[0] / 8, fine.dims[1] / 4 + 1, fine.dims[2] / 4 + 1],
    };
    let obs = ObservedVolume::default()
        .complete(ctx(), &p0, &depth, &cam, &fine)
        .unwrap();
    let (v0, _) = obs.read(ctx()).unwrap();
    let l0 = obs.labels(ctx()).unwrap();
    let present: Vec<u8> = (1..CHANNELS as u8).filter(|c| l0.contains(c)).collect();
    let absent = (1..CHANNELS as u8).find(|c| !l0.contains(c)).unwrap();
    assert!(present.len() >= 2, "{present:?}");
    // the net calls its whole box a class the observed volume has (the rarer one)
    let class = *present.last().unwrap();
    let nc = coarse.voxels();
    let planes = |c: u8| {
        let mut z = vec![0.0f32; CHANNELS * nc];
        z[c as usize * nc..(c as usize + 1) * nc]
            .iter_mut()
            .for_each(|v| *v = 5.0);
        z
    };
    let logits = planes(class);
    let fused = fuse(ctx(), &coarse, &logits, &fine, &p0, &depth, &cam).unwrap();
    let (v1, _) = fused.read(ctx()).unwrap();
    let l1 = fused.labels(ctx()).unwrap();
    assert_eq!(v0, v1, "the geometry (V) is the observed volume's");
    let (mut relabelled, mut kept) = (0, 0);
    for x in 0..fine.dims[0] {
        for y in 0..fine.dims[1] {
            for z in 0..fine.dims[2] {
                let i = fine.index(x, y, z);
                if l0[i] == 0 {
                    assert_eq!(l1[i], 0, "a transparent voxel stays empty");
                } else if x < coarse.dims[0] * 4 {
                    assert_eq!(l1[i], class, "inside the net's box: its class");
                    relabelled += 1;
                } else {
                    assert_eq!(l1[i], l0[i], "outside the net's box: its own label");
                    kept += 1;
                }
            }
        }
    }
    assert!(relabelled > 100 && kept > 100, "{relabelled} {kept}");
    // a class the input has nowhere, or empty everywhere: the observed volume's labels
    for c in [absent, 0] {
        let same = fuse(ctx(), &coarse, &planes(c), &fine, &p0, &depth, &cam).unwrap();
        assert_eq!(same.labels(ctx()).unwrap(), l0, "class {c}");
    }
}

#[test]
fn observed_volume_matches_its_cpu_reference_with_stray_wall_labels() {
    use cssc::complete::config::Config;
    use cssc::complete::stages::{volume_grid, ObservedVolume, CHANNELS};
    use cssc::complete::stages_cpu;
    use cssc::render::backproject::{backproject, RgbdInput};
    let (cam, m) = cssc::scene::analytic::demo_view(6.0);
    let (depth, rgb, mut label) = (m.depth_image(), m.rgb_image(), m.label_image());
    // what a segmentation net does: scattered pixels of the furniture called wall (3)
    let (w, h) = (label.width as usize, label.height as usize);
    let mut stray = 0;
    for y in (h / 2..h).step_by(13) {
        for x in (0..w).step_by(17) {
            let l = &mut label.data[y * w + x];
            if *l > 3 {
                *l = 3;
                stray += 1;
            }
        }
    }
    assert!(stray > 20, "{stray}");
    let input = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: Some(&label),
        mask: None,
    };
    let p0 = backproject(ctx(), &input, &cam).unwrap();
    let grid = volume_grid(&Config::tiny(), &p0, &cam).unwrap();
    let vox = voxelize::voxelize(ctx(), &p0, &grid).unwrap();
    let obs = ObservedVolume::default();
    let p = obs.params(&grid, false);
    assert_eq!(p.wall_run, 3, "15 cm of 5 cm voxels");
    let gpu = obs
        .complete_voxels(ctx(), &vox, &depth, &cam, &grid, None)
        .unwrap();
    let (v, s) = gpu.read(ctx()).unwrap();
    let t: Vec<f32> = ctx()
        .read(
            &tsdf::encode_gpu(ctx(), &depth, &cam, &grid, 1).unwrap(),
            grid.voxels(),
        )
        .unwrap();
    let (cv, cs) = stages_cpu::complete_columns(&p, &vox.occupancy, &vox.labels, &t, &[0]);
    assert_eq!(v.len(), cv.len());
    let worst = v
        .iter()
        .zip(&cv)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-3, "V differs by {worst}");
    // the packed volume reads back softmax(logits), in 16 bits
    let soft: Vec<f32> = cs
        .chunks_exact(CHANNELS)
        .flat_map(|l| {
            let z: f32 = l.iter().map(|x| x.exp()).sum();
            l.iter().map(move |x| x.exp() / z)
        })
        .collect();
    let worst = s
        .iter()
        .zip(&soft)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-4, "the class probabilities differ by {worst}");
    // the reference with the old rule (one wall voxel continues a column) puts more wall below
    let walls = |s: &[f32], v: &[f32]| {
        (0..v.len())
            .filter(|&i| v[i] < 0.5 && s[i * CHANNELS + 3] > 0.0)
            .count()
    };
    let mut one = p;
    one.wall_run = 1;
    let (ov, os) = stages_cpu::complete_columns(&one, &vox.occupancy, &vox.labels, &t, &[0]);
    assert!(
        walls(&os, &ov) > walls(&cs, &cv),
        "{} {}",
        walls(&os, &ov),
        walls(&cs, &cv)
    );
}

#[test]
fn a_wall_continues_down_a_column_only_below_enough_observed_wall() {
    use cssc::complete::stages::{ObservedVolume, CHANNELS};
    use cssc::complete::stages_cpu;
    // one column of 10 voxels: observed wall at the top `n` voxels, unobserved below
    let grid = Grid {
        origin: [0.0; 3],
        voxel_size: 0.05,
        dims: [1, 10, 1],
    };
    let p = ObservedVolume::default().params(&grid, false);
    for (n, continued) in [(1, false), (2, false), (3, true), (5, true)] {
        let mut occ = vec![0.0f32; 10];
        let mut lab = vec![0.0f32; 10];
        for y in 10 - n..10 {
            occ[y] = 1.0;
            lab[y] = 3.0;
        }
        let t = vec![-1.0f32; 10];
        let (v, s) = stages_cpu::complete_columns(&p, &occ, &lab, &t, &[0]);
        let class = |y: usize| (0..CHANNELS).find(|&k| s[y * CHANNELS + k] > 0.0).unwrap();
        assert_eq!(class(0), 2, "the lowest layer is floor");
        for (y, &vy) in v.iter().enumerate().take(10 - n).skip(1) {
            assert_eq!(vy < 0.5, continued, "n {n} y {y}");
            assert_eq!(class(y), if continued { 3 } else { 0 }, "n {n} y {y}");
        }
    }
}
