//! Training data: the scenes of a `cssc dataset` folder, their fixed splits, the caches that
//! spare epochs any rendering, and a background loader.
//!
//! How it works: a scene's split is a hash of its folder name (1 in 10 test, 1 in 10
//! validation, the rest train), so it never depends on how many scenes there are or on a
//! training seed. [`Dataset::prepare`] writes, per scene and size, under `DIR/cache/<size>/`:
//! `volume.safetensors` (the flipped TSDF of the noisy input depth on SSCNet's box, the
//! labelled occupancy of `P0` and the SSCNet ground truth of `gt.ply`, both at a quarter of its
//! resolution) and one
//! `views/aNN.safetensors` per view sampled around `v0` (the splat of `P0`, back-projected
//! from the noisy input with its given labels, and the ground-truth maps with the share of
//! pixels whose surface lies inside the input's frustum, which is all the completion is
//! judged on). [`Dataset::prepare_guide`] adds `guide/aNN.safetensors`: `Dc, Sc` of the
//! trained volume net's `Vc` at each view, tagged with a hash of its weights so that new
//! weights rebuild them. Samples then read only these files; [`Loader`] builds batches on a
//! thread of its own so that the device never waits on files.

use crate::camera::Camera;
use crate::complete::config::Config;
use crate::complete::learned::LearnedVolume;
use crate::complete::stages::VolumeCompleter;
use crate::formats::tensors::{self, Array, Stored};
use crate::formats::{ply, png};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inputs::{crop, View};
use crate::nets::volume::VolumeConfig;
use crate::nets::Size;
use crate::render::splat::{splat_cloud, Footprint};
pub use crate::scene::dataset::SceneInput;
use crate::volume::project::project;
use crate::volume::Grid;
use anyhow::{bail, Context, Result};
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;

/// The version of the per-scene caches (the content of their `complete` marker); caches of
/// another version are rebuilt. 2: `volume.safetensors` holds the evidence codes.
const CACHE_VERSION: &[u8] = b"2";

/// Views sampled around `v0` per scene.
pub const VIEWS: usize = 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn of(name: &str) -> Split {
        match fnv(name.as_bytes()) % 10 {
            0 => Split::Test,
            1 => Split::Val,
            _ => Split::Train,
        }
    }
}

/// FNV-1a, 64 bits.
pub fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    pub dir: PathBuf,
    pub split: Split,
    /// The input's depth noise (m) and dropout share.
    pub noise: (f32, f32),
    /// The room's extent (floor plan x in [0, x], z in [0, z], ceiling at y), where
    /// `scene.json` gives it.
    pub room: Option<glam::Vec3>,
}

/// A dataset folder at one size.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub size: Size,
    pub scenes: Vec<Scene>,
    /// Resolution of the views (the size's step resolution).
    pub view: (usize, usize),
    pub volume: VolumeConfig,
    /// The projection's far plane (m).
    pub far: f32,
}

/// The volume net's training pair.
pub struct VolumeSample {
    pub grid: Grid,
    pub tsdf: Vec<f32>,
    /// SSCNet labels at a quarter of the grid's resolution.
    pub labels: Vec<u8>,
    /// The labelled occupancy of `P0` at that resolution
    /// ([`crate::nets::volume::evidence_codes`]).
    pub evidence: Vec<u8>,
}

/// Ground-truth maps of a view.
#[derive(Clone, Debug)]
pub struct Target {
    pub depth: Vec<f32>,
    pub rgb: Vec<[u8; 3]>,
    pub label: Vec<u8>,
    /// 1 where the pixel's surface lies inside the input's frustum (0.1..6 m).
    pub inside: Vec<u8>,
}

impl Target {
    pub fn crop(&self, width: usize, r: (usize, usize, usize, usize), flip: bool) -> Target {
        Target {
            depth: crop(&self.depth, width, 1, r, flip),
            rgb: crop(&self.rgb, width, 1, r, flip),
            label: crop(&self.label, width, 1, r, flip),
            inside: crop(&self.inside, width, 1, r, flip),
        }
    }

    /// What the inpainting should give pixel `i`: the surface's label where it lies inside
    /// the input's frustum, else empty (nothing to fill).
    pub fn fill_label(&self, i: usize) -> u8 {
        if self.inside[i] == 1 && self.depth[i] > 0.0 {
            self.label[i]
        } else {
            0
        }
    }
}

/// One view around `v0`: its camera, the maps the inpainting nets see, the targets.
pub struct ViewSample {
    pub camera: Camera,
    pub view: View,
    pub gt: Target,
}

fn cams_around(dir: &Path) -> Result<Vec<Camera>> {
    (1..=VIEWS)
        .map(|k| Camera::load(&dir.join(format!("around/a{k:02}_camera.json"))))
        .collect()
}

