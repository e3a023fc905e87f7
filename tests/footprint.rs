//! The default splat footprint: a surface captured at 640x480 renders without pin-holes at the
//! 20 action views, while what the input view could not see (behind occluders) stays a hole.
//! Ground truth comes from the analytic ray caster, independent of the splatter.

mod common;
use cssc::camera::{action_intrinsics, Intrinsics, SceneFrame};
use cssc::gpu::GpuContext;
use cssc::render::backproject::{backproject, RgbdInput};
use cssc::render::splat::{splat_cloud, Footprint};
use cssc::scene::analytic::{demo_input_camera, BoxScene};
use glam::Vec3;

struct Stats {
    captured: u64,
    captured_holes: u64,
    occluded: u64,
    occluded_holes: u64,
}

fn measure(intr: Intrinsics, fp: Footprint) -> Stats {
    let ctx = GpuContext::shared().unwrap();
    let scene = BoxScene::demo_room();
    let v0 = demo_input_camera();
    let input = scene.render(&v0, 6.0);
    let depth = input.depth_image();
    let rgb = input.rgb_image();
    let label = input.label_image();
    let inp = RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: Some(&label),
        mask: None,
    };
    let p0 = backproject(ctx, &inp, &v0).unwrap();
    let (centre, _) = p0.bounding_sphere().unwrap();
    let frame = SceneFrame::new(centre, v0.position());
    let cams = frame.action_cameras(intr);
    let maps = splat_cloud(ctx, &p0, &cams, &fp).unwrap();
    let v0_from_world = v0.camera_from_world();
    let mut s = Stats {
        captured: 0,
        captured_holes: 0,
        occluded: 0,
        occluded_holes: 0,
    };
    for (cam, m) in cams.iter().zip(&maps) {
        let gt = scene.render(cam, 20.0);
        let rot = glam::Mat3::from_mat4(cam.world_from_camera);
        for j in 0..cam.height as usize {
            for i in 0..cam.width as usize {
                let k = j * cam.width as usize + i;
                if gt.depth[k] == 0.0 {
                    continue;
                }
                let d = Vec3::new(
                    (i as f32 + 0.5 - cam.cx) / cam.fx,
                    (j as f32 + 0.5 - cam.cy) / cam.fy,
                    1.0,
                );
                let q = cam.position() + rot * d * gt.depth[k];
                // Where q falls in the input view, with a 2-pixel margin and within its range.
                let qc = v0_from_world.transform_point3(q);
                let u = v0.fx * qc.x / qc.z + v0.cx;
                let v = v0.fy * qc.y / qc.z + v0.cy;
                let inside = qc.z > 0.1
                    && u > 2.0
                    && v > 2.0
                    && u < v0.width as f32 - 2.0
                    && v < v0.height as f32 - 2.0;
                if !inside || qc.z > 5.8 {
                    continue;
                }
                if scene.visible_from(v0.position(), q, 0.02) {
                    s.captured += 1;
                    s.captured_holes += m.is_hole(k) as u64;
                } else if !scene.visible_from(v0.position(), q, 0.10) {
                    // A point far behind q is the background seen where q's surface has no
                    // points (any z-buffer shows it); only a point at or before q fills the hole.
                    s.occluded += 1;
                    s.occluded_holes += (m.is_hole(k) || m.depth[k] > gt.depth[k] + 0.1) as u64;
                }
            }
        }
    }
    let pct = |a: u64, b: u64| 100.0 * a as f64 / b.max(1) as f64;
    eprintln!(
        "{}x{} {fp:?}: captured {} ({:.3}% holes), occluded {} ({:.2}% holes)",
        intr.width,
        intr.height,
        s.captured,
        pct(s.captured_holes, s.captured),
        s.occluded,
        pct(s.occluded_holes, s.occluded)
    );
    s
}

#[test]
fn default_footprint_closes_surfaces_and_keeps_occlusion_holes() {
    let full = Intrinsics::default_input();
    for intr in [action_intrinsics(224), full] {
        let s = measure(intr, Footprint::default());
        assert!(
            s.captured > 100_000 && s.occluded > 5_000,
            "the scene must test both cases"
        );
        let pin = s.captured_holes as f64 / s.captured as f64;
        let kept = s.occluded_holes as f64 / s.occluded as f64;
        assert!(
            pin < 0.005,
            "{}x{}: {:.3}% of captured surface pixels are holes",
            intr.width,
            intr.height,
            pin * 100.0
        );
        assert!(
            kept > 0.9,
            "{}x{}: only {:.1}% of occluded pixels stay holes",
            intr.width,
            intr.height,
            kept * 100.0
        );
    }
    // One pixel per point leaves pin-holes at 640x480: the footprint is what closes them.
    let one = measure(full, Footprint::Square(1));
    assert!(one.captured_holes as f64 > 0.05 * one.captured as f64);
}
