//! Bench rows of the pipeline's kernels (splat, back-projection, nearest neighbours,
//! voxelization, projection) on inputs from the analytic room, so rows are reproducible.

use crate::camera::{action_intrinsics, Camera, Intrinsics, SceneFrame};
use crate::cloud::PointCloud;
use crate::eval::knn;
use crate::eval::knn_cpu;
use crate::gpu::bench::{rel_l2, timing, Row};
use crate::gpu::GpuContext;
use crate::render::backproject::{backproject, RgbdInput};
use crate::render::splat::{self, Footprint, GpuCloud};
use crate::render::{coverage, splat_cpu, ViewMaps};
use crate::scene::analytic::{demo_cloud, demo_view, BoxScene};
use crate::volume::{project, project_cpu, voxelize, voxelize_cpu, Grid};
use anyhow::Result;

fn maps_err(g: &[ViewMaps], c: &[ViewMaps]) -> f64 {
    rel_l2(
        g.iter().flat_map(|m| m.depth.iter().map(|&d| d as f64)),
        c.iter().flat_map(|m| m.depth.iter().map(|&d| d as f64)),
    )
}

struct Inputs {
    input: Camera,
    cloud: PointCloud,
    views: Vec<Camera>,
    big: Camera,
}

fn inputs() -> Result<Inputs> {
    let (input, cloud) = demo_cloud(10.0);
    let (centre, _) = cloud.bounding_sphere().expect("the room is seen");
    let views = SceneFrame::new(centre, input.position()).action_cameras(action_intrinsics(224));
    let big = Intrinsics::default_input().with_pose(views[4].world_from_camera);
    Ok(Inputs {
        input,
        cloud,
        views,
        big,
    })
}

/// The benchmark volume: `cloud` voxelized into a 60x36x60 grid of 8 cm (occupied voxels 0.05
/// empty, others 0.97) with deterministic pseudo-random logits over 12 classes.
pub fn room_volume(cloud: &PointCloud) -> (Grid, Vec<f32>, Vec<f32>) {
    let grid = Grid {
        origin: [-2.6, -0.04, -2.9],
        voxel_size: 0.08,
        dims: [60, 36, 60],
    };
    let vox = voxelize_cpu::voxelize(cloud, &grid);
    let v = vox
        .occupancy
        .iter()
        .map(|o| if *o > 0.0 { 0.05 } else { 0.97 })
        .collect();
    let s = (0..grid.voxels() * crate::labels::CHANNELS)
        .map(|i| ((i * 2654435761) % 1000) as f32 / 250.0 - 2.0)
        .collect();
    (grid, v, s)
}

/// Class gradients for the projection backward's bench, per camera `pixels x channels` values
/// in [-0.1, 0.1) that differ per class and pixel (a constant one would make every dL/ds
/// exactly zero: sigma . (W - sigma . W) with W along the ones vector).
pub fn class_gradients(cams: &[Camera], channels: usize) -> Vec<Vec<f32>> {
    cams.iter()
        .map(|c| {
            (0..c.pixels() * channels)
                .map(|i| ((i * 2246822519) % 1000) as f32 / 5000.0 - 0.1)
                .collect()
        })
        .collect()
}

