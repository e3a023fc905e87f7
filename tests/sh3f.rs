//! Real furniture: Debian's sweethome3d-furniture CC-0 and CC-BY libraries (installed by
//! `.ci/run`) import, scale to their catalog sizes, map to classes and render.

use cssc::camera::{Camera, Intrinsics};
use cssc::gpu::GpuContext;
use cssc::labels;
use cssc::render::raster::GpuMesh;
use cssc::scene::sh3f;
use glam::Vec3;

#[test]
fn debian_libraries_import_and_render() {
    let libs = sh3f::debian_libraries();
    assert_eq!(
        libs.len(),
        2,
        "install sweethome3d-furniture (apt-get install -y sweethome3d-furniture)"
    );
    let ctx = GpuContext::shared().unwrap();
    for lib in &libs {
        let entries = sh3f::catalog(lib).unwrap();
        assert!(
            entries.len() > 50,
            "{}: {} entries",
            lib.display(),
            entries.len()
        );
        assert!(entries.iter().all(|e| !e.license.is_empty()));
        for want in ["chair", "table", "bed", "sofa", "furniture", "objects"] {
            assert!(
                entries
                    .iter()
                    .any(|e| e.label == labels::parse(want).unwrap()),
                "{}: no {want}",
                lib.display()
            );
        }
        // The first chair-class entry of each library, rendered from the front.
        let e = entries
            .iter()
            .find(|e| e.label == labels::parse("chair").unwrap())
            .unwrap();
        let mesh = sh3f::load(e).unwrap();
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for p in &mesh.positions {
            lo = lo.min(Vec3::from(*p));
            hi = hi.max(Vec3::from(*p));
        }
        let size = hi - lo;
        for k in 0..3 {
            assert!(
                (size[k] - e.size[k]).abs() < 1e-3,
                "{}: size {size:?} vs catalog {:?}",
                e.name,
                e.size
            );
        }
        assert!(lo.y.abs() < 1e-5, "stands on the floor");
        let cam = Camera::look_at(
            Vec3::new(0.0, 0.6, 2.5),
            Vec3::new(0.0, 0.45, 0.0),
            Vec3::Y,
            Intrinsics::default_input(),
        )
        .unwrap();
        let r = GpuMesh::upload(ctx, &mesh)
            .unwrap()
            .render(ctx, &cam, 10.0)
            .unwrap();
        let hit = r.depth.len() as u64 - r.hole_count();
        assert!(hit > 5000, "{}: only {hit} pixels", e.name);
        assert!(r
            .label
            .iter()
            .zip(&r.depth)
            .all(|(&l, &d)| d == 0.0 || l == e.label));
        assert!(
            r.rgb
                .iter()
                .zip(&r.depth)
                .any(|(c, &d)| d > 0.0 && c.iter().any(|&v| v != r.rgb[0][0])),
            "shaded with colors"
        );
    }
}

#[test]
fn broken_libraries_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.sh3f");
    std::fs::write(&p, b"PK\x03\x04 not really a zip").unwrap();
    let e = format!("{:#}", sh3f::catalog(&p).unwrap_err());
    assert!(e.contains("broken.sh3f"), "{e}");
    assert!(sh3f::catalog(&dir.path().join("missing.sh3f")).is_err());
}
