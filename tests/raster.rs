//! Mesh rendering: the GPU rasteriser against the independent analytic ray caster (box rooms)
//! and its own CPU reference (random textured triangles); OBJ + MTL + texture loading; broken
//! meshes refused.

mod common;
use common::*;
use cssc::camera::{Camera, Intrinsics};
use cssc::mesh::{Material, Mesh, Texture};
use cssc::render::raster::GpuMesh;
use cssc::render::raster_cpu;
use cssc::scene::analytic::{self, BoxScene};
use glam::Vec3;

/// Upload `mesh` and render it at `cam` on the GPU.
fn render_gpu(mesh: &Mesh, cam: &Camera, far: f32) -> cssc::render::ViewMaps {
    GpuMesh::upload(ctx(), mesh)
        .unwrap()
        .render(ctx(), cam, far)
        .unwrap()
}

#[test]
fn box_room_matches_the_analytic_ray_caster() {
    for json in [analytic::DEMO_ROOM, analytic::HELDOUT_ROOM] {
        let (scene, cam) = BoxScene::from_json(json, "scene").unwrap();
        let mesh = scene.mesh();
        let g = GpuMesh::upload(ctx(), &mesh).unwrap();
        let side = Camera::look_at(
            Vec3::new(-1.5, 2.2, 1.5),
            Vec3::new(0.5, 0.5, -1.5),
            Vec3::Y,
            Intrinsics::default_input(),
        )
        .unwrap();
        for c in [cam, side] {
            let gpu = g.render(ctx(), &c, 20.0).unwrap();
            let truth = scene.render(&c, 20.0);
            let n = c.pixels();
            let depth_ok = (0..n)
                .filter(|&i| (gpu.depth[i] - truth.depth[i]).abs() <= 0.002)
                .count();
            let label_ok = (0..n).filter(|&i| gpu.label[i] == truth.label[i]).count();
            assert!(
                depth_ok as f64 >= 0.99 * n as f64,
                "depth agrees on {depth_ok} of {n}"
            );
            assert!(
                label_ok as f64 >= 0.99 * n as f64,
                "labels agree on {label_ok} of {n}"
            );
        }
    }
}

#[test]
fn gpu_matches_cpu_reference_with_textures() {
    let mut rng = Rng::new(17);
    let tex = Texture {
        width: 4,
        height: 2,
        texels: (0..8).map(|i| 0x10203 * (i + 1)).collect(),
    };
    let mut m = Mesh {
        materials: vec![
            Material {
                color: [10, 200, 30],
                texture: None,
            },
            Material {
                color: [0; 3],
                texture: Some(tex),
            },
        ],
        ..Default::default()
    };
    for t in 0..300 {
        let c = Vec3::new(
            rng.range(-2.0, 2.0),
            rng.range(-1.5, 1.5),
            rng.range(1.0, 5.0),
        );
        let v0 = m.positions.len() as u32;
        for _ in 0..3 {
            let p = c + Vec3::new(
                rng.range(-0.4, 0.4),
                rng.range(-0.4, 0.4),
                rng.range(-0.4, 0.4),
            );
            m.positions.push(p.to_array());
            m.colors.push([
                rng.below(256) as u8,
                rng.below(256) as u8,
                rng.below(256) as u8,
            ]);
            m.uvs.push([rng.range(-1.0, 2.0), rng.range(-1.0, 2.0)]);
        }
        m.triangles.push([v0, v0 + 1, v0 + 2]);
        m.tri_material.push((t % 2) as u32);
        m.tri_label.push((t % 12) as u8);
    }
    // A triangle crossing the camera plane (clipped for its screen box).
    let v0 = m.positions.len() as u32;
    for p in [[-3.0, 1.0, -1.0], [3.0, 1.0, -1.0], [0.0, 1.0, 6.0]] {
        m.positions.push(p);
        m.colors.push([255, 255, 255]);
        m.uvs.push([0.0, 0.0]);
    }
    m.triangles.push([v0, v0 + 1, v0 + 2]);
    m.tri_material.push(0);
    m.tri_label.push(3);
    let cam = Intrinsics::centred(96, 72, 80.0).with_pose(glam::Mat4::IDENTITY);
    let gpu = render_gpu(&m, &cam, 10.0);
    let cpu = raster_cpu::render(&m, &cam, 10.0).unwrap();
    let a = agreement(&gpu, &cpu);
    assert!(a >= 0.995, "agreement {a}");
    assert!(gpu.hole_count() < (cam.pixels() / 2) as u64);
    assert!(gpu.label.contains(&3), "the clipped floor triangle shows");
}

