//! Mutation fuzzing of every reader, on stable Rust: seed files the project writes itself, mutated
//! (bit flips, interesting bytes, huge and negative numbers spliced in, chunks deleted, repeated
//! or inserted, truncation, splices between seeds), each fed to the reader through a file. A
//! reader may refuse an input with an error; it must not panic, take over 1 s, or ask for more
//! than 1 GiB at once (this binary's allocator refuses such requests while a reader runs, which
//! aborts). A failing input is saved as `target/tmp/fuzz/<reader>.last`; after an abort, rerun with
//! `FUZZ_ONLY=<reader> FUZZ_TRACE=1` (the stream is deterministic): every input is then saved
//! before it is read, and the trace names the last one. Inputs are written under `/dev/shm`
//! where there is one.
//!
//! CI runs a short pass (`FUZZ_ITERS`, default 1000 inputs per reader); the long run is
//! `FUZZ_ITERS=1000000 cargo test --release --test fuzz -- --nocapture` (counts per reader).

mod common;
use cssc::camera::{Camera, Intrinsics};
use cssc::cloud::PointCloud;
use cssc::formats::{npy, ply, png};
use cssc::rng::Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Largest single allocation a reader may make while armed.
const MAX_ALLOC: usize = 1 << 30;
static ARMED: AtomicBool = AtomicBool::new(false);

struct Limited;

