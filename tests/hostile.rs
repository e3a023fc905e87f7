//! Real-world and hostile input: glTF node cycles refused (not a hang), missing textures warned
//! about once and rendered with the material color (the file name looked for beside the model),
//! PLY headers that claim more than the file holds refused before allocating, and the same input
//! giving a byte-identical `completed.ply`.

mod common;
use common::{cssc, s};
use cssc::camera::Intrinsics;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Run `cssc` with a deadline; (success, stderr), or a panic naming the hang.
fn cssc_within(args: &[&str], limit: Duration) -> (bool, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cssc"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (st.success(), err);
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            panic!("cssc {args:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `cssc render MESH --camera CAM -o OUT --label LABEL` within `limit` seconds.
fn render(mesh: &Path, cam: &Path, out: &Path, label: &str, limit: u64) -> (bool, String) {
    cssc_within(
        &[
            "render",
            s(mesh),
            "--camera",
            s(cam),
            "-o",
            s(out),
            "--label",
            label,
        ],
        Duration::from_secs(limit),
    )
}

fn camera(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("cam.json");
    Intrinsics::centred(40, 40, 30.0)
        .with_pose(glam::Mat4::IDENTITY)
        .save(&p)
        .unwrap();
    p
}

/// One triangle in front of the camera as a glTF with `nodes` and `extra` top-level JSON.
fn gltf(dir: &Path, name: &str, nodes: &str, extra: &str) -> std::path::PathBuf {
    let mut bin = Vec::new();
    for v in [[-1.0f32, -1.0, 3.0], [1.0, -1.0, 3.0], [0.0, 1.0, 3.0]] {
        for x in v {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    for uv in [[0.0f32, 0.0], [1.0, 0.0], [0.5, 1.0]] {
        for x in uv {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(dir.join(format!("{name}.bin")), &bin).unwrap();
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":{nodes},
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0,"TEXCOORD_0":1}},"material":0}}]}}],
"buffers":[{{"byteLength":60,"uri":"{name}.bin"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":24}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[-1,-1,3],"max":[1,1,3]}},
{{"bufferView":1,"componentType":5126,"count":3,"type":"VEC2"}}]{extra}}}"#
    );
    let p = dir.join(format!("{name}.gltf"));
    std::fs::write(&p, json).unwrap();
    p
}

#[test]
fn gltf_node_cycles_are_refused_naming_the_node() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cam = camera(d);
    let mat = r#","materials":[{"pbrMetallicRoughness":{"baseColorFactor":[1,1,1,1]}}]"#;
    for (nodes, want) in [
        (
            r#"[{"mesh":0,"children":[1]},{"name":"loop","children":[0]}]"#,
            "is its own ancestor",
        ),
        (
            r#"[{"mesh":0,"children":[0]}]"#,
            "node 0 is its own ancestor",
        ),
        (
            r#"[{"mesh":0,"children":[1,2]},{"children":[2]},{"mesh":0}]"#,
            "more than one parent",
        ),
    ] {
        let g = gltf(d, "cyc", nodes, mat);
        let out = d.join("out");
        let _ = std::fs::remove_dir_all(&out);
        let (ok, err) = render(&g, &cam, &out, "chair", 20);
        assert!(!ok, "{nodes}");
        assert!(
            err.contains(want) && err.trim().lines().count() == 1,
            "{nodes}: {err}"
        );
        assert!(err.contains("cyc.gltf"), "{err}");
    }
    let (ok, err) = render(
        &gltf(d, "ok", r#"[{"mesh":0}]"#, mat),
        &cam,
        &d.join("ok_out"),
        "chair",
        20,
    );
    assert!(ok, "{err}");
}

