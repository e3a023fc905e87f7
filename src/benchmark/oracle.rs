//! The ceiling rows of `cssc benchmark`: stages that read the ground truth, to tell where the
//! method loses.
//!
//! - [`OracleInpaint`] (`oracle-inpaint`): perfect 2-D inpainting. At each step every hole
//!   pixel of `P_{i-1}` where the ground truth shows a surface ([`truth_maps`]) takes its depth,
//!   color and label ([`oracle_fill`]), confidence 1. Holes where `gt.ply` has nothing (outside
//!   the input's frustum, or no surface) stay open. It spends the view budget.
//! - [`TrueVolume`] (`oracle-volume`): `Vc` from the ground truth instead of the volume net:
//!   its points voxelized on the run's grid, occupied voxels opaque with their majority label,
//!   the rest transparent. The learned 2-D stages then run guided by it.
//! - [`ceiling`] (`ceiling`): the ground-truth points seen from `v0` or any of the 20 action
//!   views, the most that any completion by view inpainting from these views can recover.
//!
//! What the ground truth shows at a pixel, as the metrics judge it: the surfaces of `gt.ply`
//! alone (what the cut removed hides nothing; a completion never holds it either). Its splat
//! (the density-adaptive footprint, closing the gaps between samples) says where a surface is
//! and at about what depth; the depth is then a plane fit in `1/z` over the samples of that
//! surface in a window around the pixel (exact sub-pixel projections; a planar surface is
//! exactly linear in `1/z` over the image), color and label those of the sample nearest the
//! pixel's centre. A point counts as seen from a camera when it lies at most [`slack`] behind
//! that splat's surface there, so the row errs on the generous side.

use crate::camera::Camera;
use crate::cloud::{pack_attr, PointCloud};
use crate::complete::planner::{PlanState, Planner};
use crate::complete::stages::{Filled, Inpainter, StepView, VolumeCompleter, CHANNELS};
use crate::complete::NEAR;
use crate::formats::png::DepthImage;
use crate::gpu::GpuContext;
use crate::render::splat::{self, Footprint, GpuCloud};
use crate::render::ViewMaps;
use crate::volume::project::GpuVolume;
use crate::volume::{voxelize, Grid};
use anyhow::{bail, Result};
use glam::Vec3;
use rayon::prelude::*;

/// How far apart two depths `z` (m) may be and still be one surface: 2 cm + 2% of the depth
/// (the spread of a surface's depths within a footprint at grazing angles).
pub fn slack(z: f32) -> f32 {
    0.02 + 0.02 * z
}

/// The nearest sample of `cloud` in each pixel of `cam` (exact projection, inside the frustum
/// between [`NEAR`] and `far`): (depth, u, v, index), depth infinite where none.
fn nearest_samples(cloud: &PointCloud, cam: &Camera, far: f32) -> Vec<(f32, f32, f32, u32)> {
    let m = cam.camera_from_world();
    let mut best = vec![(f32::INFINITY, 0.0, 0.0, 0); cam.pixels()];
    for (k, p) in cloud.positions.iter().enumerate() {
        let q = m.transform_point3(Vec3::from(*p));
        if !cam.frames(q, NEAR, far) {
            continue;
        }
        let (u, v) = (cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
        let i = v as usize * cam.width as usize + u as usize;
        if q.z < best[i].0 {
            best[i] = (q.z, u, v, k as u32);
        }
    }
    best
}

/// Whether pixel `i`'s own sample belongs to the surface at depth `front`.
fn own_sample(best: &[(f32, f32, f32, u32)], i: usize, front: f32) -> bool {
    let z = best[i].0;
    z.is_finite() && (z - front).abs() <= slack(front)
}

/// `1/z = a du + b dv + c` by least squares over `(du, dv, z)`: `1/c` at the window's centre,
/// if the fit is well posed.
fn plane_depth(s: &[(f64, f64, f64)]) -> Option<f64> {
    if s.len() < 3 {
        return None;
    }
    let (mut a, mut r) = ([[0f64; 3]; 3], [0f64; 3]);
    for &(du, dv, z) in s {
        let x = [du, dv, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += x[i] * x[j];
            }
            r[i] += x[i] / z;
        }
    }
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    if d.abs() < 1e-9 * (s.len() as f64).powi(3) {
        return None;
    }
    let mut c = a;
    for (row, rv) in c.iter_mut().zip(r) {
        row[2] = rv;
    }
    let w = det(&c) / d;
    (w > 0.0).then(|| 1.0 / w)
}

