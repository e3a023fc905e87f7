//! Shared test helpers: the GPU context, the `cssc` binary, interrupting it, the demo room's
//! input files, relative errors, the crate's seeded generator, random clouds, cameras.
#![allow(dead_code)]

use cssc::camera::{Camera, Intrinsics};
use cssc::cloud::PointCloud;
use cssc::formats::png;
use cssc::gpu::GpuContext;
pub use cssc::rng::Rng;
use cssc::scene::analytic;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// The process-wide GPU context (lavapipe in CI).
pub fn ctx() -> &'static GpuContext {
    GpuContext::shared().unwrap()
}

/// Run the `cssc` binary: (success, stdout, stderr).
pub fn cssc(args: &[&str]) -> (bool, String, String) {
    cssc_env(args, &[])
}

/// [`cssc`] with extra environment variables.
pub fn cssc_env(args: &[&str], env: &[(&str, &str)]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cssc"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A scratch folder `name` under the test target's temporary folder, emptied.
pub fn fresh(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Standard base64 with padding (for glTF data URIs).
pub fn b64(data: &[u8]) -> String {
    const T: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            s.push(if k <= c.len() {
                T[(n >> (18 - 6 * k) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    s
}

/// A GLB file of glTF `json` and one binary chunk `bin` (each padded to 4 bytes).
pub fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let mut glb = Vec::new();
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&((12 + 8 + j.len() + 8 + b.len()) as u32).to_le_bytes());
    glb.extend_from_slice(&(j.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&j);
    glb.extend_from_slice(&(b.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&b);
    glb
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A JSON file the command under test wrote.
pub fn read_json(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Relative L2 error of `a` against the reference `b` (the lengths must agree).
pub fn rel_l2(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let num: f64 = a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den.max(1e-30)).sqrt()
}

/// Paths of one RGB-D input written by [`write_demo_input`].
pub struct InputFiles {
    pub rgb: PathBuf,
    pub depth: PathBuf,
    pub label: PathBuf,
    pub camera: PathBuf,
}

impl InputFiles {
    /// `--rgb R --depth D --label L --camera C`.
    pub fn args(&self) -> Vec<&str> {
        vec![
            "--rgb",
            s(&self.rgb),
            "--depth",
            s(&self.depth),
            "--label",
            s(&self.label),
            "--camera",
            s(&self.camera),
        ]
    }
}

/// The demo room's input view (6 m far plane, like `cssc demo`) as files in `dir`.
pub fn write_demo_input(dir: &Path) -> InputFiles {
    let (cam, m) = analytic::demo_view(6.0);
    let f = InputFiles {
        rgb: dir.join("rgb.png"),
        depth: dir.join("depth.png"),
        label: dir.join("label.png"),
        camera: dir.join("cam.json"),
    };
    png::write_rgb(&f.rgb, &m.rgb_image()).unwrap();
    png::write_depth(&f.depth, &m.depth_image()).unwrap();
    png::write_label(&f.label, &m.label_image()).unwrap();
    cam.save(&f.camera).unwrap();
    f
}
use glam::{Mat4, Vec3};

/// `n` points spread in front of (and some behind) a camera at the origin looking down +z.
pub fn random_cloud(rng: &mut Rng, n: usize) -> PointCloud {
    let mut c = PointCloud::with_capacity(n);
    for _ in 0..n {
        let z = rng.range(-0.5, 6.0);
        let p = [rng.range(-3.0, 3.0), rng.range(-2.5, 2.5), z];
        let col = [
            rng.below(256) as u8,
            rng.below(256) as u8,
            rng.below(256) as u8,
        ];
        c.push(p, col, rng.below(12) as u8);
    }
    c
}

/// The default 640x480 camera at the origin (OpenCV axes = world axes).
pub fn origin_camera() -> Camera {
    Camera::default_at(Mat4::IDENTITY)
}

/// A small camera looking at the origin from `eye`.
pub fn small_camera(eye: Vec3, w: u32, h: u32) -> Camera {
    let intr = Intrinsics::centred(w, h, w as f32 * 0.8);
    Camera::look_at(eye, Vec3::new(0.0, 0.0, 2.5), Vec3::Y, intr).unwrap()
}

/// Fraction of pixels covered in either map where both agree exactly (depth bits, color,
/// label); 1.0 when both are empty.
pub fn agreement(a: &cssc::render::ViewMaps, b: &cssc::render::ViewMaps) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height));
    let covered: Vec<usize> = (0..a.depth.len())
        .filter(|&i| !a.is_hole(i) || !b.is_hole(i))
        .collect();
    if covered.is_empty() {
        return 1.0;
    }
    let same = covered
        .iter()
        .filter(|&&i| {
            a.depth[i].to_bits() == b.depth[i].to_bits()
                && a.rgb[i] == b.rgb[i]
                && a.label[i] == b.label[i]
        })
        .count();
    if std::env::var("CSSC_TEST_VERBOSE").is_ok() {
        eprintln!("agreement {same}/{}", covered.len());
    }
    same as f64 / covered.len() as f64
}

/// Wait until `ready()`, then send `signal` (`-INT`, `-TERM`) and reap the child, which must not
/// report success; what it wrote to pipes it was given comes back. `None` if it ended before
/// it was ready.
pub fn interrupt_when(mut child: Child, signal: &str, ready: impl Fn() -> bool) -> Option<Output> {
    let t = Instant::now();
    while !ready() {
        if child.try_wait().unwrap().is_some() {
            return None;
        }
        assert!(t.elapsed() < Duration::from_secs(300), "never got ready");
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    assert!(
        !out.status.success(),
        "the interrupted command reported success"
    );
    Some(out)
}

/// The names of the entries of `dir`.
pub fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect()
}

/// Debian's headless Chromium, when it is installed (`chromium`, WebGL through SwiftShader);
/// `None`, saying why, where it is not, unless `CSSC_REQUIRE_CHROMIUM=1` (CI) makes that a
/// failure.
pub fn chromium() -> Option<PathBuf> {
    for c in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(c).is_file() {
            return Some(PathBuf::from(c));
        }
    }
    if std::env::var("CSSC_REQUIRE_CHROMIUM").as_deref() == Ok("1") {
        panic!("CSSC_REQUIRE_CHROMIUM=1 but no chromium is installed");
    }
    eprintln!("skipped: no chromium here (apt-get install chromium)");
    None
}

/// Run headless Chromium on `url` in a `w` x `h` window with `args`; its stdout.
pub fn chromium_run(url: &str, (w, h): (u32, u32), args: &[&str]) -> Option<String> {
    let bin = chromium()?;
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--virtual-time-budget=30000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--window-size={w},{h}"))
        .args(args)
        .arg(url)
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "chromium failed on {url}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The page's DOM after its scripts ran.
pub fn chromium_dom(url: &str, window: (u32, u32)) -> Option<String> {
    chromium_run(url, window, &["--dump-dom"])
}

/// What a cssc page's `#selftest` found (src/html/viewer.js).
pub fn selftest(page: &Path, window: (u32, u32)) -> Option<serde_json::Value> {
    let dom = chromium_dom(&format!("file://{}#selftest", page.display()), window)?;
    let start = dom
        .rfind("<pre id=\"selftest\">")
        .unwrap_or_else(|| panic!("{}: no selftest result in\n{dom}", page.display()));
    let text = &dom[start + 19..];
    let text = &text[..text.find("</pre>").unwrap()];
    let text = text
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&amp;", "&");
    Some(serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}")))
}

/// `cssc benchmark --data DATA -o OUT --rows ROWS` as arguments.
pub fn benchmark_args<'a>(data: &'a Path, out: &'a Path, rows: &'a str) -> [&'a str; 7] {
    ["benchmark", "--data", s(data), "-o", s(out), "--rows", rows]
}

/// A small `cssc dataset` in `fresh(name)`: 2 rooms (seed 4), 16x16 view maps, 30,000
/// ground-truth samples: what the benchmark's tests run on.
pub fn small_rooms(name: &str) -> PathBuf {
    let data = fresh(name);
    let (ok, _, err) = cssc(&[
        "dataset",
        "--scenes",
        "2",
        "--seed",
        "4",
        "--view-size",
        "16",
        "--gt-points",
        "30000",
        "-o",
        s(&data),
    ]);
    assert!(ok, "{err}");
    data
}
