//! `cssc dataset`: generated rooms with everything the method learns and is judged on. Per
//! scene folder `scene_NNNN/`: `scene.json` (room size, placed objects with source and license,
//! input camera), `scene_file.json` (the room as a scene file `cssc render` reads), the input
//! view (`input_rgb.png`, optionally under other lighting, `input_depth.png` with optional
//! Gaussian noise and dropout, `input_label.png`, `camera.json`), `gt.ply` (Poisson-disk surface samples
//! cut to the input frustum between 0.1 m and 6 m) and `gt_2cm.ply` (voxel down-sampled), and the
//! ground-truth maps of the 20 action views (`views/cNN_*.png`, scene frame of the back-projected
//! input) and of 20 views sampled around `v0` (`around/aNN_*.png` + `aNN_camera.json`).
//! `dataset.json` records the options; `manifest.jsonl` lists the scenes for `cssc batch`
//! (with their labels and ground truth). Deterministic for a seed; a scene is written into a temporary folder and renamed when
//! complete, so an interrupted run resumes where it stopped.

use super::lighting;
use super::room;
use super::sh3f;
use crate::atomic;
use crate::camera::{Camera, Intrinsics, SceneFrame};
use crate::cloud::PointCloud;
use crate::formats::{ply, png};
use crate::gpu::GpuContext;
use crate::mesh::Mesh;
use crate::render::backproject::{backproject, RgbdInput};
use crate::render::raster::GpuMesh;
use crate::render::ViewMaps;
use crate::rng::Rng;
use anyhow::{bail, Context, Result};
use glam::Vec3;
use serde_json::json;
use std::path::Path;

/// The input of a scene folder: noisy depth (beyond `far` dropped), color, given labels,
/// camera, and `P0`.
pub struct SceneInput {
    pub rgb: png::RgbImage,
    pub depth: png::DepthImage,
    pub label: png::LabelImage,
    pub camera: Camera,
    pub p0: PointCloud,
}

impl SceneInput {
    pub fn read(ctx: &GpuContext, dir: &Path, far: f32) -> Result<Self> {
        let rgb = png::read_rgb(&dir.join("input_rgb.png"))?;
        let mut depth = png::read_depth(&dir.join("input_depth.png"), 1000.0)?;
        for d in &mut depth.data {
            if *d > far {
                *d = 0.0;
            }
        }
        let label = png::read_label(&dir.join("input_label.png"))?;
        let camera = Camera::load(&dir.join("camera.json"))?;
        let p0 = backproject(
            ctx,
            &RgbdInput {
                depth: &depth,
                rgb: Some(&rgb),
                label: Some(&label),
                mask: None,
            },
            &camera,
        )?;
        if p0.is_empty() {
            bail!("{}: the input has no valid depth", dir.display());
        }
        Ok(SceneInput {
            rgb,
            depth,
            label,
            camera,
            p0,
        })
    }
}

/// Options of one dataset build.
pub struct Options {
    pub scenes: usize,
    pub seed: u64,
    /// Surface samples per scene before the frustum cut.
    pub gt_points: usize,
    /// Size of the view maps (action and sampled views).
    pub views: Intrinsics,
    /// Gaussian depth noise (m, standard deviation) and the share of dropped depth pixels.
    pub depth_noise: f32,
    pub dropout: f32,
    /// Input eye height range (m; the default 1.3-1.7).
    pub eye_height: [f32; 2],
    /// Other lighting of the input color, 0 (none, albedo) to 1 ([`lighting`]).
    pub lighting: f32,
    /// Use the Debian furniture libraries when installed.
    pub real_furniture: bool,
}

fn write_maps(dir: &Path, stem: &str, m: &ViewMaps) -> Result<()> {
    png::write_rgb(&dir.join(format!("{stem}_rgb.png")), &m.rgb_image())?;
    png::write_depth(&dir.join(format!("{stem}_depth.png")), &m.depth_image())?;
    png::write_label(&dir.join(format!("{stem}_label.png")), &m.label_image())
}

/// Keep one point per `cell`-sized voxel (the first in order).
pub fn voxel_downsample(c: &PointCloud, cell: f32) -> PointCloud {
    let mut seen = std::collections::HashSet::new();
    let mut out = PointCloud::with_capacity(c.len());
    for i in 0..c.len() {
        let k = c.positions[i].map(|v| (v / cell).floor() as i64);
        if seen.insert(k) {
            out.push(c.positions[i], c.colors[i], c.labels[i]);
        }
    }
    out
}