/// The ground truth's maps at `cam` (module docs), `dense` the splat of `gt` there; depth 0
/// where it shows nothing.
pub fn truth_maps(gt: &PointCloud, cam: &Camera, far: f32, dense: &ViewMaps) -> Result<ViewMaps> {
    let n = cam.pixels();
    if dense.depth.len() != n {
        bail!(
            "ground-truth maps of another size than the {}x{} view",
            cam.width,
            cam.height
        );
    }
    let best = nearest_samples(gt, cam, far);
    let (w, h) = (cam.width as i64, cam.height as i64);
    let px: Vec<(f32, u32)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let front = dense.depth[i];
            if front <= 0.0 {
                return (0.0, 0);
            }
            let (x, y) = ((i as i64 % w), (i as i64 / w));
            let (cu, cv) = (x as f64 + 0.5, y as f64 + 0.5);
            let mut samples = Vec::new();
            let mut nearest: Option<(f64, u32)> = None;
            // the window grows until it holds enough samples of the surface
            let mut inside = false;
            for r in [2i64, 4, 8] {
                samples.clear();
                nearest = None;
                let mut quadrants = 0u8;
                for yy in (y - r).max(0)..=(y + r).min(h - 1) {
                    for xx in (x - r).max(0)..=(x + r).min(w - 1) {
                        let (z, u, v, k) = best[(yy * w + xx) as usize];
                        if !z.is_finite() || (z - front).abs() > slack(front) {
                            continue;
                        }
                        let (du, dv) = (u as f64 - cu, v as f64 - cv);
                        samples.push((du, dv, z as f64));
                        quadrants |= 1 << ((du < 0.0) as u8 + 2 * (dv < 0.0) as u8);
                        let d2 = du * du + dv * dv;
                        if nearest.is_none_or(|(b, _)| d2 < b) {
                            nearest = Some((d2, k));
                        }
                    }
                }
                // the pixel's centre lies on the surface when a sample falls in the pixel or
                // samples surround it (three quadrants at least): not past its edge, where
                // the splat's footprint still reaches
                let own = own_sample(&best, i, front);
                inside = own || quadrants.count_ones() >= 3;
                if samples.len() >= 6 {
                    break;
                }
            }
            let (Some((_, k)), true) = (nearest, inside) else {
                return (0.0, 0);
            };
            let k = k as usize;
            let z = plane_depth(&samples)
                .map(|z| z as f32)
                .filter(|z| (z - front).abs() <= slack(front))
                .unwrap_or(
                    samples
                        .iter()
                        .map(|s| s.2 as f32)
                        .fold(f32::INFINITY, f32::min),
                );
            (z, pack_attr(gt.colors[k], gt.labels[k]))
        })
        .collect();
    let (depth, attr): (Vec<f32>, Vec<u32>) = px.into_iter().unzip();
    Ok(ViewMaps::from_packed(cam.width, cam.height, depth, &attr))
}

/// One view's oracle fill: where the splat of `P_{i-1}` is a hole (depth 0) and the ground
/// truth's maps (`truth`, [`truth_maps`]) show a surface, their depth and packed color+label;
/// elsewhere the splat's own values.
pub fn oracle_fill(depth: &[f32], attr: &[u32], truth: &ViewMaps) -> Result<HostFill> {
    let n = depth.len();
    if attr.len() != n || truth.depth.len() != n {
        bail!(
            "oracle fill: maps of {n}, {} and {} pixels",
            attr.len(),
            truth.depth.len()
        );
    }
    let mut d = depth.to_vec();
    let mut a = attr.to_vec();
    let mut mask = vec![0u32; n];
    let mut conf = vec![0f32; n];
    for i in 0..n {
        if depth[i] == 0.0 && truth.depth[i] > 0.0 {
            d[i] = truth.depth[i];
            a[i] = pack_attr(truth.rgb[i], truth.label[i]);
            mask[i] = 1;
            conf[i] = 1.0;
        }
    }
    Ok(HostFill {
        depth: d,
        attr: a,
        mask,
        confidence: conf,
    })
}

/// [`Filled`]'s maps on the host, one value per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct HostFill {
    pub depth: Vec<f32>,
    pub attr: Vec<u32>,
    /// 1 where a hole is filled.
    pub mask: Vec<u32>,
    pub confidence: Vec<f32>,
}

/// Perfect 2-D inpainting from the ground truth (module docs).
pub struct OracleInpaint {
    cloud: PointCloud,
    gt: GpuCloud,
}

impl OracleInpaint {
    pub fn new(ctx: &GpuContext, gt: &PointCloud) -> Result<Self> {
        if gt.is_empty() {
            bail!("oracle inpainting: the ground truth has no points");
        }
        Ok(OracleInpaint {
            cloud: gt.clone(),
            gt: GpuCloud::upload(ctx, gt)?,
        })
    }
}

impl Inpainter for OracleInpaint {
    fn name(&self) -> String {
        "oracle: the ground truth at every hole where it shows a surface".into()
    }