impl Dataset {
    /// The built scenes of `root` (those with `scene.json`), for nets of `size`.
    pub fn open(root: &Path, size: Size) -> Result<Self> {
        let cfg = Config::of(size);
        let mut scenes = Vec::new();
        for (name, dir) in crate::scene::dataset::built_scenes(root)? {
            let meta: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir.join("scene.json"))?)
                    .with_context(|| format!("{}: bad scene.json", dir.display()))?;
            let f = |k: &str| meta[k].as_f64().unwrap_or(0.0) as f32;
            scenes.push(Scene {
                split: Split::of(&name),
                noise: (f("depth_noise"), f("dropout")),
                room: serde_json::from_value::<[f32; 3]>(meta["room_size"].clone())
                    .ok()
                    .map(glam::Vec3::from_array),
                name,
                dir,
            });
        }
        if scenes.is_empty() {
            bail!(
                "{}: no scenes (build them with `cssc dataset --config {} -o {}`)",
                root.display(),
                size.name(),
                root.display()
            );
        }
        let c = Camera::load(&scenes[0].dir.join("around/a01_camera.json"))?;
        let view = (cfg.step.width as usize, cfg.step.height as usize);
        if (c.width as usize, c.height as usize) != view {
            bail!(
                "{}: views are {}x{} but {} nets train on {}x{} (rebuild with `cssc dataset --config {}`)",
                root.display(),
                c.width,
                c.height,
                size.name(),
                view.0,
                view.1,
                size.name()
            );
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            size,
            scenes,
            view,
            volume: VolumeConfig::new(size),
            far: cfg.far,
        })
    }

    /// The completion config the dataset's views and volumes are made for: `paper`'s for
    /// paper nets, `tiny`'s otherwise.
    pub fn config(&self) -> Config {
        Config::of(self.size)
    }

    /// Indices of the scenes of a split.
    pub fn split(&self, s: Split) -> Vec<usize> {
        (0..self.scenes.len())
            .filter(|&i| self.scenes[i].split == s)
            .collect()
    }

    pub fn cache(&self, i: usize) -> PathBuf {
        self.root
            .join("cache")
            .join(self.size.name())
            .join(&self.scenes[i].name)
    }

    /// Build the caches that do not depend on a trained net (kept where present);
    /// `progress(done, total)` after each scene.
    pub fn prepare(&self, ctx: &GpuContext, mut progress: impl FnMut(usize, usize)) -> Result<()> {
        for i in 0..self.scenes.len() {
            let c = self.cache(i);
            let done = std::fs::read(c.join("complete")).ok();
            if done.as_deref() != Some(CACHE_VERSION) {
                self.prepare_scene(ctx, i)
                    .with_context(|| format!("caching {}", self.scenes[i].name))?;
                crate::atomic::write(&c.join("complete"), CACHE_VERSION)?;
            }
            progress(i + 1, self.scenes.len());
        }
        Ok(())
    }

    fn prepare_scene(&self, ctx: &GpuContext, i: usize) -> Result<()> {
        let s = &self.scenes[i];
        let out = self.cache(i);
        crate::atomic::ensure_dir(&out.join("views"))?;
        let inp = SceneInput::read(ctx, &s.dir, self.far)?;
        // the volume pair
        let (grid, tsdf) =
            LearnedVolume::input(&self.volume, ctx, &inp.p0, &inp.depth, &inp.camera)?;
        let gt = ply::read(&s.dir.join("gt.ply"))?;
        let labels = LearnedVolume::ground_truth(ctx, &gt, &grid)?;
        let evidence = LearnedVolume::evidence(ctx, &inp.p0, &grid)?;
        let d = self.volume.input;
        tensors::write(
            &out.join("volume.safetensors"),
            &[
                ("tsdf", d.to_vec(), Array::F32(&tsdf)),
                ("labels", d.map(|x| x / 4).to_vec(), Array::U8(&labels)),
                ("evidence", d.map(|x| x / 4).to_vec(), Array::U8(&evidence)),
            ],
            &[("grid", serde_json::to_string(&grid)?)],
        )?;
        // the views around v0
        let cams = cams_around(&s.dir)?;
        let splats = splat_cloud(ctx, &inp.p0, &cams, &Footprint::default())?;
        let (w, h) = self.view;
        for (k, (cam, sp)) in cams.iter().zip(&splats).enumerate() {
            let stem = s.dir.join(format!("around/a{:02}", k + 1));
            let gd = png::read_depth(
                &stem.with_file_name(format!("a{:02}_depth.png", k + 1)),
                1000.0,
            )?;
            let grgb = png::read_rgb(&stem.with_file_name(format!("a{:02}_rgb.png", k + 1)))?;
            let glab = png::read_label(&stem.with_file_name(format!("a{:02}_label.png", k + 1)))?;
            let inside = inside_input(cam, &gd.data, &inp.camera);
            let hw = vec![h, w];
            tensors::write(
                &out.join(format!("views/a{:02}.safetensors", k + 1)),
                &[
                    ("splat_depth", hw.clone(), Array::F32(&sp.depth)),
                    (
                        "splat_rgb",
                        vec![h, w, 3],
                        Array::U8(bytemuck::cast_slice(&sp.rgb)),
                    ),
                    ("splat_label", hw.clone(), Array::U8(&sp.label)),
                    ("gt_depth", hw.clone(), Array::F32(&gd.data)),
                    (
                        "gt_rgb",
                        vec![h, w, 3],
                        Array::U8(bytemuck::cast_slice(&grgb.data)),
                    ),
                    ("gt_label", hw.clone(), Array::U8(&glab.data)),
                    ("inside", hw, Array::U8(&inside)),
                ],
                &[],
            )?;
        }
        Ok(())
    }

    /// Build (or rebuild, where they came from other weights) the `Dc, Sc` caches of every
    /// scene with `vol`; `tag` names the weights.
    pub fn prepare_guide(
        &self,
        ctx: &GpuContext,
        vol: &LearnedVolume,
        tag: &str,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<()> {
        // the guidance is `Vc` as the pipeline projects it (fused, the net relabelling with
        // the classes the observed volume has; before: the net's output grid)
        let tag = format!("pipeline grid, shown classes {tag}");
        for i in 0..self.scenes.len() {
            let marker = self.cache(i).join("guide/tag");
            if std::fs::read_to_string(&marker).ok().as_deref() != Some(tag.as_str()) {
                self.prepare_scene_guide(ctx, i, vol)
                    .with_context(|| format!("guidance of {}", self.scenes[i].name))?;
                crate::atomic::write(&marker, tag.as_bytes())?;
            }
            progress(i + 1, self.scenes.len());
        }
        Ok(())
    }

    fn prepare_scene_guide(&self, ctx: &GpuContext, i: usize, vol: &LearnedVolume) -> Result<()> {
        let out = self.cache(i).join("guide");
        crate::atomic::ensure_dir(&out)?;
        // `Vc` as `cssc complete` has it: on the config's grid (fused where that is finer)
        let inp = SceneInput::read(ctx, &self.scenes[i].dir, self.far)?;
        let grid = crate::complete::stages::volume_grid(&self.config(), &inp.p0, &inp.camera)?;
        let gv = vol.complete(ctx, &inp.p0, &inp.depth, &inp.camera, &grid)?;
        let cams = cams_around(&self.scenes[i].dir)?;
        let maps = project(ctx, &gv, &cams, self.far)?.read(ctx)?;
        let (w, h) = self.view;
        for (k, m) in maps.iter().enumerate() {
            let sc: Vec<u8> = m
                .seg
                .iter()
                .map(|p| (p.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect();
            tensors::write(
                &out.join(format!("a{:02}.safetensors", k + 1)),
                &[
                    ("dc", vec![h, w], Array::F32(&m.depth)),
                    ("sc", vec![h, w, CHANNELS], Array::U8(&sc)),
                ],
                &[],
            )?;
        }
        Ok(())
    }

    pub fn volume_sample(&self, i: usize) -> Result<VolumeSample> {
        let f = Stored::read(&self.cache(i).join("volume.safetensors"))?;
        let grid: Grid = serde_json::from_str(
            f.meta()?
                .get("grid")
                .context("volume cache without its grid")?,
        )?;
        Ok(VolumeSample {
            grid,
            tsdf: f.f32("tsdf")?.1,
            labels: f.u8("labels")?.1,
            evidence: f.u8("evidence")?.1,
        })
    }

    /// The camera of view `k` (0-based) of scene `i`.
    pub fn camera(&self, i: usize, k: usize) -> Result<Camera> {
        Camera::load(
            &self.scenes[i]
                .dir
                .join(format!("around/a{:02}_camera.json", k + 1)),
        )
    }

    /// View `k` (0-based) of scene `i`; without `guide` its `Dc` is the far plane and `Sc` 0.
    pub fn view_sample(&self, i: usize, k: usize, guide: bool) -> Result<ViewSample> {
        let c = self.cache(i);
        let f = Stored::read(&c.join(format!("views/a{:02}.safetensors", k + 1)))?;
        let (w, h) = self.view;
        let n = w * h;
        let rgb = |name: &str| -> Result<Vec<[u8; 3]>> {
            Ok(bytemuck::cast_slice(&f.u8(name)?.1).to_vec())
        };
        let (dc, sc) = if guide {
            let g = Stored::read(&c.join(format!("guide/a{:02}.safetensors", k + 1)))
                .context("no volume guidance cached: train the volume net first")?;
            let sc = g.u8("sc")?.1.iter().map(|&q| q as f32 / 255.0).collect();
            (g.f32("dc")?.1, sc)
        } else {
            (vec![self.far; n], vec![0.0; n * CHANNELS])
        };
        let view = View {
            width: w,
            height: h,
            depth: f.f32("splat_depth")?.1,
            rgb: rgb("splat_rgb")?,
            label: f.u8("splat_label")?.1,
            dc,
            sc,
            far: self.far,
        };
        let gt = Target {
            depth: f.f32("gt_depth")?.1,
            rgb: rgb("gt_rgb")?,
            label: f.u8("gt_label")?.1,
            inside: f.u8("inside")?.1,
        };
        if view.depth.len() != n || gt.depth.len() != n {
            bail!("{}: cache of another resolution", c.display());
        }
        Ok(ViewSample {
            camera: self.camera(i, k)?,
            view,
            gt,
        })
    }

    /// Pixel counts per class over every fourth view of the train split: of the ground-truth
    /// labels (class 0 = no surface), and of what the inpainting should give the holes of the
    /// splat ([`Target::fill_label`]).
    pub fn class_counts(&self) -> Result<([u64; CHANNELS], [u64; CHANNELS])> {
        let (mut seg, mut fill) = ([0u64; CHANNELS], [0u64; CHANNELS]);
        let bin = |l: u8| (l as usize).min(CHANNELS - 1);
        for i in self.split(Split::Train) {
            for k in (0..VIEWS).step_by(4) {
                let s = self.view_sample(i, k, false)?;
                for p in 0..s.gt.label.len() {
                    seg[bin(s.gt.label[p])] += 1;
                    if s.view.is_hole(p) {
                        fill[bin(s.gt.fill_label(p))] += 1;
                    }
                }
            }
        }
        Ok((seg, fill))
    }
}

/// Per pixel of `cam` with depth `depth` (0 = none): 1 where its surface point lies inside
/// `input`'s frustum between 0.1 and 6 m (the rule that cuts `gt.ply`).
pub fn inside_input(cam: &Camera, depth: &[f32], input: &Camera) -> Vec<u8> {
    let to_world = cam.world_from_camera;
    let to_input = input.camera_from_world();
    (0..depth.len())
        .map(|i| {
            let z = depth[i];
            if z <= 0.0 {
                return 0;
            }
            let (u, v) = (
                (i % cam.width as usize) as f32 + 0.5,
                (i / cam.width as usize) as f32 + 0.5,
            );
            let p = Vec3::new((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z);
            let q = to_input.transform_point3(to_world.transform_point3(p));
            let (iu, iv) = (
                input.fx * q.x / q.z + input.cx,
                input.fy * q.y / q.z + input.cy,
            );
            (q.z >= 0.1
                && q.z <= 6.0
                && iu >= 0.0
                && iv >= 0.0
                && iu < input.width as f32
                && iv < input.height as f32) as u8
        })
        .collect()
}

/// Class weights from pixel counts: the square root of median-frequency balancing over the
/// classes present, within [0.25, 4] (0 for absent classes).
pub fn class_weights(counts: &[u64]) -> Vec<f32> {
    let mut present: Vec<u64> = counts.iter().copied().filter(|&c| c > 0).collect();
    present.sort_unstable();
    let median = present.get(present.len() / 2).copied().unwrap_or(1) as f32;
    counts
        .iter()
        .map(|&c| {
            if c == 0 {
                0.0
            } else {
                (median / c as f32).sqrt().clamp(0.25, 4.0)
            }
        })
        .collect()
}

/// Batches made on a thread of their own, in step order: `make(step)` for each step of
/// `steps`, at most `depth` ahead.
pub struct Loader<T> {
    rx: Receiver<Result<T>>,
    _thread: JoinHandle<()>,
}

impl<T: Send + 'static> Loader<T> {
    pub fn spawn(
        steps: std::ops::Range<u64>,
        depth: usize,
        make: impl Fn(u64) -> Result<T> + Send + 'static,
    ) -> Self {
        let (tx, rx) = sync_channel(depth.max(1));
        let thread = std::thread::spawn(move || {
            for s in steps {
                if tx.send(make(s)).is_err() {
                    return;
                }
            }
        });
        Loader {
            rx,
            _thread: thread,
        }
    }

    pub fn next(&self) -> Result<T> {
        self.rx.recv().context("the data loader stopped")?
    }
}
