//! Z-buffered point splatting on the GPU (`shaders/splat.wgsl`): N points into K cameras at once.
//!
//! How it works: the cloud is uploaded once as [`GpuCloud`] (chunks that fit one storage binding).
//! Cameras are cut into bands of rows so no z-buffer exceeds a binding, and bands are packed into
//! groups, each with its own 64-bit z-buffer, depth, attribute and hole-count buffers. Per group,
//! every chunk is splatted with an atomic min on (depth bits, point index) (exact: the nearest
//! point wins, a tie goes to the lower index), then resolved into depth, color+label and holes.
//! Everything stays on the GPU in a [`SplatResult`] until the caller reads it back; the hole area
//! `Area(P)` alone is a few bytes.
//!
//! Footprints: [`Footprint::Square`] covers a fixed `s`x`s` block around `(floor(u), floor(v))`
//! (`s = 1` is SPEC.md's exact mode). [`Footprint::Adaptive`] (the default) gives each point a
//! world-space radius from the local density, `r = k * h / sqrt(n)` with `n` the number of points
//! in its `h`-sized world cell (a hashed count), so a surface sampled at any density closes up in
//! any view without pin-holes, while places with no points behind occluders stay holes.

use super::region::Holes;
use super::ViewMaps;
use crate::camera::{Camera, GpuPinhole};
use crate::cloud::{unpack_attr, PointCloud};
use crate::gpu::kernels;
use crate::gpu::{at, Bind, GpuBuffer, GpuContext, Groups};
use anyhow::{bail, Result};
use bytemuck::Zeroable;
use std::sync::Arc;

/// How much of the image one point covers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Footprint {
    /// A fixed `s`x`s` pixel block; `Square(1)` is exactly pixel `(floor(u), floor(v))`.
    Square(u32),
    /// Density-adaptive world-space squares (see the module docs).
    Adaptive(Adaptive),
}

/// Parameters of the density-adaptive footprint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptive {
    /// World cell edge `h` for the density estimate, meters.
    pub cell: f32,
    /// Radius factor `k`: `r = k * h / sqrt(n)`.
    pub radius_scale: f32,
    /// Largest half-size of a footprint in pixels.
    pub max_half_px: f32,
}

impl Default for Adaptive {
    fn default() -> Self {
        Adaptive {
            cell: 0.05,
            radius_scale: 1.0,
            max_half_px: 6.0,
        }
    }
}

impl Default for Footprint {
    fn default() -> Self {
        Footprint::Adaptive(Adaptive::default())
    }
}

impl Footprint {
    pub fn is_adaptive(&self) -> bool {
        matches!(self, Footprint::Adaptive { .. })
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if let Footprint::Adaptive(Adaptive {
            cell,
            radius_scale,
            max_half_px,
        }) = *self
        {
            if !(cell > 0.0 && cell.is_finite() && radius_scale >= 0.0 && max_half_px >= 0.0) {
                bail!("adaptive footprint needs a positive cell size and non-negative scales");
            }
        }
        Ok(())
    }
}