/// The rows whose kernel name contains `filter`, given to `emit` as each finishes.
pub fn rows(ctx: &GpuContext, filter: &str, runs: usize, emit: &mut dyn FnMut(Row)) -> Result<()> {
    let want = |k: &str| k.contains(filter);
    let inp = inputs()?;
    let n = inp.cloud.len();
    let g = GpuCloud::upload(ctx, &inp.cloud)?;
    for (kernel, cams, fp) in [
        (
            "splat_20x224_adaptive",
            inp.views.clone(),
            Footprint::default(),
        ),
        (
            "splat_20x224_point1",
            inp.views.clone(),
            Footprint::Square(1),
        ),
        (
            "splat_640x480_adaptive",
            vec![inp.big],
            Footprint::default(),
        ),
    ] {
        if !want(kernel) {
            continue;
        }
        let t = timing(runs, || splat::splat(ctx, &g, &cams, &fp)?.hole_area(ctx))?;
        let cpu = splat_cpu::splat(&inp.cloud, &cams, &fp);
        let err = maps_err(&splat::splat(ctx, &g, &cams, &fp)?.read_maps(ctx)?, &cpu);
        emit(Row::checked(
            kernel,
            "forward",
            t,
            err,
            format!("{n} points x {} views", cams.len()),
        ));
        // Hole counts alone (`Area(P)`): coverage marks instead of the z-buffer.
        let t = timing(runs, || coverage::hole_counts(ctx, &g, &cams, &fp))?;
        let counts = coverage::hole_counts(ctx, &g, &cams, &fp)?;
        let err = rel_l2(
            counts.iter().map(|&h| h as f64),
            cpu.iter()
                .map(|m| m.depth.iter().filter(|&&d| d == 0.0).count() as f64),
        );
        emit(Row::checked(
            kernel,
            "holes",
            t,
            err,
            format!("{n} points x {} views, counts only", cams.len()),
        ));
    }
    if want("backproject_640x480") {
        let (_, m) = demo_view(10.0);
        let (d, c, l) = (m.depth_image(), m.rgb_image(), m.label_image());
        let rgbd = RgbdInput {
            depth: &d,
            rgb: Some(&c),
            label: Some(&l),
            mask: None,
        };
        let t = timing(runs, || backproject(ctx, &rgbd, &inp.input))?;
        let gp = backproject(ctx, &rgbd, &inp.input)?;
        let err = rel_l2(
            gp.positions.iter().flatten().map(|&v| v as f64),
            inp.cloud.positions.iter().flatten().map(|&v| v as f64),
        );
        emit(Row::checked(
            "backproject_640x480",
            "forward",
            t,
            err,
            "307200 pixels".to_string(),
        ));
    }
    if want("knn_grid_200k") {
        let room = BoxScene::demo_room();
        let targets = room.sample_surface(200_000, 1).positions;
        let q = room.sample_surface(200_000, 2).positions;
        let t = timing(runs, || knn::nearest_gpu(ctx, &targets, &q))?;
        let gd = knn::nearest_gpu(ctx, &targets, &q)?;
        let cd = knn_cpu::nearest(&targets, &q)?;
        let err = rel_l2(
            gd.d2.iter().map(|&v| v as f64),
            cd.d2.iter().map(|&v| v as f64),
        );
        emit(Row::checked(
            "knn_grid_200k",
            "forward",
            t,
            err,
            "200000 x 200000 points".to_string(),
        ));
    }
    let (grid, v, s) = room_volume(&inp.cloud);
    if want("voxelize_60x36x60") {
        let t = timing(runs, || voxelize::voxelize(ctx, &inp.cloud, &grid))?;
        let a = voxelize::voxelize(ctx, &inp.cloud, &grid)?;
        let b = voxelize_cpu::voxelize(&inp.cloud, &grid);
        let err = rel_l2(
            a.labels.iter().map(|&v| v as f64),
            b.labels.iter().map(|&v| v as f64),
        );
        emit(Row::checked(
            "voxelize_60x36x60",
            "forward",
            t,
            err,
            format!("{n} points"),
        ));
    }
    let vol = project::Volume {
        grid: &grid,
        v: &v,
        s: &s,
        channels: crate::labels::CHANNELS,
    };
    for (kernel, cams) in [
        ("project_60x36x60x12_640x480", vec![inp.big]),
        ("project_60x36x60x12_20x224", inp.views.clone()),
    ] {
        if !want(kernel) {
            continue;
        }
        let rays: usize = cams.iter().map(|c| c.pixels()).sum();
        let t = timing(runs, || project::forward(ctx, &vol, &cams, 6.0))?;
        let g = project::forward(ctx, &vol, &cams, 6.0)?;
        let c = project_cpu::forward(&vol, &cams, 6.0);
        let err = rel_l2(
            g.iter().flat_map(|m| m.seg.iter().map(|&x| x as f64)),
            c.iter().flat_map(|m| m.seg.iter().map(|&x| x as f64)),
        );
        emit(Row::checked(
            kernel,
            "forward",
            t,
            err,
            format!("{rays} rays"),
        ));
        let gd: Vec<Vec<f32>> = cams.iter().map(|c| vec![1.0; c.pixels()]).collect();
        let gs = class_gradients(&cams, crate::labels::CHANNELS);
        let t = timing(runs, || {
            project::backward(ctx, &vol, &cams, 6.0, &gd, Some(&gs))
        })?;
        let (gv, gsg) = project::backward(ctx, &vol, &cams, 6.0, &gd, Some(&gs))?;
        let (cv, csg) = project_cpu::backward(&vol, &cams, 6.0, &gd, Some(&gs));
        let err = rel_l2(
            gv.iter().chain(&gsg).map(|&x| x as f64),
            cv.iter().chain(&csg).copied(),
        );
        emit(Row::checked(
            kernel,
            "backward",
            t,
            err,
            format!("{rays} rays"),
        ));
        // The depth output's gradient alone (the tape's depth node): dL/dV without the
        // per-class sums.
        let t = timing(runs, || project::backward(ctx, &vol, &cams, 6.0, &gd, None))?;
        let (gv, _) = project::backward(ctx, &vol, &cams, 6.0, &gd, None)?;
        let (cv, _) = project_cpu::backward(&vol, &cams, 6.0, &gd, None);
        emit(Row::checked(
            kernel,
            "backward_depth",
            t,
            rel_l2(gv.iter().map(|&x| x as f64), cv.iter().copied()),
            format!("{rays} rays"),
        ));
    }
    Ok(())
}
