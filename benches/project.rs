//! Projection-layer benchmark: forward and forward+backward on a 60x36x60x12 volume (the
//! analytic room voxelized at 8 cm, random logits), at one 640x480 view and at the 20 action
//! views at 224x224; GPU and the f64 CPU reference in the same run, as rays/s and voxel steps/s.

use cssc::camera::{action_intrinsics, Intrinsics, SceneFrame};
use cssc::gpu::GpuContext;
use cssc::render::backproject::RgbdInput;
use cssc::render::backproject_cpu;
use cssc::scene::analytic::{demo_input_camera, BoxScene};
use cssc::volume::{project, project_cpu};

/// Median seconds of `n` runs (after a warm-up run).
fn median(n: usize, mut f: impl FnMut()) -> f64 {
    cssc::gpu::bench::median_ms(n, || {
        f();
        Ok(())
    })
    .expect("timing")
        / 1e3
}

fn main() {
    let ctx = GpuContext::shared().expect("Vulkan adapter");
    let v0 = demo_input_camera();
    let m = BoxScene::demo_room().render(&v0, 10.0);
    let (d, c, l) = (m.depth_image(), m.rgb_image(), m.label_image());
    let cloud = backproject_cpu::backproject(
        &RgbdInput {
            depth: &d,
            rgb: Some(&c),
            label: Some(&l),
            mask: None,
        },
        &v0,
    )
    .unwrap();
    let (grid, v, s) = cssc::bench::pipeline::room_volume(&cloud);
    let vol = project::Volume {
        grid: &grid,
        v: &v,
        s: &s,
        channels: 12,
    };
    let (centre, _) = cloud.bounding_sphere().unwrap();
    let views = SceneFrame::new(centre, v0.position()).action_cameras(action_intrinsics(224));
    let big = vec![Intrinsics::default_input().with_pose(v0.world_from_camera)];
    println!("adapter: {}", ctx.info.name);
    println!("| case | pass | GPU ms | CPU f64 ms | GPU Mrays/s | GPU Gsteps/s | GPU/CPU |");
    println!("|---|---|---|---|---|---|---|");
    for (name, cams) in [("640x480", &big), ("20x224x224", &views)] {
        let rays: usize = cams.iter().map(|c| c.pixels()).sum();
        let steps: usize = cams
            .iter()
            .map(|c| {
                (0..c.pixels())
                    .map(|p| {
                        let (o, dir) =
                            project_cpu::pixel_ray(c, p as u32 % c.width, p as u32 / c.width);
                        // Steps actually taken: the walk stops once transmittance is negligible.
                        let mut t = 1.0f64;
                        project_cpu::walk(&vol, o, dir)
                            .iter()
                            .take_while(|st| {
                                let go = t >= project_cpu::T_STOP;
                                t *= vol.v[st.voxel] as f64;
                                go
                            })
                            .count()
                    })
                    .sum::<usize>()
            })
            .sum();
        let gd: Vec<Vec<f32>> = cams.iter().map(|c| vec![1.0; c.pixels()]).collect();
        let gs = cssc::bench::pipeline::class_gradients(cams, 12);
        let _ = project::forward(ctx, &vol, cams, 6.0).unwrap(); // compile + warm up
        let _ = project::backward(ctx, &vol, cams, 6.0, &gd, Some(&gs)).unwrap();
        let gf = median(5, || drop(project::forward(ctx, &vol, cams, 6.0).unwrap()));
        let gb = median(5, || {
            drop(project::forward(ctx, &vol, cams, 6.0).unwrap());
            drop(project::backward(ctx, &vol, cams, 6.0, &gd, Some(&gs)).unwrap());
        });
        let cf = median(3, || drop(project_cpu::forward(&vol, cams, 6.0)));
        let cb = median(3, || {
            drop(project_cpu::forward(&vol, cams, 6.0));
            drop(project_cpu::backward(&vol, cams, 6.0, &gd, Some(&gs)));
        });
        for (pass, g, c) in [("forward", gf, cf), ("forward+backward", gb, cb)] {
            println!(
                "| {name} ({rays} rays, {steps} steps) | {pass} | {:.1} | {:.1} | {:.2} | {:.3} | {:.2}x |",
                g * 1e3,
                c * 1e3,
                rays as f64 / g / 1e6,
                steps as f64 / g / 1e9,
                c / g
            );
        }
    }
}