fn build_scene(
    ctx: &GpuContext,
    dir: &Path,
    index: usize,
    opts: &Options,
    library: &[sh3f::Entry],
) -> Result<()> {
    let seed = opts.seed.wrapping_mul(1_000_003).wrapping_add(index as u64);
    let r = room::generate(seed, library)?;
    let mut rng = Rng::new(seed ^ 0xD1CE);
    let eye = Vec3::new(
        rng.range(0.3, 0.7) * r.size.x,
        rng.range(opts.eye_height[0], opts.eye_height[1]),
        r.size.z - rng.range(0.2, 0.5),
    );
    let target = Vec3::new(
        rng.range(0.3, 0.7) * r.size.x,
        rng.range(0.5, 1.0),
        r.size.z * rng.range(0.1, 0.4),
    );
    let cam = Camera::look_at(eye, target, Vec3::Y, Intrinsics::default_input())?;
    let g = GpuMesh::upload(ctx, &r.mesh)?;
    let input = g.render(ctx, &cam, 6.0)?;
    let clean = input.depth_image();
    let mut noisy = clean.clone();
    for d in &mut noisy.data {
        if *d > 0.0 {
            if rng.uniform() < opts.dropout {
                *d = 0.0;
            } else if opts.depth_noise > 0.0 {
                *d = (*d + opts.depth_noise * rng.normal()).max(0.0);
            }
        }
    }
    let mut rgb = input.rgb_image();
    lighting::relight(&mut rgb, &clean, &cam, r.size, opts.lighting, seed);
    png::write_rgb(&dir.join("input_rgb.png"), &rgb)?;
    png::write_depth(&dir.join("input_depth.png"), &noisy)?;
    png::write_label(&dir.join("input_label.png"), &input.label_image())?;
    png::write_label_preview(&dir.join("input_label_preview.png"), &input.label_image())?;
    cam.save(&dir.join("camera.json"))?;
    let gt = frustum_samples(&r.mesh, &cam, opts.gt_points, seed);
    ply::write(&dir.join("gt.ply"), &gt)?;
    ply::write(&dir.join("gt_2cm.ply"), &voxel_downsample(&gt, 0.02))?;
    // Action views in the scene frame the method derives from the (clean) back-projected input.
    let p0 = backproject(
        ctx,
        &RgbdInput {
            depth: &clean,
            rgb: Some(&input.rgb_image()),
            label: Some(&input.label_image()),
            mask: None,
        },
        &cam,
    )?;
    let (centre, _) = p0
        .bounding_sphere()
        .context("the input view sees nothing")?;
    let frame = SceneFrame::new(centre, cam.position());
    let views = dir.join("views");
    atomic::ensure_dir(&views)?;
    for (k, c) in frame.action_cameras(opts.views).iter().enumerate() {
        write_maps(&views, &format!("c{:02}", k + 1), &g.render(ctx, c, 10.0)?)?;
    }
    // 20 views around v0 (moved up to 0.5 m, looking at the same target).
    let around = dir.join("around");
    atomic::ensure_dir(&around)?;
    for k in 0..20 {
        let e = eye
            + Vec3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.3, 0.3),
                rng.range(-0.5, 0.3),
            );
        let c = Camera::look_at(e, target, Vec3::Y, opts.views)?;
        write_maps(
            &around,
            &format!("a{:02}", k + 1),
            &g.render(ctx, &c, 10.0)?,
        )?;
        c.save(&around.join(format!("a{:02}_camera.json", k + 1)))?;
    }
    let meta = json!({
        "index": index,
        "seed": seed,
        "room_size": r.size.to_array(),
        "camera": {"eye": eye.to_array(), "target": target.to_array()},
        "depth_noise": opts.depth_noise,
        "dropout": opts.dropout,
        "lighting": opts.lighting,
        "gt_points": gt.len(),
        "objects": r.objects.iter().map(|o| json!({
            "label": o.label, "class": crate::labels::NAMES[o.label as usize], "source": o.source,
            "license": o.license, "min": o.min.to_array(), "max": o.max.to_array()})).collect::<Vec<_>>(),
    });
    let file = r.to_scene_json(Some((eye, target)));
    atomic::write(
        &dir.join("scene_file.json"),
        serde_json::to_string_pretty(&file)?.as_bytes(),
    )?;
    // scene.json last: its presence marks the scene complete.
    atomic::write(
        &dir.join("scene.json"),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )
}

/// Poisson-disk surface samples of `mesh` (about `n` over the whole mesh) inside `cam`'s
/// frustum between 0.1 and 6 m.
pub fn frustum_samples(mesh: &Mesh, cam: &Camera, n: usize, seed: u64) -> PointCloud {
    mesh.sample_poisson(n, seed).0.frustum_cut(cam, 0.1, 6.0)
}

/// The built scene folders of a dataset (`scene_*` holding `scene.json`), sorted by name.
pub fn built_scenes(root: &Path) -> Result<Vec<(String, std::path::PathBuf)>> {
    let mut v = Vec::new();
    let entries = std::fs::read_dir(root)
        .with_context(|| format!("{}: cannot read the dataset folder", root.display()))?;
    for e in entries {
        let dir = e?.path();
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("")
            .to_string();
        if name.starts_with("scene_") && dir.join("scene.json").is_file() {
            v.push((name, dir));
        }
    }
    v.sort();
    Ok(v)
}