    fn label(&self, ctx: &GpuContext, v: &StepView) -> Result<Filled> {
        let n = v.cam.pixels();
        let at = v.splat.offset as usize;
        let depth: Vec<f32> = ctx.read_at(v.splat.depth, at, n)?;
        let attr: Vec<u32> = ctx.read_at(v.splat.attr, at, n)?;
        let dense = splat::splat(
            ctx,
            &self.gt,
            std::slice::from_ref(v.cam),
            &Footprint::default(),
        )?
        .read_maps(ctx)?
        .remove(0);
        let truth = truth_maps(&self.cloud, v.cam, v.far, &dense)?;
        let f = oracle_fill(&depth, &attr, &truth)?;
        Ok(Filled {
            depth: ctx.upload(&f.depth),
            attr: ctx.upload(&f.attr),
            mask: ctx.upload(&f.mask),
            confidence: ctx.upload(&f.confidence),
        })
    }

    fn depth(&self, _ctx: &GpuContext, _v: &StepView, f: Filled) -> Result<Filled> {
        Ok(f)
    }

    fn color(&self, _ctx: &GpuContext, _v: &StepView, f: Filled) -> Result<Filled> {
        Ok(f)
    }
}

/// The oracle row's planner: the wrapped planner's views without its stop rule (greedy stops
/// where its view adds nothing, which for the oracle only says that the ground truth has
/// nothing there), so the row spends the budget.
pub struct SpendBudget<'a>(pub Box<dyn Planner + 'a>);

impl Planner for SpendBudget<'_> {
    fn name(&self) -> String {
        self.0.name()
    }
    fn next(&mut self, s: &PlanState) -> Result<Option<usize>> {
        self.0.next(s)
    }
    fn needs_maps(&self) -> bool {
        self.0.needs_maps()
    }
}

/// `Vc` from the ground truth (module docs).
pub struct TrueVolume {
    pub gt: PointCloud,
}

/// Logit of an occupied voxel's class (and of class 0 elsewhere), as the rule's volume has.
const LOGIT: f32 = 8.0;

/// Empty probabilities and logits of the voxelized ground truth: occupied voxels opaque
/// (`v = 0`) with their label's logit, the rest transparent with class 0's.
pub fn true_volume_arrays(vox: &voxelize::Voxels) -> (Vec<f32>, Vec<f32>) {
    let n = vox.occupancy.len();
    let mut v = vec![1f32; n];
    let mut s = vec![0f32; n * CHANNELS];
    for i in 0..n {
        let label = if vox.occupancy[i] > 0.0 {
            v[i] = 0.0;
            (vox.labels[i] as usize).min(CHANNELS - 1)
        } else {
            0
        };
        s[i * CHANNELS + label] = LOGIT;
    }
    (v, s)
}

impl VolumeCompleter for TrueVolume {
    fn name(&self) -> String {
        "oracle: the ground truth voxelized".into()
    }

    fn complete(
        &self,
        ctx: &GpuContext,
        _p0: &PointCloud,
        _depth: &DepthImage,
        _cam: &Camera,
        grid: &Grid,
    ) -> Result<GpuVolume> {
        let vox = voxelize::voxelize(ctx, &self.gt, grid)?;
        let (v, s) = true_volume_arrays(&vox);
        GpuVolume::from_buffers(ctx, grid, CHANNELS, ctx.upload(&v), ctx.upload(&s))
    }
}

/// Which points of `gt` some camera sees: each camera with the depth of the surface it sees
/// per pixel (module docs), `far` the far plane.
pub fn seen_mask(gt: &PointCloud, cams: &[(Camera, &[f32])], far: f32) -> Result<Vec<bool>> {
    if let Some((c, _)) = cams.iter().find(|(c, d)| d.len() != c.pixels()) {
        bail!(
            "a surface map of another size than its {}x{} camera",
            c.width,
            c.height
        );
    }
    let views: Vec<(glam::Mat4, &Camera, &[f32])> = cams
        .iter()
        .map(|(c, d)| (c.camera_from_world(), c, *d))
        .collect();
    Ok(gt
        .positions
        .par_iter()
        .map(|p| {
            let p = Vec3::from(*p);
            views.iter().any(|(m, c, depth)| {
                let q = m.transform_point3(p);
                if !c.frames(q, NEAR, far) {
                    return false;
                }
                let (u, v) = (c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy);
                let front = depth[v as usize * c.width as usize + u as usize];
                front > 0.0 && q.z <= front + slack(front)
            })
        })
        .collect())
}

/// The `ceiling` row's cloud: the points of `gt` seen from `v0` or an action view (each
/// against the splat of `gt` there).
pub fn ceiling(
    ctx: &GpuContext,
    gt: &PointCloud,
    v0: &Camera,
    action: &[Camera],
    far: f32,
) -> Result<PointCloud> {
    let mut all = vec![*v0];
    all.extend_from_slice(action);
    let maps = splat::splat_cloud(ctx, gt, &all, &Footprint::default())?;
    let cams: Vec<(Camera, &[f32])> = all
        .iter()
        .zip(&maps)
        .map(|(c, m)| (*c, &m.depth[..]))
        .collect();
    let seen = seen_mask(gt, &cams, far)?;
    Ok(gt.select(&seen))
}
