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
