//! The random room generator: deterministic per seed, furniture on the floor, inside the room,
//! not intersecting, real models drawn from the Debian libraries, and the room renders.

use cssc::camera::{Camera, Intrinsics};
use cssc::gpu::GpuContext;
use cssc::render::raster::GpuMesh;
use cssc::scene::{room, sh3f};
use glam::Vec3;

#[test]
fn rooms_are_deterministic_valid_and_render() {
    let mut library = Vec::new();
    for lib in sh3f::debian_libraries() {
        library.extend(sh3f::catalog(&lib).unwrap());
    }
    assert!(!library.is_empty(), "install sweethome3d-furniture");
    let ctx = GpuContext::shared().unwrap();
    let mut real = 0;
    for seed in 0..4 {
        let r = room::generate(seed, &library).unwrap();
        let again = room::generate(seed, &library).unwrap();
        assert_eq!(r.mesh, again.mesh, "seed {seed} is not deterministic");
        // The room as a scene file rebuilds the same mesh.
        let text = serde_json::to_string(&r.to_scene_json(None)).unwrap();
        let rebuilt = room::scene_mesh(&text, std::path::Path::new("."), "generated").unwrap();
        assert_eq!(
            rebuilt, r.mesh,
            "seed {seed}: the scene file does not rebuild the room"
        );
        assert!(
            r.objects.len() >= 3,
            "seed {seed}: {} objects",
            r.objects.len()
        );
        for (i, a) in r.objects.iter().enumerate() {
            assert!(a.min.y.abs() < 1e-4, "stands on the floor");
            assert!(
                a.min.x >= 0.0
                    && a.min.z >= 0.0
                    && a.max.x <= r.size.x
                    && a.max.z <= r.size.z
                    && a.max.y < r.size.y
            );
            for b in &r.objects[i + 1..] {
                let apart = a.max.x <= b.min.x
                    || b.max.x <= a.min.x
                    || a.max.z <= b.min.z
                    || b.max.z <= a.min.z;
                assert!(
                    apart,
                    "seed {seed}: {} and {} intersect",
                    a.source, b.source
                );
            }
            assert!(!a.license.is_empty());
        }
        real += r
            .objects
            .iter()
            .filter(|o| o.source.contains(".sh3f"))
            .count();
        let cam = Camera::look_at(
            Vec3::new(r.size.x / 2.0, 1.5, r.size.z - 0.2),
            Vec3::new(r.size.x / 2.0, 0.8, 0.0),
            Vec3::Y,
            Intrinsics::default_input(),
        )
        .unwrap();
        let maps = GpuMesh::upload(ctx, &r.mesh)
            .unwrap()
            .render(ctx, &cam, 10.0)
            .unwrap();
        assert_eq!(
            maps.hole_count(),
            0,
            "seed {seed}: the camera sees walls everywhere"
        );
        let classes: std::collections::HashSet<u8> = maps.label.iter().copied().collect();
        assert!(classes.len() >= 4, "seed {seed}: classes {classes:?}");
    }
    assert!(real > 0, "no real model was placed");
}

#[test]
fn scene_files_place_objects_and_refuse_bad_ones() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("tri.obj"),
        "v 0 0 0\nv 0.5 0 0\nv 0 0.5 0\nf 1 2 3\n",
    )
    .unwrap();
    let good = r#"{"boxes":[{"min":[0,0,0],"max":[4,3,4],"label":"wall","color":[200,200,200]}],
      "objects":[{"procedural":"table","seed":3,"turns":1,"translation":[2,0,2]},
                 {"mesh":"tri.obj","label":"objects","translation":[1,1,1]}]}"#;
    let m = room::scene_mesh(good, dir.path(), "good.json").unwrap();
    assert!(m.tri_label.contains(&8) && m.tri_label.contains(&11));
    for (bad, needle) in [
        (
            r#"{"objects":[{"procedural":"spaceship","translation":[0,0,0]}]}"#,
            "spaceship",
        ),
        (
            r#"{"objects":[{"mesh":"tri.obj","translation":[0,0,0]}]}"#,
            "label",
        ),
        (
            r#"{"objects":[{"mesh":"gone.obj","label":"chair","translation":[0,0,0]}]}"#,
            "gone.obj",
        ),
        (r#"{"objects":[{"translation":[0,0,0]}]}"#, "procedural"),
        (
            r#"{"boxes":[{"min":[1,1,1],"max":[0,0,0],"label":"wall","color":[1,2,3]}]}"#,
            "min must be below max",
        ),
    ] {
        let e = format!(
            "{:#}",
            room::scene_mesh(bad, dir.path(), "bad.json").unwrap_err()
        );
        assert!(e.contains("bad.json") && e.contains(needle), "{e}");
    }
}

#[test]
fn poisson_samples_keep_their_distance() {
    let (scene, _) =
        cssc::scene::analytic::BoxScene::from_json(cssc::scene::analytic::DEMO_ROOM, "demo")
            .unwrap();
    let mesh = scene.mesh();
    let (pts, r) = mesh.sample_poisson(20_000, 5);
    assert!(
        pts.len() > 8_000 && pts.len() <= 40_000,
        "{} samples",
        pts.len()
    );
    let p: Vec<Vec3> = pts.positions.iter().map(|q| Vec3::from(*q)).collect();
    for i in (0..p.len()).step_by(97) {
        let nearest = p
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, q)| q.distance(p[i]))
            .fold(f32::MAX, f32::min);
        assert!(nearest >= r * 0.999, "samples {nearest} apart, radius {r}");
    }
}

#[test]
fn procedural_cylinders_are_closed_and_render() {
    let m = cssc::mesh::Mesh::cylinder(0.1, 0.3, 16, 11, [200, 10, 10]);
    m.validate("cylinder").unwrap();
    assert_eq!(m.triangles.len(), 64);
    let ctx = GpuContext::shared().unwrap();
    let cam = Camera::look_at(
        Vec3::new(0.0, 0.6, 0.8),
        Vec3::new(0.0, 0.15, 0.0),
        Vec3::Y,
        Intrinsics {
            width: 64,
            height: 64,
            fx: 60.0,
            fy: 60.0,
            cx: 32.0,
            cy: 32.0,
        },
    )
    .unwrap();
    let r = GpuMesh::upload(ctx, &m)
        .unwrap()
        .render(ctx, &cam, 5.0)
        .unwrap();
    let hit = r.depth.len() as u64 - r.hole_count();
    assert!(
        hit > 200
            && r.label
                .iter()
                .zip(&r.depth)
                .all(|(&l, &d)| d == 0.0 || l == 11)
    );
    // Seen from straight above, a cylinder covers a disc: its top cap is closed.
    let top = Camera::look_at(
        Vec3::new(0.0, 1.0, 0.001),
        Vec3::ZERO,
        Vec3::Y,
        cam.intrinsics(),
    )
    .unwrap();
    let r = GpuMesh::upload(ctx, &m)
        .unwrap()
        .render(ctx, &top, 5.0)
        .unwrap();
    assert!(!r.is_hole(32 * 64 + 32));
}