unsafe impl GlobalAlloc for Limited {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if l.size() > MAX_ALLOC && ARMED.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if l.size() > MAX_ALLOC && ARMED.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        System.alloc_zeroed(l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if n > MAX_ALLOC && ARMED.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static ALLOC: Limited = Limited;

const NUMBERS: [&[u8]; 10] = [
    b"0",
    b"-1",
    b"4294967295",
    b"1000000000000",
    b"99999999999999999999",
    b"nan",
    b"inf",
    b"1e308",
    b"-2147483648",
    b"65536",
];

/// One mutation of `seeds[k]` (1 to 4 edits).
fn mutate(rng: &mut Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let pick = |rng: &mut Rng, n: usize| (rng.next_u64() % n.max(1) as u64) as usize;
    let mut d = seeds[pick(rng, seeds.len())].clone();
    for _ in 0..1 + pick(rng, 4) {
        let n = d.len();
        match pick(rng, 9) {
            0 if n > 0 => {
                let i = pick(rng, n);
                d[i] ^= 1 << pick(rng, 8);
            }
            1 if n > 0 => {
                let i = pick(rng, n);
                d[i] = [0u8, 1, 0x7f, 0x80, 0xff, b'9', b'-', b'\n', b' ', b'"'][pick(rng, 10)];
            }
            2 => {
                let i = pick(rng, n + 1);
                let num = NUMBERS[pick(rng, NUMBERS.len())];
                let len = pick(rng, 12).min(n - i);
                d.splice(i..i + len, num.iter().copied());
            }
            3 if n > 0 => {
                let i = pick(rng, n);
                let len = 1 + pick(rng, (n - i).min(64));
                d.drain(i..i + len);
            }
            4 if n > 0 => {
                let i = pick(rng, n);
                let len = 1 + pick(rng, (n - i).min(256));
                let chunk: Vec<u8> = d[i..i + len].to_vec();
                let at = pick(rng, n + 1);
                for _ in 0..1 + pick(rng, 4) {
                    d.splice(at..at, chunk.iter().copied());
                }
            }
            5 => {
                let i = pick(rng, n + 1);
                let bytes: Vec<u8> = (0..1 + pick(rng, 16))
                    .map(|_| rng.next_u64() as u8)
                    .collect();
                d.splice(i..i, bytes);
            }
            6 if n > 0 => d.truncate(pick(rng, n)),
            7 => {
                let other = &seeds[pick(rng, seeds.len())];
                if !other.is_empty() && n > 0 {
                    let (i, j) = (pick(rng, n), pick(rng, other.len()));
                    d.truncate(i);
                    d.extend_from_slice(&other[j..]);
                }
            }
            _ if n >= 4 => {
                // a 32-bit little-endian field set to a huge value
                let i = pick(rng, n - 3);
                let v = [u32::MAX, 0x7fff_ffff, 1 << 30, 0][pick(rng, 4)];
                d[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    d
}

/// A reader: reads the file and says whether it accepted it.
type Reader<'a> = Box<dyn Fn(&Path) -> anyhow::Result<()> + 'a>;

/// A reader under test: its name, the file name its input is written to, seeds, and the call.
struct Target<'a> {
    name: &'static str,
    file: &'static str,
    seeds: Vec<Vec<u8>>,
    read: Reader<'a>,
}

fn dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `iters` mutated inputs through `t`; (inputs, refused with an error).
fn run(t: &Target, iters: usize, seed: u64) -> (usize, usize) {
    let trace = std::env::var_os("FUZZ_TRACE").is_some();
    let shm = Path::new("/dev/shm");
    let work = if shm.is_dir() {
        shm.join(format!("cssc-fuzz-{}", std::process::id()))
            .join(t.name)
    } else {
        dir().join(t.name)
    };
    std::fs::create_dir_all(&work).unwrap();
    let input = work.join(t.file);
    let last = dir().join(format!("{}.last", t.name));
    let mut rng = Rng::new(seed);
    let mut refused = 0;
    // the seeds themselves must be read
    for s in &t.seeds {
        std::fs::write(&input, s).unwrap();
        (t.read)(&input).unwrap_or_else(|e| panic!("{}: a seed is refused: {e:#}", t.name));
    }
    for k in 0..iters {
        let data = mutate(&mut rng, &t.seeds);
        std::fs::write(&input, &data).unwrap();
        if trace {
            eprintln!("{} input {k}: {} bytes", t.name, data.len());
            std::fs::write(&last, &data).unwrap();
        }
        let t0 = Instant::now();
        ARMED.store(true, Ordering::Relaxed);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (t.read)(&input)));
        ARMED.store(false, Ordering::Relaxed);
        let took = t0.elapsed();
        if r.is_err() || took >= Duration::from_secs(1) {
            std::fs::write(&last, &data).unwrap();
        }
        match r {
            Err(_) => panic!(
                "{}: input {k} panicked the reader (saved in {})",
                t.name,
                last.display()
            ),
            Ok(Err(_)) => refused += 1,
            Ok(Ok(())) => {}
        }
        assert!(
            took < Duration::from_secs(1),
            "{}: input {k} took {took:?} (saved in {})",
            t.name,
            last.display()
        );
    }
    if work.starts_with(shm) {
        let _ = std::fs::remove_dir_all(&work);
    }
    (iters, refused)
}

fn small_cloud() -> PointCloud {
    let mut rng = Rng::new(1);
    let n = 20;
    PointCloud {
        positions: (0..n)
            .map(|_| {
                [
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(1.0, 3.0),
                ]
            })
            .collect(),
        colors: (0..n).map(|i| [i as u8, 2 * i as u8, 3]).collect(),
        labels: (0..n).map(|i| (i % 12) as u8).collect(),
        has_labels: true,
        ..Default::default()
    }
}

fn file(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

/// Seeds written by the project's own writers, in a scratch folder.
fn targets(ctx: &'static cssc::gpu::GpuContext) -> Vec<Target<'static>> {
    let s = dir().join("seeds");
    std::fs::create_dir_all(&s).unwrap();
    let cloud = small_cloud();
    ply::write(&s.join("c.ply"), &cloud).unwrap();
    let mut ascii = String::from("ply\nformat ascii 1.0\ncomment seed\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar label\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n");
    ascii += "0 0 1 255 0 0 3\n1 0 1 0 255 0 4\n0 1 2 0 0 255 5\n3 0 1 2\n";
    npy::write(
        &s.join("a.npy"),
        &[2, 3, 4],
        &(0..24).map(|i| i as f32).collect::<Vec<_>>(),
    )
    .unwrap();
    let (w, h) = (6u32, 4u32);
    let n = (w * h) as usize;
    png::write_rgb(
        &s.join("rgb.png"),
        &png::RgbImage {
            width: w,
            height: h,
            data: (0..n).map(|i| [i as u8, 9, 200]).collect(),
        },
    )
    .unwrap();
    png::write_depth(
        &s.join("d.png"),
        &png::DepthImage {
            width: w,
            height: h,
            data: (0..n).map(|i| 0.5 + i as f32 * 0.1).collect(),
        },
    )
    .unwrap();
    png::write_label(
        &s.join("l.png"),
        &png::LabelImage {
            width: w,
            height: h,
            data: (0..n).map(|i| (i % 12) as u8).collect(),
        },
    )
    .unwrap();
    Intrinsics::centred(64, 48, 50.0)
        .with_pose(glam::Mat4::from_translation(glam::Vec3::new(0.1, 0.2, 0.3)))
        .save(&s.join("cam.json"))
        .unwrap();
    let grid = r#"{"origin":[-1.5,0.0,0.5],"voxel_size":0.08,"dims":[60,36,60]}"#;
    let obj = "mtllib m.mtl\nv -1 -1 3\nv 1 -1 3\nv 1 1 3\nv -1 1 3\nvt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nvn 0 0 1\nusemtl skin\nf 1/1/1 2/2/1 3/3/1 4/4/1\n";
    let mtl = "newmtl skin\nKd 0.5 0.25 0.75\nmap_Kd tex.png\n";
    let tex = s.join("rgb.png");
    let tex2 = tex.clone();
    let (gltf, glb) = gltf_seeds();
    let sh3f = sh3f_seed(obj, mtl);
    let net_init = cssc::nn::module::Init::new(ctx, 0);
    let net = cssc::nn::layers::Linear::new(&net_init.sub("fc"), 3, 2, true).unwrap();
    cssc::nn::checkpoint::save(ctx, &s.join("w.safetensors"), &net, &[("net", "fc")], None)
        .unwrap();
    let scene =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo_room.json")).unwrap();
    vec![
        Target {
            name: "ply",
            file: "c.ply",
            seeds: vec![file(&s.join("c.ply")), ascii.into_bytes()],
            read: Box::new(|p| ply::read(p).map(|_| ())),
        },
        Target {
            name: "npy",
            file: "a.npy",
            seeds: vec![file(&s.join("a.npy"))],
            read: Box::new(|p| npy::read(p).map(|_| ())),
        },
        Target {
            name: "png_rgb",
            file: "rgb.png",
            seeds: vec![file(&s.join("rgb.png"))],
            read: Box::new(|p| png::read_rgb(p).map(|_| ())),
        },
        Target {
            name: "png_depth",
            file: "d.png",
            seeds: vec![file(&s.join("d.png"))],
            read: Box::new(|p| png::read_depth(p, 1000.0).map(|_| ())),
        },
        Target {
            name: "png_label",
            file: "l.png",
            seeds: vec![file(&s.join("l.png"))],
            read: Box::new(|p| png::read_label(p).map(|_| ())),
        },
        Target {
            name: "camera_json",
            file: "cam.json",
            seeds: vec![file(&s.join("cam.json"))],
            read: Box::new(|p| Camera::load(p).map(|_| ())),
        },
        Target {
            name: "scene_json",
            file: "scene.json",
            seeds: vec![scene],
            read: Box::new(|p| {
                let text = String::from_utf8(std::fs::read(p)?)?;
                cssc::scene::analytic::BoxScene::from_json(&text, "fuzz").map(|_| ())
            }),
        },
        Target {
            name: "grid_json",
            file: "grid.json",
            seeds: vec![grid.as_bytes().to_vec()],
            read: Box::new(|p| cssc::volume::Grid::load(p).map(|_| ())),
        },
        Target {
            name: "obj",
            file: "m.obj",
            seeds: vec![obj.as_bytes().to_vec()],
            read: Box::new(move |p| {
                std::fs::write(p.with_file_name("m.mtl"), mtl)?;
                if !p.with_file_name("tex.png").is_file() {
                    std::fs::copy(&tex, p.with_file_name("tex.png"))?;
                }
                cssc::mesh::Mesh::load_obj(p, 3).map(|_| ())
            }),
        },
        Target {
            name: "mtl",
            file: "m.mtl",
            seeds: vec![mtl.as_bytes().to_vec()],
            read: Box::new(move |p| {
                let o = p.with_file_name("m.obj");
                std::fs::write(&o, obj)?;
                if !p.with_file_name("tex.png").is_file() {
                    std::fs::copy(&tex2, p.with_file_name("tex.png"))?;
                }
                cssc::mesh::Mesh::load_obj(&o, 3).map(|_| ())
            }),
        },
        Target {
            name: "gltf",
            file: "m.gltf",
            seeds: vec![gltf],
            read: Box::new(|p| cssc::mesh::Mesh::load_gltf(p, 3).map(|_| ())),
        },
        Target {
            name: "glb",
            file: "m.glb",
            seeds: vec![glb],
            read: Box::new(|p| cssc::mesh::Mesh::load_gltf(p, 3).map(|_| ())),
        },
        Target {
            name: "sh3f",
            file: "lib.sh3f",
            seeds: vec![sh3f],
            read: Box::new(|p| {
                for e in cssc::scene::sh3f::catalog(p)? {
                    cssc::scene::sh3f::load(&e)?;
                }
                Ok(())
            }),
        },
        Target {
            name: "safetensors",
            file: "w.safetensors",
            seeds: vec![file(&s.join("w.safetensors"))],
            read: Box::new(move |p| {
                cssc::nn::checkpoint::load(ctx, p, &net, &[("net", "fc")], None).map(|_| ())
            }),
        },
    ]
}

/// A one-triangle glTF with an embedded buffer, and the same as GLB.
fn gltf_seeds() -> (Vec<u8>, Vec<u8>) {
    let mut bin = Vec::new();
    for v in [[-1.0f32, -1.0, 3.0], [1.0, -1.0, 3.0], [0.0, 1.0, 3.0]] {
        for x in v {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let json = |buffer: String| {
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0,"children":[1]}},{{"mesh":0,"translation":[0,0,1]}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"material":0}}]}}],
"materials":[{{"pbrMetallicRoughness":{{"baseColorFactor":[1.0,0.5,0.0,1.0]}}}}],
"buffers":[{buffer}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[-1,-1,3],"max":[1,1,3]}},
{{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#
        )
    };
    let gltf = json(format!(
        r#"{{"byteLength":{},"uri":"data:application/octet-stream;base64,{}"}}"#,
        bin.len(),
        common::b64(&bin)
    ));
    let glb = common::glb(&json(format!(r#"{{"byteLength":{}}}"#, bin.len())), &bin);
    (gltf.into_bytes(), glb)
}

/// A Sweet Home 3D library with one model (stored, so mutations reach the entries' bytes).
fn sh3f_seed(obj: &str, mtl: &str) -> Vec<u8> {
    use std::io::Write;
    let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opt =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    z.start_file("PluginFurnitureCatalog.properties", opt)
        .unwrap();
    z.write_all(
        b"id=fuzz\nname=Fuzz\nlicense=CC0\nid#1=chair\nname#1=Chair\ncategory#1=Chairs\nmodel#1=/chair/m.obj\nwidth#1=50\ndepth#1=50\nheight#1=90\ncreator#1=cssc\n",
    )
    .unwrap();
    z.start_file("chair/m.obj", opt).unwrap();
    z.write_all(obj.as_bytes()).unwrap();
    z.start_file("chair/m.mtl", opt).unwrap();
    z.write_all(mtl.replace("map_Kd tex.png\n", "").as_bytes())
        .unwrap();
    z.finish().unwrap().into_inner()
}

#[test]
fn every_reader_survives_mutated_inputs() {
    let iters: usize = std::env::var("FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let ctx = common::ctx();
    // Missing textures in mutated materials are expected; their warnings would flood the log.
    cssc::set_quiet(true);
    // Panics of the parsing crates are caught by the loaders and turned into errors; their
    // messages are noise here. Every panic of our own code is reported as usual.
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !info
            .location()
            .is_some_and(|l| l.file().contains(".cargo/registry"))
        {
            default(info)
        }
    }));
    let mut report = Vec::new();
    let only = std::env::var("FUZZ_ONLY").ok();
    for (k, t) in targets(ctx).iter().enumerate() {
        if only.as_deref().is_some_and(|o| o != t.name) {
            continue;
        }
        let t0 = Instant::now();
        let (n, refused) = run(t, iters, 1000 + k as u64);
        report.push(format!(
            "{:<12} {n:>8} inputs, {refused:>8} refused with an error, {:>7.1} s",
            t.name,
            t0.elapsed().as_secs_f64()
        ));
    }
    eprintln!("{}", report.join("\n"));
}
