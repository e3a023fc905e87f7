//! `cssc voxelize` and `cssc project`: the volume path driven from files.

use anyhow::{bail, Context, Result};
use cssc::atomic;
use cssc::camera::Camera;
use cssc::formats::{npy, ply, png};
use cssc::gpu::GpuContext;
use cssc::labels;
use cssc::render::backproject::{backproject, RgbdInput};
use cssc::volume::{project, tsdf, voxelize, Grid};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct VoxelizeArgs {
    /// Labeled point cloud (PLY); not used with --tsdf.
    points: Option<PathBuf>,
    /// Grid JSON ({"origin":[x,y,z],"voxel_size":s,"dims":[X,Y,Z]}); with --tsdf optional.
    #[arg(long)]
    grid: Option<PathBuf>,
    /// Output: occupancy (1 = occupied) [X][Y][Z], or with --tsdf the flipped TSDF.
    #[arg(short, long)]
    out: PathBuf,
    /// Also write the majority label per voxel [X][Y][Z].
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Also write empty probabilities 1 - occupancy (the projection layer's V).
    #[arg(long)]
    empty: Option<PathBuf>,
    /// Also write one-hot logits [X][Y][Z][12] (10 for the voxel's label, 0 elsewhere).
    #[arg(long)]
    logits: Option<PathBuf>,
    /// Also write SSCNet's ground-truth labels at 1/F resolution (F = --factor).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Downsampling factor for --gt.
    #[arg(long, default_value_t = 4)]
    factor: u32,
    /// SSCNet's flipped-TSDF input encoding of --depth seen by --camera.
    #[arg(long, requires_all = ["depth", "camera"])]
    tsdf: bool,
    /// 16-bit depth PNG (millimeters) for --tsdf.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Camera JSON for --tsdf.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Where --tsdf writes the SSCNet grid it placed (when --grid is not given).
    #[arg(long, default_value = "grid.json")]
    grid_out: PathBuf,
    /// Depth units per meter.
    #[arg(long, default_value_t = 1000.0)]
    depth_scale: f32,
}

pub fn voxelize(a: VoxelizeArgs) -> Result<()> {
    let ctx = GpuContext::shared()?;
    if a.tsdf {
        let cam = Camera::load(a.camera.as_deref().unwrap())?;
        let dpath = a.depth.as_deref().unwrap();
        let depth = png::read_depth(dpath, a.depth_scale)?;
        let grid = match &a.grid {
            Some(g) => Grid::load(g)?,
            None => {
                let inp = RgbdInput {
                    depth: &depth,
                    rgb: None,
                    label: None,
                    mask: None,
                };
                let pts =
                    backproject(ctx, &inp, &cam).with_context(|| dpath.display().to_string())?;
                let floor = tsdf::floor_height(&pts).ok_or_else(|| {
                    anyhow::anyhow!("{}: no pixel has a valid depth", dpath.display())
                })?;
                let g = tsdf::sscnet_grid(&cam, floor, [240, 144, 240], 0.02);
                g.save(&a.grid_out)?;
                eprintln!(
                    "placed SSCNet's grid (floor at y = {floor:.3} m) in {}",
                    a.grid_out.display()
                );
                g
            }
        };
        let t = tsdf::encode(ctx, &depth, &cam, &grid, tsdf::MARGIN)?;
        return write_volume(&a.out, &grid, &t);
    }
    let Some(points) = &a.points else {
        bail!("give POINTS.ply (or --tsdf with --depth and --camera)")
    };
    let Some(gpath) = &a.grid else {
        bail!("--grid GRID.json is required")
    };
    let grid = Grid::load(gpath)?;
    let cloud = ply::read(points)?;
    let v = voxelize::voxelize(ctx, &cloud, &grid)?;
    let gt = match &a.gt {
        Some(_) => Some(voxelize::downsample_labels(
            ctx, &v.labels, &grid, a.factor,
        )?),
        None => None,
    };
    write_volume(&a.out, &grid, &v.occupancy)?;
    if let Some(p) = &a.labels {
        write_volume(p, &grid, &v.labels)?;
    }
    if let Some(p) = &a.empty {
        write_volume(
            p,
            &grid,
            &v.occupancy.iter().map(|o| 1.0 - o).collect::<Vec<_>>(),
        )?;
    }
    if let Some(p) = &a.logits {
        let c = labels::CHANNELS;
        let mut s = vec![0f32; grid.voxels() * c];
        for (i, &l) in v.labels.iter().enumerate() {
            s[i * c + l as usize] = 10.0;
        }
        let d = grid.dims.map(|x| x as usize);
        npy::write(p, &[d[0], d[1], d[2], c], &s)?;
    }
    if let (Some(p), Some(g)) = (&a.gt, gt) {
        write_volume(p, &grid.downsampled(a.factor)?, &g)?;
    }
    let occ = v.occupancy.iter().filter(|&&o| o > 0.0).count();
    println!(
        "{} points -> {occ} occupied voxels of {} ({:?})",
        cloud.len(),
        grid.voxels(),
        grid.dims
    );
    Ok(())
}

fn write_volume(path: &Path, grid: &Grid, data: &[f32]) -> Result<()> {
    let d = grid.dims.map(|x| x as usize);
    npy::write(path, &d, data)
}

#[derive(clap::Args)]
pub struct ProjectArgs {
    /// Empty probabilities V, [X][Y][Z] float32.
    v: PathBuf,
    /// Class logits S, [X][Y][Z][C] float32.
    s: PathBuf,
    #[arg(long)]
    grid: PathBuf,
    #[arg(long)]
    camera: PathBuf,
    /// Output directory: depth.npy (H,W), seg.npy (H,W,C) (+ depth.png, seg_preview.png).
    #[arg(short, long)]
    out: PathBuf,
    /// Far plane where rays escape (m).
    #[arg(long, default_value_t = 6.0)]
    far: f32,
    /// dL/d depth (H,W): also write grad_v.npy and grad_s.npy.
    #[arg(long)]
    grad_depth: Option<PathBuf>,
    /// dL/d seg (H,W,C), with --grad-depth.
    #[arg(long, requires = "grad_depth")]
    grad_seg: Option<PathBuf>,
}

fn expect_shape(path: &Path, a: &npy::Array, want: &[usize]) -> Result<()> {
    if a.shape != want {
        bail!(
            "{}: shape {:?} does not match the expected {want:?}",
            path.display(),
            a.shape
        );
    }
    Ok(())
}

pub fn project(a: ProjectArgs) -> Result<()> {
    let grid = Grid::load(&a.grid)?;
    let cam = Camera::load(&a.camera)?;
    if !(a.far.is_finite() && a.far > 0.0) {
        bail!("--far must be a positive distance");
    }
    let v = npy::read(&a.v)?;
    let s = npy::read(&a.s)?;
    let d = grid.dims.map(|x| x as usize);
    expect_shape(&a.v, &v, &d)?;
    if s.shape.len() != 4 || s.shape[..3] != d {
        bail!(
            "{}: shape {:?} is not [{}, {}, {}, C]",
            a.s.display(),
            s.shape,
            d[0],
            d[1],
            d[2]
        );
    }
    let c = s.shape[3];
    let vol = project::Volume {
        grid: &grid,
        v: &v.data,
        s: &s.data,
        channels: c,
    };
    vol.validate()
        .with_context(|| format!("{} / {}", a.v.display(), a.s.display()))?;
    let ctx = GpuContext::shared()?;
    let (h, w) = (cam.height as usize, cam.width as usize);
    let grads = match &a.grad_depth {
        Some(p) => {
            let g = npy::read(p)?;
            expect_shape(p, &g, &[h, w])?;
            let gs = match &a.grad_seg {
                Some(q) => {
                    let gs = npy::read(q)?;
                    expect_shape(q, &gs, &[h, w, c])?;
                    Some(vec![gs.data])
                }
                None => None,
            };
            Some(project::backward(
                ctx,
                &vol,
                &[cam],
                a.far,
                &[g.data],
                gs.as_deref(),
            )?)
        }
        None => None,
    };
    let m = project::forward(ctx, &vol, &[cam], a.far)?.remove(0);
    let hits = m.depth.iter().filter(|&&x| x < a.far).count();
    atomic::ensure_dir(&a.out)?;
    npy::write(&a.out.join("depth.npy"), &[h, w], &m.depth)?;
    npy::write(&a.out.join("seg.npy"), &[h, w, c], &m.seg)?;
    png::write_depth(
        &a.out.join("depth.png"),
        &png::DepthImage {
            width: cam.width,
            height: cam.height,
            data: m.depth.clone(),
        },
    )?;
    let preview = m.seg.chunks(c).map(labels::probs_color).collect();
    png::write_rgb(
        &a.out.join("seg_preview.png"),
        &png::RgbImage {
            width: cam.width,
            height: cam.height,
            data: preview,
        },
    )?;
    if let Some((gv, gs)) = grads {
        write_volume(&a.out.join("grad_v.npy"), &grid, &gv)?;
        npy::write(&a.out.join("grad_s.npy"), &[d[0], d[1], d[2], c], &gs)?;
    }
    if hits == 0 {
        eprintln!(
            "warning: no ray of the camera meets the volume; depth is the far plane everywhere"
        );
    }
    println!(
        "projected {:?} x {c} classes into {}x{}: {hits} pixels in front of the far plane",
        grid.dims, w, h
    );
    Ok(())
}