#[test]
fn obj_with_mtl_and_texture_loads_and_renders() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A 2x2 texture: red, green / blue, white (PNG rows top to bottom).
    let img = image::RgbImage::from_raw(2, 2, vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255])
        .unwrap();
    img.save(d.join("tex.png")).unwrap();
    std::fs::write(
        d.join("quad.mtl"),
        "newmtl skin\nKd 0.5 0.5 0.5\nmap_Kd tex.png\n",
    )
    .unwrap();
    std::fs::write(
        d.join("quad.obj"),
        "mtllib quad.mtl\nv -1 -1 3\nv 1 -1 3\nv 1 1 3\nv -1 1 3\nvt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nusemtl skin\nf 1/1 2/2 3/3 4/4\n",
    )
    .unwrap();
    let m = Mesh::load_obj(&d.join("quad.obj"), 5).unwrap();
    assert_eq!(m.triangles.len(), 2);
    let cam = Intrinsics::centred(40, 40, 30.0).with_pose(glam::Mat4::IDENTITY);
    let r = render_gpu(&m, &cam, 10.0);
    // Camera y points down: image top = world y -1 = texture v 1 = texture row 0 (red, green).
    let at = |x: usize, y: usize| r.rgb[y * 40 + x];
    assert_eq!(at(14, 14), [255, 0, 0]);
    assert_eq!(at(26, 14), [0, 255, 0]);
    assert_eq!(at(14, 26), [0, 0, 255]);
    assert_eq!(at(26, 26), [255, 255, 255]);
    assert_eq!(r.label[20 * 40 + 20], 5);
    assert!((r.depth[20 * 40 + 20] - 3.0).abs() < 1e-5);
    // Broken meshes are refused with the file named.
    std::fs::write(d.join("bad.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
    let e = format!("{:#}", Mesh::load_obj(&d.join("bad.obj"), 1).unwrap_err());
    assert!(e.contains("bad.obj"), "{e}");
    std::fs::write(d.join("nan.obj"), "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    assert!(Mesh::load_obj(&d.join("nan.obj"), 1).is_err());
    std::fs::write(d.join("empty.obj"), "# nothing\n").unwrap();
    assert!(
        format!("{:#}", Mesh::load_obj(&d.join("empty.obj"), 1).unwrap_err())
            .contains("no triangles")
    );
    assert!(Mesh::load_obj(&d.join("missing.obj"), 1).is_err());
    std::fs::write(d.join("notex.mtl"), "newmtl m\nmap_Kd gone.png\n").unwrap();
    std::fs::write(
        d.join("notex.obj"),
        "mtllib notex.mtl\nv 0 0 1\nv 1 0 1\nv 0 1 1\nusemtl m\nf 1 2 3\n",
    )
    .unwrap();
    // A texture that is not there leaves the material's color (tests/hostile.rs: the warning).
    let m = Mesh::load_obj(&d.join("notex.obj"), 1).unwrap();
    assert!(m.materials.iter().all(|mt| mt.texture.is_none()));
}

#[test]
fn render_cli_scene_and_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (scene, cam) = BoxScene::from_json(analytic::DEMO_ROOM, "demo").unwrap();
    let camf = d.join("cam.json");
    cam.save(&camf).unwrap();
    let scenef = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo_room.json");
    let out = d.join("r");
    let (ok, _, err) = cssc(&[
        "render",
        scenef.to_str().unwrap(),
        "--camera",
        camf.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--points",
        "50000",
    ]);
    assert!(ok, "{err}");
    let depth = cssc::formats::png::read_depth(&out.join("depth.png"), 1000.0).unwrap();
    let truth = scene.render(&cam, 20.0);
    let ok = depth
        .data
        .iter()
        .zip(&truth.depth)
        .filter(|(a, b)| (**a - **b).abs() <= 0.0011)
        .count();
    assert!(ok as f64 >= 0.99 * depth.data.len() as f64);
    let pts = cssc::formats::ply::read(&out.join("points.ply")).unwrap();
    assert!(pts.len() > 5000);
    // Samples lie on the surfaces: every one is within 1 mm of a box face.
    for p in pts.positions.iter().take(2000) {
        let q = Vec3::from(*p);
        let on = scene.boxes.iter().any(|b| {
            let inside = q.cmpge(b.min - 1e-4).all() && q.cmple(b.max + 1e-4).all();
            inside
                && (0..3).any(|k| (q[k] - b.min[k]).abs() < 1e-3 || (q[k] - b.max[k]).abs() < 1e-3)
        });
        assert!(on, "{q:?} is on no face");
    }
    assert!(!out.join("hole.png").exists());
    // A single mesh needs a class; unknown classes and missing files fail in one line.
    std::fs::write(d.join("t.obj"), "v 0 0 2\nv 1 0 2\nv 0 1 2\nf 1 2 3\n").unwrap();
    let obj = d.join("t.obj");
    for (args, needle) in [
        (
            vec![
                "render",
                obj.to_str().unwrap(),
                "--camera",
                camf.to_str().unwrap(),
                "-o",
                d.join("x").to_str().unwrap(),
            ],
            "--label",
        ),
        (
            vec![
                "render",
                obj.to_str().unwrap(),
                "--label",
                "spaceship",
                "--camera",
                camf.to_str().unwrap(),
                "-o",
                d.join("x").to_str().unwrap(),
            ],
            "spaceship",
        ),
        (
            vec![
                "render",
                d.join("gone.obj").to_str().unwrap(),
                "--label",
                "chair",
                "--camera",
                camf.to_str().unwrap(),
                "-o",
                d.join("x").to_str().unwrap(),
            ],
            "gone.obj",
        ),
    ] {
        let (ok, _, err) = cssc(&args);
        assert!(
            !ok && err.trim().lines().count() == 1 && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    let (ok, _, err) = cssc(&[
        "render",
        obj.to_str().unwrap(),
        "--label",
        "chair",
        "--camera",
        camf.to_str().unwrap(),
        "-o",
        d.join("m").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
}

/// A quad at z = 0 (two triangles, indices) moved to z = 3 by a node translation, with a base
/// color factor; as `.gltf` with a data-URI buffer and as `.glb`.
fn gltf_quad(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut bin = Vec::new();
    for v in [
        [-1.0f32, -1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
    ] {
        for x in v {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let json = |uri: Option<String>| {
        let buffer = match uri {
            Some(u) => format!(r#"{{"byteLength":{},"uri":"{u}"}}"#, bin.len()),
            None => format!(r#"{{"byteLength":{}}}"#, bin.len()),
        };
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0,"translation":[0,0,3]}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"material":0}}]}}],
"materials":[{{"pbrMetallicRoughness":{{"baseColorFactor":[1.0,0.2140,0.0,1.0]}}}}],
"buffers":[{buffer}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":48}},{{"buffer":0,"byteOffset":48,"byteLength":12}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[-1,-1,0],"max":[1,1,0]}},
{{"bufferView":1,"componentType":5123,"count":6,"type":"SCALAR"}}]}}"#
        )
    };
    let gltf = dir.join("quad.gltf");
    std::fs::write(
        &gltf,
        json(Some(format!(
            "data:application/octet-stream;base64,{}",
            common::b64(&bin)
        ))),
    )
    .unwrap();
    let glb = common::glb(&json(None), &bin);
    let glbp = dir.join("quad.glb");
    std::fs::write(&glbp, glb).unwrap();
    (gltf, glbp)
}

