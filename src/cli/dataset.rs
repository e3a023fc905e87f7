//! `cssc dataset`: generated rooms with input views, ground-truth clouds and view maps.

use anyhow::{bail, Result};
use cssc::camera::action_intrinsics;
use cssc::complete::config::Config;
use cssc::gpu::GpuContext;
use cssc::scene::dataset::{self, Options};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Number of scenes.
    #[arg(long, default_value_t = 50)]
    scenes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder (an interrupted build resumes).
    #[arg(short, long)]
    out: PathBuf,
    /// Surface samples per scene before the frustum cut (the seed: about 800,000).
    #[arg(long, default_value_t = 800_000)]
    gt_points: usize,
    /// The views (action views and views around v0) at this config's step resolution (tiny:
    /// 320x240, paper: 640x480): what `cssc train` and `cssc complete --gt-dir` read.
    #[arg(long, value_enum, conflicts_with = "view_size")]
    config: Option<cssc::nets::Size>,
    /// Square view maps of this edge instead (the input camera's field of view).
    #[arg(long, default_value_t = 224)]
    view_size: u32,
    /// Gaussian depth noise of the input (m).
    #[arg(long, default_value_t = 0.0)]
    depth_noise: f32,
    /// Share of input depth pixels dropped.
    #[arg(long, default_value_t = 0.0)]
    dropout: f32,
    /// Input eye height range in m, `LO,HI` (rooms are 2.5-3.0 m high).
    #[arg(long, value_delimiter = ',', default_values_t = [1.3, 1.7])]
    eye_height: Vec<f32>,
    /// Other lighting of the input color, 0 (none: the renderer's albedo) to 1: a point light
    /// under the ceiling with Lambertian shading and falloff, a colour cast and an exposure per
    /// scene (to test on rooms rendered differently).
    #[arg(long, default_value_t = 0.0)]
    lighting: f32,
    /// Only procedural furniture (no Sweet Home 3D models).
    #[arg(long)]
    procedural_only: bool,
    /// Also write a picture of the first four scenes here (input color, depth, labels, and the
    /// ground-truth cloud seen from action view c05).
    #[arg(long)]
    montage: Option<PathBuf>,
}

pub fn run(a: DatasetArgs) -> Result<()> {
    if !((0.0..1.0).contains(&a.depth_noise) && (0.0..1.0).contains(&a.dropout)) {
        bail!("--depth-noise must be in [0, 1) m and --dropout in [0, 1)");
    }
    let &[lo, hi] = a.eye_height.as_slice() else {
        bail!("--eye-height takes two heights, LO,HI (m)");
    };
    if !(0.3..=2.4).contains(&lo) || !(0.3..=2.4).contains(&hi) || lo > hi {
        bail!(
            "--eye-height must be LO,HI with 0.3 <= LO <= HI <= 2.4 m (rooms are 2.5-3.0 m high)"
        );
    }
    if !(0.0..=1.0).contains(&a.lighting) {
        bail!("--lighting must be in [0, 1]");
    }
    if a.view_size == 0 || a.view_size > 4096 {
        bail!("--view-size must be in 1..=4096");
    }
    let ctx = GpuContext::shared()?;
    let opts = Options {
        scenes: a.scenes,
        seed: a.seed,
        gt_points: a.gt_points,
        views: match a.config {
            Some(c) => Config::of(c).step,
            None => action_intrinsics(a.view_size),
        },
        depth_noise: a.depth_noise,
        dropout: a.dropout,
        eye_height: [lo, hi],
        lighting: a.lighting,
        real_furniture: !a.procedural_only,
    };
    let t0 = Instant::now();
    let built = dataset::build(ctx, &a.out, &opts, |k, n, name, built| {
        let what = if built { "built" } else { "kept" };
        eprintln!(
            "[{k}/{n}] {name} {what} ({:.1} s)",
            t0.elapsed().as_secs_f64()
        );
    })?;
    if let Some(m) = &a.montage {
        dataset::montage(ctx, &a.out, 4, m)?;
        eprintln!("montage in {}", m.display());
    }
    println!(
        "{built} scenes built, {} kept, in {} ({:.1} s)",
        a.scenes - built,
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