/// Build (or resume) a dataset in `out`; `progress(k, n, name, built)` after each scene.
pub fn build(
    ctx: &GpuContext,
    out: &Path,
    opts: &Options,
    mut progress: impl FnMut(usize, usize, &str, bool),
) -> Result<usize> {
    atomic::ensure_dir(out)?;
    let mut library = Vec::new();
    if opts.real_furniture {
        for lib in sh3f::debian_libraries() {
            library.extend(sh3f::catalog(&lib)?);
        }
    }
    let mut built = 0;
    for k in 0..opts.scenes {
        let name = format!("scene_{k:04}");
        let done = out.join(&name);
        if done.join("scene.json").is_file() {
            progress(k + 1, opts.scenes, &name, false);
            continue;
        }
        let tmp = out.join(format!(".{name}.partial"));
        let _ = std::fs::remove_dir_all(&tmp);
        atomic::ensure_dir(&tmp)?;
        build_scene(ctx, &tmp, k, opts, &library).with_context(|| name.clone())?;
        let _ = std::fs::remove_dir_all(&done);
        std::fs::rename(&tmp, &done)
            .with_context(|| format!("{}: cannot move into place", done.display()))?;
        built += 1;
        progress(k + 1, opts.scenes, &name, true);
    }
    let meta = json!({
        "seed": opts.seed,
        "scenes": opts.scenes,
        "gt_points": opts.gt_points,
        "views": {"width": opts.views.width, "height": opts.views.height, "fx": opts.views.fx},
        "depth_noise": opts.depth_noise,
        "dropout": opts.dropout,
        "eye_height": opts.eye_height,
        "lighting": opts.lighting,
        "real_furniture": opts.real_furniture && !library.is_empty(),
        "real_share": if library.is_empty() { 0.0 } else { room::REAL_SHARE },
    });
    // A `cssc batch` manifest of the scenes (ground truth folders included).
    let manifest: String = (0..opts.scenes)
        .map(|k| {
            let n = format!("scene_{k:04}");
            json!({"id": n, "rgb": format!("{n}/input_rgb.png"), "depth": format!("{n}/input_depth.png"),
                "label": format!("{n}/input_label.png"), "camera": format!("{n}/camera.json"), "gt": n})
            .to_string()
                + "\n"
        })
        .collect();
    atomic::write(&out.join("manifest.jsonl"), manifest.as_bytes())?;
    atomic::write(
        &out.join("dataset.json"),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )?;
    Ok(built)
}

/// A picture of the first `n` scenes of a built dataset: per row the input color, depth, labels,
/// and the ground-truth cloud splatted at the action view c05 (tiles of 320x240).
pub fn montage(ctx: &GpuContext, out: &Path, n: usize, path: &Path) -> Result<()> {
    use crate::render::splat::{splat_cloud, Footprint};
    let (tw, th) = (320usize, 240usize);
    let mut rows: Vec<crate::plot::TileRow> = Vec::new();
    for k in 0..n {
        let d = out.join(format!("scene_{k:04}"));
        if !d.join("scene.json").is_file() {
            break;
        }
        let SceneInput {
            rgb,
            depth,
            label,
            camera: cam,
            p0,
        } = SceneInput::read(ctx, &d, f32::INFINITY)?;
        let gt = ply::read(&d.join("gt.ply"))?;
        let (centre, _) = p0.bounding_sphere().context("empty input")?;
        let view = SceneFrame::new(centre, cam.position()).action_cameras(Intrinsics {
            width: 640,
            height: 480,
            fx: crate::camera::DEFAULT_F,
            fy: crate::camera::DEFAULT_F,
            cx: 320.0,
            cy: 240.0,
        })[4];
        let gt_view = splat_cloud(ctx, &gt, &[view], &Footprint::default())?.remove(0);
        let half = |w: usize, f: &dyn Fn(usize) -> [u8; 3]| -> Vec<[u8; 3]> {
            (0..tw * th)
                .map(|i| f((i / tw) * 2 * w + (i % tw) * 2))
                .collect()
        };
        let name = d
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().to_string());
        rows.push((
            name,
            vec![
                half(640, &|i| rgb.data[i]),
                half(640, &|i| {
                    let z = depth.data[i];
                    let g = if z > 0.0 {
                        (255.0 * (1.0 - z / 6.0)).clamp(20.0, 255.0) as u8
                    } else {
                        0
                    };
                    [g, g, g]
                }),
                half(640, &|i| crate::labels::color(label.data[i])),
                half(640, &|i| gt_view.rgb[i]),
            ],
        ));
    }
    let columns = [
        "INPUT COLOR",
        "INPUT DEPTH",
        "INPUT LABELS",
        "GROUND TRUTH FROM C05",
    ];
    crate::plot::tile_grid(&columns, &rows, tw, th).save(path)
}