#[test]
fn gltf_and_glb_load_with_transforms_and_colors() {
    let dir = tempfile::tempdir().unwrap();
    let (gltf, glb) = gltf_quad(dir.path());
    let cam = Intrinsics::centred(40, 40, 30.0).with_pose(glam::Mat4::IDENTITY);
    for p in [gltf, glb] {
        let m = Mesh::load_gltf(&p, 8).unwrap();
        assert_eq!(m.triangles.len(), 2);
        let r = render_gpu(&m, &cam, 10.0);
        let c = 20 * 40 + 20;
        assert!((r.depth[c] - 3.0).abs() < 1e-5, "{}", r.depth[c]);
        assert_eq!(r.label[c], 8);
        // Linear 0.214 is sRGB ~128.
        let rgb = r.rgb[c];
        assert!(
            rgb[0] == 255 && (rgb[1] as i32 - 127).abs() <= 2 && rgb[2] == 0,
            "{rgb:?}"
        );
    }
    std::fs::write(dir.path().join("broken.gltf"), "{\"asset\":").unwrap();
    assert!(format!(
        "{:#}",
        Mesh::load_gltf(&dir.path().join("broken.gltf"), 1).unwrap_err()
    )
    .contains("broken.gltf"));
}

/// The box room written as an OBJ (+ MTL colors) and as a glTF (data-URI buffer), loaded back
/// through the loaders and rendered, agrees with the analytic ray caster.
#[test]
fn obj_and_gltf_rooms_match_the_ray_caster() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, cam) = BoxScene::from_json(analytic::HELDOUT_ROOM, "heldout").unwrap();
    let mesh = scene.mesh();
    // OBJ: one object per box so each keeps its label through --label-free loading below.
    let mut obj = String::from("mtllib room.mtl\n");
    let mut mtl = String::new();
    for (k, m) in mesh.materials.iter().enumerate() {
        mtl += &format!(
            "newmtl m{k}\nKd {} {} {}\n",
            m.color[0] as f32 / 255.0,
            m.color[1] as f32 / 255.0,
            m.color[2] as f32 / 255.0
        );
    }
    for p in &mesh.positions {
        obj += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        obj += &format!(
            "usemtl m{}\nf {} {} {}\n",
            mesh.tri_material[t],
            tri[0] + 1,
            tri[1] + 1,
            tri[2] + 1
        );
    }
    std::fs::write(dir.path().join("room.obj"), obj).unwrap();
    std::fs::write(dir.path().join("room.mtl"), mtl).unwrap();
    // glTF: one primitive, float positions and u32 indices in a data URI.
    let mut bin = Vec::new();
    for p in &mesh.positions {
        for v in p {
            bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    let off = bin.len();
    for tri in &mesh.triangles {
        for i in tri {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let (lo, hi) = mesh
        .positions
        .iter()
        .fold(([f32::MAX; 3], [f32::MIN; 3]), |(l, h), p| {
            (
                std::array::from_fn(|k| l[k].min(p[k])),
                std::array::from_fn(|k| h[k].max(p[k])),
            )
        });
    let gltf = format!(
        r#"{{"asset":{{"version":"2.0"}},"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
"buffers":[{{"byteLength":{},"uri":"data:application/octet-stream;base64,{}"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{off}}},{{"buffer":0,"byteOffset":{off},"byteLength":{}}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3","min":{:?},"max":{:?}}},{{"bufferView":1,"componentType":5125,"count":{},"type":"SCALAR"}}]}}"#,
        bin.len(),
        common::b64(&bin),
        bin.len() - off,
        mesh.positions.len(),
        lo,
        hi,
        mesh.triangles.len() * 3
    );
    std::fs::write(dir.path().join("room.gltf"), gltf).unwrap();
    let side = Camera::look_at(
        Vec3::new(1.5, 2.0, 2.0),
        Vec3::new(-0.5, 0.6, -1.5),
        Vec3::Y,
        Intrinsics::default_input(),
    )
    .unwrap();
    for loaded in [
        Mesh::load_obj(&dir.path().join("room.obj"), 3).unwrap(),
        Mesh::load_gltf(&dir.path().join("room.gltf"), 3).unwrap(),
    ] {
        assert_eq!(loaded.triangles.len(), mesh.triangles.len());
        let g = GpuMesh::upload(ctx(), &loaded).unwrap();
        for c in [cam, side] {
            let r = g.render(ctx(), &c, 20.0).unwrap();
            let truth = scene.render(&c, 20.0);
            let ok = (0..c.pixels())
                .filter(|&i| (r.depth[i] - truth.depth[i]).abs() <= 0.002)
                .count();
            assert!(
                ok as f64 >= 0.99 * c.pixels() as f64,
                "{ok} of {} depths agree",
                c.pixels()
            );
        }
    }
}