/// Size of the density hash table for `n` points (power of two).
pub fn hash_table_size(n: usize) -> usize {
    (2 * n).clamp(1024, 1 << 24).next_power_of_two()
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct Params {
    pub num_points: u32,
    pub base_index: u32,
    pub num_cameras: u32,
    pub mode: u32,
    pub size: u32,
    pub hash_mask: u32,
    pub inv_cell: f32,
    pub cell: f32,
    pub radius_scale: f32,
    pub max_half_px: f32,
    pub first_chunk: u32,
    /// The pass starts at this point of the chunk.
    pub first: u32,
    /// cover_delta: points below this global index were covered before.
    pub old_points: u32,
    /// resolve, count_holes: 1 = recoverable holes are those of the bound mask.
    pub masked: u32,
    pub _p: [u32; 2],
}

impl Params {
    /// The kernels' pipeline constants: the footprint (`mode`: 0 fixed square of `size`
    /// pixels, 1 adaptive), which the shader reads as FOOTPRINT and SQUARE.
    pub(crate) fn constants(&self) -> [(&'static str, u32); 2] {
        [("FOOTPRINT", self.mode), ("SQUARE", self.size)]
    }

    /// Count recoverable holes by a bound mask (`masked`), or every hole.
    pub(crate) fn masked(self, masked: bool) -> Self {
        Params {
            masked: masked as u32,
            ..self
        }
    }

    pub(crate) fn new(fp: &Footprint, n_total: usize) -> Self {
        let hash_mask = hash_table_size(n_total) as u32 - 1;
        let mut p = Params {
            num_points: 0,
            base_index: 0,
            num_cameras: 0,
            mode: 0,
            size: 1,
            hash_mask,
            inv_cell: 1.0,
            cell: 1.0,
            radius_scale: 0.0,
            max_half_px: 0.0,
            first_chunk: 0,
            first: 0,
            old_points: 0,
            masked: 0,
            _p: [0; 2],
        };
        match *fp {
            Footprint::Square(s) => p.size = s.max(1),
            Footprint::Adaptive(Adaptive {
                cell,
                radius_scale,
                max_half_px,
            }) => {
                p.mode = 1;
                p.cell = cell;
                p.inv_cell = 1.0 / cell;
                p.radius_scale = radius_scale;
                p.max_half_px = max_half_px;
            }
        }
        p
    }
}

/// Bands per group: the shader's uniform camera array length.
const MAX_BANDS: usize = 512;
/// Points per splat/count workgroup (64 invocations x `PPI` in the shader).
const POINT_BLOCK: u32 = 64 * 8;
/// Pixels per resolve workgroup (64 x `RESOLVE_PPI`); bands start at multiples of it.
pub(super) const RESOLVE_BLOCK: u32 = 64 * 16;

/// One band of camera rows as the shader sees it.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct CamBand {
    /// camera_from_world
    pub cam: GpuPinhole,
    pub rows: u32,
    pub row0: u32,
    pub offset: u32,
    pub _p: u32,
}

impl CamBand {
    pub(crate) fn new(cam: &Camera, row0: u32, rows: u32, offset: u32) -> Self {
        CamBand {
            cam: GpuPinhole::camera_from_world(cam),
            rows,
            row0,
            offset,
            _p: 0,
        }
    }
}

/// A point cloud resident on the GPU, in chunks that each fit one storage binding.
pub struct GpuCloud {
    chunks: Vec<(Arc<GpuBuffer>, u32, u32)>,
    len: usize,
}

impl GpuCloud {
    /// Largest number of points in one chunk on `ctx`.
    pub fn chunk_capacity(ctx: &GpuContext) -> usize {
        let by_binding = (ctx.max_binding() / 16) as usize;
        let by_dispatch =
            ctx.limits.max_compute_workgroups_per_dimension as usize * POINT_BLOCK as usize;
        by_binding.min(by_dispatch) / 64 * 64
    }

    pub fn upload(ctx: &GpuContext, cloud: &PointCloud) -> Result<Self> {
        Self::upload_packed(ctx, &cloud.packed(), Self::chunk_capacity(ctx))
    }

    /// Upload packed points (see [`PointCloud::packed`]) in chunks of at most `chunk` points.
    pub fn upload_packed(ctx: &GpuContext, packed: &[[u32; 4]], chunk: usize) -> Result<Self> {
        if packed.len() > u32::MAX as usize {
            bail!(
                "{} points exceed the 2^32 point limit of one splat",
                packed.len()
            );
        }
        let chunk = chunk.max(1);
        let chunks = packed
            .chunks(chunk)
            .enumerate()
            .map(|(k, c)| (Arc::new(ctx.upload(c)), c.len() as u32, (k * chunk) as u32))
            .collect();
        Ok(Self {
            chunks,
            len: packed.len(),
        })
    }

    /// Append `count` packed points of `new` (GPU copies only): into the last chunk while it
    /// has room, else as a new chunk, so a growing cloud is never limited by one binding.
    pub fn append(&mut self, ctx: &GpuContext, new: &wgpu::Buffer, count: usize) -> Result<()> {
        if count == 0 {
            return Ok(());
        }
        if self.len + count > u32::MAX as usize {
            bail!(
                "{} points exceed the 2^32 point limit of one splat",
                self.len + count
            );
        }
        let cap = Self::chunk_capacity(ctx);
        let mut from = 0;
        if let Some((buf, n, _)) = self.chunks.last_mut() {
            let take = (cap - (*n as usize).min(cap)).min(count);
            if take > 0 {
                let out = ctx.scratch((*n as usize + take) as u64 * 16);
                ctx.copy(buf, 0, &out, 0, *n as u64 * 16);
                ctx.copy(new, 0, &out, *n as u64 * 16, take as u64 * 16);
                *buf = Arc::new(out);
                *n += take as u32;
                from = take;
            }
        }
        while from < count {
            let take = cap.min(count - from);
            let out = ctx.scratch(take as u64 * 16);
            ctx.copy(new, from as u64 * 16, &out, 0, take as u64 * 16);
            self.chunks
                .push((Arc::new(out), take as u32, (self.len + from) as u32));
            from += take;
        }
        self.len += count;
        Ok(())
    }

    /// All points back on the host, in order.
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<[u32; 4]>> {
        let mut out = Vec::with_capacity(self.len);
        for (buf, n, _) in &self.chunks {
            out.extend(ctx.read::<[u32; 4]>(buf, *n as usize)?);
        }
        Ok(out)
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn num_chunks(&self) -> usize {
        self.chunks.len()
    }

    /// The chunks: (buffer, points, global index of the first).
    pub(super) fn chunks(&self) -> impl Iterator<Item = (&GpuBuffer, u32, u32)> {
        self.chunks.iter().map(|(b, n, i)| (&**b, *n, *i))
    }
}

/// Per camera, the hole counts of groups of bands: each group's buffer holds its bands' counts,
/// then their recoverable counts (`add_band_holes` in the shader).
pub(super) fn read_holes<'a>(
    ctx: &GpuContext,
    groups: impl Iterator<Item = (&'a [Band], &'a GpuBuffer)>,
    cameras: usize,
) -> Result<Holes> {
    let mut out = Holes {
        all: vec![0; cameras],
        recoverable: vec![0; cameras],
    };
    for (bands, buf) in groups {
        let h: Vec<u32> = ctx.read(buf, 2 * bands.len())?;
        for (k, b) in bands.iter().enumerate() {
            out.all[b.camera] += h[k] as u64;
            out.recoverable[b.camera] += h[bands.len() + k] as u64;
        }
    }
    Ok(out)
}

/// The recoverable-hole mask of a group of `bands` (`pixels` in all) from one mask per camera,
/// laid out as the group's pixels (`recoverable_mask` in the shader); a dummy buffer where
/// there are no masks.
pub(super) fn group_mask(
    ctx: &GpuContext,
    bands: &[Band],
    pixels: u32,
    cameras: &[Camera],
    masks: Option<&[Vec<bool>]>,
) -> Result<GpuBuffer> {
    let Some(masks) = masks else {
        return Ok(ctx.zeroed(16));
    };
    if masks.len() != cameras.len() {
        bail!(
            "{} recoverable-hole masks for {} cameras",
            masks.len(),
            cameras.len()
        );
    }
    for (k, (m, c)) in masks.iter().zip(cameras).enumerate() {
        if m.len() != c.pixels() {
            bail!(
                "camera {k}: a recoverable-hole mask of {} pixels for {}x{}",
                m.len(),
                c.width,
                c.height
            );
        }
    }
    let mut data = vec![0u32; pixels as usize];
    for b in bands {
        let w = cameras[b.camera].width as usize;
        let (from, n) = (b.row0 as usize * w, b.rows as usize * w);
        for (d, &m) in data[b.offset as usize..][..n]
            .iter_mut()
            .zip(&masks[b.camera][from..from + n])
        {
            *d = m as u32;
        }
    }
    Ok(ctx.upload(&data))
}

/// Rows [row0, row0 + rows) of a camera, at `offset` in its group's buffers.
pub(super) struct Band {
    pub camera: usize,
    pub row0: u32,
    pub rows: u32,
    pub offset: u32,
}

struct Group {
    bands: Vec<Band>,
    pixels: u32,
    depth: GpuBuffer,
    attr: GpuBuffer,
    holes: GpuBuffer,
}

/// Splatted maps of every camera, still on the GPU.
pub struct SplatResult {
    cameras: Vec<Camera>,
    groups: Vec<Group>,
}

/// Cut cameras into row bands packed into groups of at most `max_pixels` (bands padded to
/// [`RESOLVE_BLOCK`] pixels); no groups for no cameras.
pub(super) fn plan_groups(cameras: &[Camera], max_pixels: u32) -> Result<Vec<Vec<Band>>> {
    if cameras.is_empty() {
        return Ok(Vec::new());
    }
    let max_pixels = max_pixels / RESOLVE_BLOCK * RESOLVE_BLOCK;
    if max_pixels < 2 * RESOLVE_BLOCK {
        bail!("z-buffer limit of {max_pixels} pixels is too small to splat into");
    }
    let mut out: Vec<Vec<Band>> = vec![Vec::new()];
    let mut used = 0u32;
    for (ci, cam) in cameras.iter().enumerate() {
        let rows_per_band = ((max_pixels - RESOLVE_BLOCK) / cam.width).min(cam.height);
        if rows_per_band == 0 {
            bail!(
                "camera {ci}: one row of {} pixels exceeds the device's buffer limit",
                cam.width
            );
        }
        let mut row0 = 0;
        while row0 < cam.height {
            let rows = rows_per_band.min(cam.height - row0);
            let px = (rows * cam.width).next_multiple_of(RESOLVE_BLOCK);
            if used + px > max_pixels || out.last().unwrap().len() >= MAX_BANDS {
                out.push(Vec::new());
                used = 0;
            }
            out.last_mut().unwrap().push(Band {
                camera: ci,
                row0,
                rows,
                offset: used,
            });
            used += px;
            row0 += rows;
        }
    }
    Ok(out)
}

/// Splat `cloud` into every camera with footprint `fp`.
pub fn splat(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
) -> Result<SplatResult> {
    splat_in(ctx, cloud, cameras, fp, None)
}

/// [`splat`], counting apart the holes that `recoverable` marks, one mask per camera of its
/// pixels (row-major; [`super::region`]), in [`SplatResult::holes`].
pub fn splat_in(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
    recoverable: Option<&[Vec<bool>]>,
) -> Result<SplatResult> {
    splat_limited(ctx, cloud, cameras, fp, recoverable, pixel_limit(ctx, 8))
}

/// Pixels of one group's buffers: a binding of `bytes_per_pixel` each, and a resolve dispatch.
pub(super) fn pixel_limit(ctx: &GpuContext, bytes_per_pixel: u64) -> u32 {
    let max_px_binding = (ctx.max_binding() / bytes_per_pixel).min(u32::MAX as u64) as u32;
    let max_px_dispatch = ctx.limits.max_compute_workgroups_per_dimension * 64;
    max_px_binding.min(max_px_dispatch)
}

/// What every pass over a cloud shares: the per-chunk parameters (without bands) and the
/// density counts of the adaptive footprint (counted here; a dummy buffer otherwise).
struct PointPasses {
    base: Params,
    chunk_params: Vec<Params>,
    counts: GpuBuffer,
}

impl PointPasses {
    fn new(ctx: &GpuContext, cloud: &GpuCloud, cameras: &[Camera], fp: &Footprint) -> Result<Self> {
        for (i, c) in cameras.iter().enumerate() {
            c.validate(&format!("camera {i}"))?;
        }
        fp.validate()?;
        let base = Params::new(fp, cloud.len);
        let counts = ctx.zeroed(if fp.is_adaptive() {
            4 * (base.hash_mask as u64 + 1)
        } else {
            16
        });
        let chunk_params: Vec<Params> = cloud
            .chunks
            .iter()
            .enumerate()
            .map(|(k, (_, n, b))| Params {
                num_points: *n,
                base_index: *b,
                first_chunk: (k == 0) as u32,
                ..base
            })
            .collect();
        if fp.is_adaptive() {
            for ((buf, n, _), p) in cloud.chunks.iter().zip(&chunk_params) {
                ctx.dispatch_with(
                    kernels::splat::COUNT,
                    &p.constants(),
                    p,
                    &[at(2, buf), at(4, &counts)],
                    point_groups(*n),
                )?;
            }
        }
        Ok(PointPasses {
            base,
            chunk_params,
            counts,
        })
    }

    /// The chunks' parameters for a group of `bands` bands.
    fn for_group(&self, bands: usize) -> Vec<Params> {
        self.chunk_params
            .iter()
            .map(|p| Params {
                num_cameras: bands as u32,
                ..*p
            })
            .collect()
    }
}

pub(super) fn point_groups(n: u32) -> Groups {
    Groups::Spill(n.div_ceil(POINT_BLOCK) as u64)
}

/// A group's bands as the shader's camera block, and the group's pixel count.
pub(super) fn band_block(bands: &[Band], cameras: &[Camera]) -> (Vec<CamBand>, u32) {
    let last = bands.last().expect("groups are never empty");
    let pixels =
        last.offset + (last.rows * cameras[last.camera].width).next_multiple_of(RESOLVE_BLOCK);
    let mut block = vec![CamBand::zeroed(); MAX_BANDS];
    for (dst, b) in block.iter_mut().zip(bands) {
        *dst = CamBand::new(&cameras[b.camera], b.row0, b.rows, b.offset);
    }
    (block, pixels)
}

/// [`splat`] with an explicit pixel limit per z-buffer (tests use small ones to force splitting).
pub fn splat_with_limit(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
    max_pixels: u32,
) -> Result<SplatResult> {
    splat_limited(ctx, cloud, cameras, fp, None, max_pixels)
}

fn splat_limited(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
    recoverable: Option<&[Vec<bool>]>,
    max_pixels: u32,
) -> Result<SplatResult> {
    let mut passes = PointPasses::new(ctx, cloud, cameras, fp)?;
    passes.base = passes.base.masked(recoverable.is_some());
    for p in &mut passes.chunk_params {
        *p = p.masked(recoverable.is_some());
    }
    let plans = plan_groups(cameras, max_pixels)?;
    let mut out_groups = Vec::new();
    for bands in plans {
        let (cam_block, pixels) = band_block(&bands, cameras);
        let zbuf = ctx.zeroed(pixels as u64 * 8);
        let depth = ctx.zeroed(pixels as u64 * 4);
        let attr = ctx.zeroed(pixels as u64 * 4);
        // the bands' hole counts, then their recoverable ones
        let holes = ctx.zeroed(2 * bands.len() as u64 * 4);
        let mask = group_mask(ctx, &bands, pixels, cameras, recoverable)?;
        let params = passes.for_group(bands.len());
        for ((buf, n, _), p) in cloud.chunks.iter().zip(&params) {
            ctx.dispatch_with(
                kernels::splat::SPLAT,
                &p.constants(),
                p,
                &[
                    Bind::data(1, &cam_block),
                    at(2, buf),
                    at(3, &zbuf),
                    at(4, &passes.counts),
                ],
                point_groups(*n),
            )?;
        }
        // An empty cloud still resolves once, so every pixel reads as a hole.
        let empty = ctx.zeroed(16);
        let empty_params = Params {
            num_cameras: bands.len() as u32,
            first_chunk: 1,
            ..passes.base
        };
        let resolves: Vec<(&wgpu::Buffer, &Params)> = if cloud.chunks.is_empty() {
            vec![(&empty, &empty_params)]
        } else {
            cloud
                .chunks
                .iter()
                .map(|(b, _, _)| &***b)
                .zip(params.iter())
                .collect()
        };
        for (buf, p) in resolves {
            ctx.dispatch_with(
                kernels::splat::RESOLVE,
                &p.constants(),
                p,
                &[
                    Bind::data(1, &cam_block),
                    Bind::buf(2, buf),
                    at(5, &zbuf),
                    at(6, &depth),
                    at(7, &attr),
                    at(8, &holes),
                    at(11, &mask),
                ],
                Groups::Spill((pixels / RESOLVE_BLOCK) as u64),
            )?;
        }
        out_groups.push(Group {
            bands,
            pixels,
            depth,
            attr,
            holes,
        });
    }
    Ok(SplatResult {
        cameras: cameras.to_vec(),
        groups: out_groups,
    })
}

impl SplatResult {
    /// Hole pixels per camera.
    pub fn hole_counts(&self, ctx: &GpuContext) -> Result<Vec<u64>> {
        Ok(self.holes(ctx)?.all)
    }

    /// Hole pixels per camera, all and recoverable (those the splat's masks mark; all of them
    /// without masks).
    pub fn holes(&self, ctx: &GpuContext) -> Result<Holes> {
        read_holes(
            ctx,
            self.groups.iter().map(|g| (&g.bands[..], &g.holes)),
            self.cameras.len(),
        )
    }

    /// Depth (f32 meters, 0 = hole) and packed color/label buffers of camera `k` with the pixel
    /// offset of its first row, when the camera was splatted as one band (any camera whose
    /// z-buffer fits one binding: 640x480 always does).
    pub fn buffers(&self, k: usize) -> Option<(&wgpu::Buffer, &wgpu::Buffer, u64)> {
        let mut found = None;
        for g in &self.groups {
            for b in g.bands.iter().filter(|b| b.camera == k) {
                if found.is_some() || b.rows != self.cameras[k].height {
                    return None;
                }
                found = Some((&*g.depth, &*g.attr, b.offset as u64));
            }
        }
        found
    }

    /// `Area(P)`: hole pixels summed over all cameras.
    pub fn hole_area(&self, ctx: &GpuContext) -> Result<u64> {
        Ok(self.hole_counts(ctx)?.iter().sum())
    }

    /// Read every camera's maps back to the host.
    pub fn read_maps(&self, ctx: &GpuContext) -> Result<Vec<ViewMaps>> {
        let mut maps: Vec<ViewMaps> = self
            .cameras
            .iter()
            .map(|c| ViewMaps::empty(c.width, c.height))
            .collect();
        for g in &self.groups {
            let depth: Vec<f32> = ctx.read(&g.depth, g.pixels as usize)?;
            let attr: Vec<u32> = ctx.read(&g.attr, g.pixels as usize)?;
            for b in &g.bands {
                let w = self.cameras[b.camera].width as usize;
                let m = &mut maps[b.camera];
                let dst0 = b.row0 as usize * w;
                for k in 0..(b.rows as usize * w) {
                    let src = b.offset as usize + k;
                    m.depth[dst0 + k] = depth[src];
                    let (rgb, l) = unpack_attr(attr[src]);
                    m.rgb[dst0 + k] = rgb;
                    m.label[dst0 + k] = l;
                }
            }
        }
        Ok(maps)
    }
}

/// Upload, splat and read back in one call.
pub fn splat_cloud(
    ctx: &GpuContext,
    cloud: &PointCloud,
    cameras: &[Camera],
    fp: &Footprint,
) -> Result<Vec<ViewMaps>> {
    let g = GpuCloud::upload(ctx, cloud)?;
    splat(ctx, &g, cameras, fp)?.read_maps(ctx)
}