#[test]
fn missing_textures_warn_once_and_render_with_the_material_color() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cam = camera(d);
    // Two materials naming an absent Windows path (two spellings: one warning each), one naming
    // a file that lies beside the model, under another folder and in another case.
    image::RgbImage::from_pixel(2, 2, image::Rgb([0, 255, 0]))
        .save(d.join("Wood.png"))
        .unwrap();
    std::fs::write(
        d.join("m.mtl"),
        "newmtl a\nKd 1 0 0\nmap_Kd C:/Documents and Settings/me/Gone.jpg\n\
         newmtl b\nKd 1 0 0\nmap_Kd C:\\Documents and Settings\\me\\Gone.jpg\n\
         newmtl c\nKd 0 0 1\nmap_Kd D:\\textures\\wood.PNG\n",
    )
    .unwrap();
    std::fs::write(
        d.join("m.obj"),
        "mtllib m.mtl\nv -1 -1 3\nv 0 -1 3\nv -1 0 3\nv 0 0 3\nv 1 0 3\nv 0 1 3\nv 1 1 3\n\
         vt 0 0\nvt 1 0\nvt 0 1\n\
         usemtl a\nf 1/1 2/2 3/3\nusemtl b\nf 2/1 4/2 3/3\nusemtl c\nf 4/1 5/2 6/3\nf 5/1 7/2 6/3\n",
    )
    .unwrap();
    let out = d.join("out");
    let (ok, err) = render(&d.join("m.obj"), &cam, &out, "table", 30);
    assert!(ok, "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 2, "one per missing texture path: {err}");
    assert!(
        warnings
            .iter()
            .all(|w| w.contains("Gone.jpg") && w.contains("Kd")),
        "{err}"
    );
    let rgb = image::open(out.join("rgb.png")).unwrap().to_rgb8();
    let px: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    // Kd red where the texture is gone, the found wood texture (green) elsewhere.
    assert!(px.contains(&[255, 0, 0]), "no Kd-colored pixel");
    assert!(
        px.contains(&[0, 255, 0]),
        "the texture beside the model was not used"
    );
    assert!(
        !px.contains(&[0, 0, 255]),
        "material c should show its texture, not Kd"
    );
    // A glTF image that cannot be read: the base color, one warning.
    let mat = r#","materials":[{"pbrMetallicRoughness":{"baseColorFactor":[1,1,1,1],"baseColorTexture":{"index":0}}}],
"textures":[{"source":0}],"images":[{"uri":"C:/models/missing.png"}]"#;
    let g = gltf(d, "tex", r#"[{"mesh":0}]"#, mat);
    let out = d.join("gout");
    let (ok, err) = render(&g, &cam, &out, "table", 30);
    assert!(ok, "{err}");
    assert_eq!(
        err.lines().filter(|l| l.starts_with("warning:")).count(),
        1,
        "{err}"
    );
    assert!(err.contains("missing.png"), "{err}");
    let rgb = image::open(out.join("rgb.png")).unwrap().to_rgb8();
    assert!(
        rgb.pixels().any(|p| p.0 == [255, 255, 255]),
        "base color not used"
    );
}

#[test]
fn ply_headers_claiming_more_than_the_file_holds_are_refused_before_allocating() {
    for (body, what) in [
        (
            "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_string(),
            "1000000000000 vertex",
        ),
        (
            "ply\nformat ascii 1.0\nelement face 99999999999\nproperty list uchar int vertex_indices\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n".to_string(),
            "99999999999 face",
        ),
    ] {
        let t = Instant::now();
        let e = format!("{:#}", cssc::formats::ply::parse(body.as_bytes()).unwrap_err());
        assert!(e.contains(what) && e.contains("bytes follow the header"), "{e}");
        assert!(t.elapsed() < Duration::from_millis(500));
    }
}

#[test]
fn the_same_input_gives_a_byte_identical_completion() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let mut outs = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("run{k}"));
        let mut args = vec!["complete"];
        args.extend(input.args());
        args.extend(["-o", s(&out), "--planner", "u5", "--max-views", "2"]);
        let (ok, _, err) = cssc(&args);
        assert!(ok, "{err}");
        outs.push(std::fs::read(out.join("completed.ply")).unwrap());
    }
    assert!(outs[0].len() > 1000);
    assert!(outs[0] == outs[1], "two runs of the same input differ");
}

/// Inputs `tests/fuzz.rs` found that crashed a reader: each is now refused with an error.
#[test]
fn fuzz_crashes_stay_fixed() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    let dir = tempfile::tempdir().unwrap();
    // GLB chunk length near 2^31: the gltf crate allocated it (aborting the process).
    let e = format!(
        "{:#}",
        cssc::mesh::Mesh::load_gltf(&data.join("crash_glb.glb"), 1).unwrap_err()
    );
    assert!(
        e.contains("GLB: a chunk") || e.contains("GLB: the header"),
        "{e}"
    );
    // gltf-json indexed an empty list while validating (a panic).
    assert!(cssc::mesh::Mesh::load_gltf(&data.join("crash_gltf.gltf"), 1).is_err());
    // tobj unwrapped a two-value Kd (a panic).
    std::fs::copy(data.join("crash_mtl.mtl"), dir.path().join("m.mtl")).unwrap();
    std::fs::write(
        dir.path().join("m.obj"),
        "mtllib m.mtl\nv 0 0 1\nv 1 0 1\nv 0 1 1\nusemtl Skin\nf 1 2 3\n",
    )
    .unwrap();
    let e = format!(
        "{:#}",
        cssc::mesh::Mesh::load_obj(&dir.path().join("m.obj"), 1).unwrap_err()
    );
    assert!(e.contains("m.obj") && e.contains("malformed"), "{e}");
    // From the command line: one error line, no panic message.
    let cam = camera(dir.path());
    let (ok, err) = render(
        &dir.path().join("m.obj"),
        &cam,
        &dir.path().join("out"),
        "1",
        20,
    );
    assert!(!ok);
    assert!(
        err.trim().lines().count() == 1 && err.contains("malformed") && !err.contains("panicked"),
        "{err}"
    );
}

