//! `cssc splat` and `cssc backproject`: between point clouds and images.

use super::rgbd::{Frame, RgbdArgs};
use anyhow::{bail, Result};
use cssc::atomic;
use cssc::camera::Camera;
use cssc::formats::{ply, png};
use cssc::gpu::GpuContext;
use cssc::render::{backproject, splat, splat_cpu, ViewMaps};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct SplatArgs {
    /// Point cloud (PLY, ascii or binary).
    points: PathBuf,
    /// Camera JSON (SPEC.md).
    #[arg(long)]
    camera: PathBuf,
    /// Output directory.
    #[arg(short, long)]
    out: PathBuf,
    /// Square footprint of N x N pixels per point; 1 = exactly pixel (floor(u), floor(v)).
    /// Without it, points get a density-adaptive footprint (docs/method.md).
    #[arg(long)]
    point_size: Option<u32>,
    /// World cell edge (m) of the adaptive footprint's density estimate.
    #[arg(long, default_value_t = 0.05)]
    cell: f32,
    /// Use the CPU reference instead of the GPU.
    #[arg(long)]
    cpu: bool,
}

pub fn splat(a: SplatArgs) -> Result<()> {
    let cloud = ply::read(&a.points)?;
    let cam = Camera::load(&a.camera)?;
    let fp = match a.point_size {
        Some(0) => bail!("--point-size must be at least 1"),
        Some(s) if s > 64 => bail!("--point-size {s} is larger than 64"),
        Some(s) => splat::Footprint::Square(s),
        None => {
            if !(a.cell.is_finite() && a.cell > 0.0) {
                bail!("--cell must be a positive length in meters");
            }
            splat::Footprint::Adaptive(splat::Adaptive {
                cell: a.cell,
                ..Default::default()
            })
        }
    };
    let t = Instant::now();
    let maps = if a.cpu {
        splat_cpu::splat(&cloud, &[cam], &fp).remove(0)
    } else {
        let ctx = GpuContext::shared()?;
        splat::splat_cloud(ctx, &cloud, &[cam], &fp)?.remove(0)
    };
    let ms = t.elapsed().as_secs_f64() * 1e3;
    write_maps(&a.out, &maps, true)?;
    println!(
        "splatted {} points into {}x{}: {} hole pixels ({:.1}%), {ms:.1} ms",
        cloud.len(),
        cam.width,
        cam.height,
        maps.hole_count(),
        100.0 * maps.hole_count() as f64 / cam.pixels() as f64
    );
    Ok(())
}

/// Write rgb.png, depth.png, label.png (+ label_preview.png) and, with `holes`, hole.png.
pub fn write_maps(dir: &std::path::Path, m: &ViewMaps, holes: bool) -> Result<()> {
    atomic::ensure_dir(dir)?;
    png::write_rgb(&dir.join("rgb.png"), &m.rgb_image())?;
    png::write_depth(&dir.join("depth.png"), &m.depth_image())?;
    png::write_label(&dir.join("label.png"), &m.label_image())?;
    png::write_label_preview(&dir.join("label_preview.png"), &m.label_image())?;
    if holes {
        png::write_gray(&dir.join("hole.png"), m.width, m.height, m.hole_mask())?;
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct BackprojectArgs {
    #[command(flatten)]
    input: RgbdArgs,
    /// Output PLY (binary little-endian).
    #[arg(short, long)]
    out: PathBuf,
    /// Use the CPU reference instead of the GPU.
    #[arg(long)]
    cpu: bool,
}

pub fn backproject(a: BackprojectArgs) -> Result<()> {
    // every pixel with a depth becomes a point: no flying-pixel filter here
    let Frame {
        rgb,
        depth,
        label,
        camera: cam,
        ..
    } = a.input.load_keeping(true)?;
    let inp = backproject::RgbdInput {
        depth: &depth,
        rgb: Some(&rgb),
        label: label.as_ref(),
        mask: None,
    };
    let t = Instant::now();
    let cloud = if a.cpu {
        cssc::render::backproject_cpu::backproject(&inp, &cam)?
    } else {
        backproject::backproject(GpuContext::shared()?, &inp, &cam)?
    };
    let ms = t.elapsed().as_secs_f64() * 1e3;
    if cloud.is_empty() {
        bail!(
            "{}: no pixel has a valid depth; nothing to write",
            a.input.depth.display()
        );
    }
    ply::write(&a.out, &cloud)?;
    println!(
        "back-projected {} points to {} in {ms:.1} ms",
        cloud.len(),
        a.out.display()
    );
    Ok(())
}