/// `.npy` headers and shapes that claim more than the file holds (npyz allocated the header
/// length it read: found by `tests/fuzz.rs`) are refused before allocating.
#[test]
fn npy_lengths_beyond_the_file_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.npy");
    let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
    v2.extend_from_slice(&0x7380_0000u32.to_le_bytes());
    v2.extend_from_slice(b"{'descr': '<f4'");
    std::fs::write(&p, &v2).unwrap();
    let e = format!("{:#}", cssc::formats::npy::read(&p).unwrap_err());
    assert!(e.contains("header claims"), "{e}");
    let head = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000, 1000000), }";
    let mut v1 = b"\x93NUMPY\x01\x00".to_vec();
    let pad = 64 - (10 + head.len() + 1) % 64;
    let text = format!("{head}{}\n", " ".repeat(pad));
    v1.extend_from_slice(&(text.len() as u16).to_le_bytes());
    v1.extend_from_slice(text.as_bytes());
    v1.extend_from_slice(&[0u8; 16]);
    std::fs::write(&p, &v1).unwrap();
    let e = format!("{:#}", cssc::formats::npy::read(&p).unwrap_err());
    assert!(e.contains("needs more data"), "{e}");
}

/// `complete` on a GPU that holds too little: one line naming the shortage, exit 1, and no
/// output folder left behind (nothing partial).
#[test]
fn gpu_out_of_memory_is_one_line_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let out = dir.path().join("out");
    let mut args = vec!["complete"];
    args.extend(input.args());
    args.extend(["-o", s(&out), "--max-views", "2"]);
    let (ok, _, err) = common::cssc_env(&args, &[("CSSC_GPU_MEMORY", "48M")]);
    assert!(!ok);
    let last: Vec<&str> = err.lines().filter(|l| l.starts_with("error")).collect();
    assert_eq!(last.len(), 1, "{err}");
    assert!(
        last[0].starts_with("error: GPU out of memory")
            && last[0].contains("CSSC_GPU_MEMORY=48 MiB"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.join("completed.ply").exists());
    let left: Vec<_> = common::names(dir.path())
        .into_iter()
        .filter(|n| n.starts_with("out") || n.starts_with(".out"))
        .collect();
    assert!(left.is_empty() || left == ["out"], "{left:?}");
    if out.exists() {
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
    }
    let (ok, _, err) = common::cssc_env(&["info"], &[("CSSC_GPU_MEMORY", "lots")]);
    assert!(
        !ok && err.contains("CSSC_GPU_MEMORY=\"lots\" is not a size"),
        "{err}"
    );
}

/// Inputs whose points do not fit one storage binding go in bands and chunks: with the binding
/// capped at 4 MiB the 640x480 input (4.7 MiB of points) is back-projected in two bands and the
/// cloud grows over several chunks, and the completion is byte-identical to one binding's.
#[test]
fn chunked_completion_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let mut outs = Vec::new();
    for cap in [None, Some("4M")] {
        let out = dir.path().join(format!("run{}", outs.len()));
        let mut args = vec!["complete"];
        args.extend(input.args());
        // greedy: the agent's input (20 views x 16 channels at 64^2, 5 MiB) is one tensor
        args.extend(["-o", s(&out), "--stages", "classical", "--max-views", "3"]);
        args.extend(["--planner", "greedy"]);
        let env: Vec<(&str, &str)> = cap.map(|c| ("CSSC_MAX_BINDING", c)).into_iter().collect();
        let (ok, _, err) = common::cssc_env(&args, &env);
        assert!(ok, "{err}");
        outs.push(std::fs::read(out.join("completed.ply")).unwrap());
    }
    assert!(outs[0].len() > (4 << 20) + 1000, "{}", outs[0].len());
    assert!(outs[0] == outs[1], "the chunked completion differs");
}

/// Images past the size limit are refused from the PNG header (before the pixels are decoded),
/// naming the limit; so are cameras.
#[test]
fn oversized_images_are_refused_naming_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let wide = dir.path().join("wide.png");
    let img = cssc::formats::png::RgbImage {
        width: 9000,
        height: 2,
        data: vec![[9, 9, 9]; 18000],
    };
    cssc::formats::png::write_rgb(&wide, &img).unwrap();
    let mut args = vec!["complete"];
    args.extend(input.args());
    args[2] = s(&wide);
    let out = dir.path().join("out");
    args.extend(["-o", s(&out)]);
    let (ok, _, err) = cssc(&args);
    assert!(!ok);
    assert!(
        err.contains("wide.png: a 9000x2 image exceeds the 8192x8192 image limit"),
        "{err}"
    );
    let mut cam = cssc::camera::Camera::load(&input.camera).unwrap();
    cam.width = 9000;
    cam.save(&input.camera).unwrap();
    let mut args = vec!["complete"];
    args.extend(input.args());
    args.extend(["-o", s(&out)]);
    let (ok, _, err) = cssc(&args);
    assert!(
        !ok && err.contains("9000x480 exceeds the 8192x8192 image limit"),
        "{err}"
    );
}
