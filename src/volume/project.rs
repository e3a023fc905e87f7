//! The differentiable projection layer on the GPU (`shaders/project.wgsl` forward,
//! `shaders/project_backward.wgsl` backward), batched over cameras.
//!
//! How it works: the volume is packed once per call into one short row per voxel, `V` and
//! `softmax(s)` in 16-bit fixed point (each probability within 1/65535 of its f32 value, the
//! row's summing to exactly 1), two vec4s at 12 classes, kept in 3D textures (one per vec4 of
//! the row; lavapipe fetches a texel per lane in one load, a storage buffer's vec4 word by word
//! and lane by lane), so a ray step reads one short row; then one invocation per pixel
//! (four pixels each) walks its ray through the grid (Amanatides-Woo, in registers) and
//! composites depth and class probabilities. The backward pass walks each ray to its end
//! reading only `V` and keeping the axis of every step (4 bits a voxel), then back, where each
//! voxel's gradient (SPEC.md's closed forms: the remaining suffix over its `V`) follows from a
//! back-to-front recursion in f32; grids whose rays could outgrow that history use two forward
//! walks instead (the ray's whole sum, then the prefix; f64). An invocation walks 4
//! neighbouring rays out side by side and sums their class terms where they stand in one voxel
//! before adding (those per-class adds were most of the backward's time). Gradients are summed in
//! 64-bit fixed point (integer atomics), so they are bit-for-bit reproducible; a last pass per
//! voxel turns them into f32 and applies the softmax's backward. Cameras are grouped so that no
//! output exceeds a storage binding.

use super::Grid;
use crate::camera::{Camera, GpuPinhole};
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::{at, Bind, Buffered, GpuBuffer, GpuContext, Groups};
use anyhow::{bail, Result};
use bytemuck::Zeroable;
use std::sync::Arc;

/// Most classes.
pub const MAX_C: usize = 16;
const CAMS_PER_GROUP: usize = 256;
const PIXEL_BLOCK: u32 = 64 * 4;
/// Voxels of one ray the backward kernel's history holds (`HIST_VOXELS` in
/// `project_backward.wgsl`); no ray visits more than `dims.x + dims.y + dims.z - 2`.
const HIST_VOXELS: usize = 512;

/// A volume for the layer: empty probabilities `v` (X,Y,Z) and logits `s` (X,Y,Z,C).
#[derive(Clone, Copy)]
pub struct Volume<'a> {
    pub grid: &'a Grid,
    pub v: &'a [f32],
    pub s: &'a [f32],
    pub channels: usize,
}

impl Volume<'_> {
    /// Shapes, value ranges and the kernel's limits; errors say what is wrong.
    pub fn validate(&self) -> Result<()> {
        self.grid.validate("grid")?;
        let n = self.grid.voxels();
        if self.v.len() != n {
            bail!(
                "V holds {} values but the grid {:?} has {n} voxels",
                self.v.len(),
                self.grid.dims
            );
        }
        if self.channels == 0 || self.channels > MAX_C {
            bail!("the layer takes 1..={MAX_C} classes, got {}", self.channels);
        }
        if self.s.len() != n * self.channels {
            bail!(
                "S holds {} values, expected {n} voxels x {} classes",
                self.s.len(),
                self.channels
            );
        }
        if let Some(i) = self.v.iter().position(|x| !(0.0..=1.0).contains(x)) {
            bail!("V[{i}] = {} is not a probability in [0, 1]", self.v[i]);
        }
        if let Some(i) = self.s.iter().position(|x| !x.is_finite()) {
            bail!("S[{i}] = {} is not finite", self.s[i]);
        }
        Ok(())
    }
}

/// Depth (H,W) and class probabilities (H,W,C) of one camera.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjMaps {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<f32>,
    pub seg: Vec<f32>,
}

/// What a preview of one camera's projected maps shows: depth (H,W) and per pixel the class
/// of [`GpuProjection::read_previews`].
#[derive(Clone, Debug, PartialEq)]
pub struct Preview {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<f32>,
    pub class: Vec<u32>,
}

impl Preview {
    /// A black pixel (the non-empty classes hold too little probability).
    pub const NONE: u32 = u32::MAX;
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    origin: [f32; 3],
    voxel: f32,
    dims: [u32; 3],
    _p2: u32,
    far: f32,
    num_cameras: u32,
    total_pixels: u32,
    has_seg_grad: u32,
    reach: f32,
    rays_total: u32,
    _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Cam {
    /// world_from_camera
    cam: GpuPinhole,
    offset: u32,
    _pad: [u32; 3],
}

/// Cameras packed into dispatch groups: (first camera, count, pixels).
fn groups(
    ctx: &GpuContext,
    cameras: &[Camera],
    channels: usize,
) -> Result<Vec<(usize, usize, u32)>> {
    let max_px = ctx.max_binding() / (4 * channels as u64);
    let mut out: Vec<(usize, usize, u32)> = Vec::new();
    for (i, c) in cameras.iter().enumerate() {
        c.validate(&format!("camera {i}"))?;
        let px = c.pixels() as u64;
        if px > max_px {
            bail!(
                "camera {i}: {}x{} x {channels} classes exceeds the device's buffer limit",
                c.width,
                c.height
            );
        }
        match out.last_mut() {
            Some(g) if g.1 < CAMS_PER_GROUP && g.2 as u64 + px <= max_px => {
                g.1 += 1;
                g.2 += px as u32;
            }
            _ => out.push((i, 1, px as u32)),
        }
    }
    Ok(out)
}

struct Prepared {
    params: Params,
    cams: Vec<Cam>,
    pixels: u32,
}

/// Record projection kernel `k` built for `classes` classes (the
/// kernels' pipeline constant CLASSES: every per-class loop and row length is a constant to the
/// driver's compiler; one pipeline per class count in use).
fn launch<P: bytemuck::Pod>(
    ctx: &GpuContext,
    classes: usize,
    k: Kernel,
    params: &P,
    binds: &[Bind],
    groups: Groups,
) -> Result<()> {
    let constants = [("CLASSES", classes as u32)];
    ctx.dispatch_with(k, &constants, params, binds, groups)
}

fn prepare(grid: &Grid, cameras: &[Camera], far: f32) -> Prepared {
    let mut block = vec![Cam::zeroed(); CAMS_PER_GROUP];
    let mut offset = 0u32;
    for (k, c) in cameras.iter().enumerate() {
        block[k] = Cam {
            cam: GpuPinhole::world_from_camera(c),
            offset,
            _pad: [0; 3],
        };
        offset += c.pixels() as u32;
    }
    Prepared {
        params: Params {
            origin: grid.origin,
            voxel: grid.voxel_size,
            dims: grid.dims,
            _p2: 0,
            far,
            num_cameras: cameras.len() as u32,
            total_pixels: offset,
            has_seg_grad: 0,
            reach: 0.0,
            rays_total: 0,
            _pad: [0; 2],
        },
        cams: block,
        pixels: offset,
    }
}

/// Words (u32) per voxel row of the packed volume, padded to whole vec4s: `V`'s f32 bits, then
/// `softmax(s)` in 16-bit fixed point (units of 1/65535, two to a word, the lower half first,
/// zero past the last class; raywalk.wgsl's `row_vec4s`).
fn row_words(channels: usize) -> usize {
    (1 + channels.div_ceil(2)).div_ceil(4) * 4
}

/// Voxels per brick edge (the shader's `BRICK`).
const BRICK: u32 = 4;

fn brick_count(grid: &Grid) -> usize {
    grid.dims
        .iter()
        .map(|d| d.div_ceil(BRICK) as usize)
        .product()
}

/// A volume resident on the GPU, packed: per voxel the empty probability and the softmax of
/// the logits.
pub struct GpuVolume {
    pub grid: Grid,
    pub channels: usize,
    /// The rows as three 3D textures: texel (z, y, x) of the first holds voxel (x, y, z)'s
    /// first vec4 of words, the second and third its second and third (1x1x1 placeholders
    /// where the rows are shorter); with their views, which the kernels bind.
    row_tex: [(wgpu::Texture, wgpu::TextureView); 3],
    /// Clear-brick flags (see [`GpuVolume::pack`]).
    bricks: GpuBuffer,
    /// Whether some brick is clear: the forward then steps through those.
    any_clear: bool,
}

impl GpuVolume {
    /// Validate, upload and take the softmax once.
    pub fn upload(ctx: &GpuContext, vol: &Volume) -> Result<Self> {
        vol.validate()?;
        Self::from_buffers(
            ctx,
            vol.grid,
            vol.channels,
            ctx.upload(vol.v),
            ctx.upload(vol.s),
        )
    }

    /// A volume already on the GPU: `v` (X,Y,Z) and logits `s` (X,Y,Z,C) on `grid`; takes
    /// the softmax once (into the packed rows) and flags its clear bricks for the forward.
    pub fn from_buffers(
        ctx: &GpuContext,
        grid: &Grid,
        channels: usize,
        v: GpuBuffer,
        s: GpuBuffer,
    ) -> Result<Self> {
        grid.validate("grid")?;
        if channels == 0 || channels > MAX_C {
            bail!("the layer takes 1..={MAX_C} classes, got {channels}");
        }
        let n = grid.voxels() as u64 * 4;
        if v.size() < n || s.size() < n * channels as u64 {
            bail!("volume buffers are smaller than grid {:?} needs", grid.dims);
        }
        Self::pack(ctx, grid, channels, &v, &s, true)
    }

    /// The packed volume: rows of `V` and `softmax(s)` (see [`row_words`]); with `bricks`, per
    /// brick of 4^3 voxels a flag, 1 where all its voxels are fully transparent, then one word,
    /// 1 if any brick is, read back once (a host wait) to choose the forward's entry point.
    /// Without `bricks` (the backward, which walks every voxel, and the tape op, whose training
    /// step must not wait) a placeholder the plain forward binds but never reads.
    fn pack(
        ctx: &GpuContext,
        grid: &Grid,
        channels: usize,
        v: &impl crate::gpu::Buffered,
        s: &impl crate::gpu::Buffered,
        bricks: bool,
    ) -> Result<Self> {
        let row_tex = row_textures(ctx, grid, channels)?;
        let params = prepare(grid, &[], 6.0).params;
        launch(
            ctx,
            channels,
            kernels::project::PACK_VOLUME,
            &params,
            &[
                at(2, v),
                at(3, s),
                Bind::texture(7, &row_tex[0].1),
                Bind::texture(8, &row_tex[1].1),
                Bind::texture(9, &row_tex[2].1),
            ],
            crate::gpu::groups(grid.voxels()),
        )?;
        let (flags, any_clear) = if bricks {
            let n_bricks = brick_count(grid);
            let flags = ctx.zeroed((n_bricks + 1) as u64 * 4);
            launch(
                ctx,
                channels,
                kernels::project::PACK_BRICKS,
                &params,
                &[at(2, v), at(12, &flags)],
                crate::gpu::groups(n_bricks),
            )?;
            let any_clear = ctx.read_at::<u32>(&flags, n_bricks, 1)?[0] != 0;
            (flags, any_clear)
        } else {
            (ctx.zeroed(4), false)
        };
        Ok(GpuVolume {
            grid: *grid,
            channels,
            row_tex,
            bricks: flags,
            any_clear,
        })
    }
}

/// The row textures of a volume (see [`GpuVolume`]): 3D rgba32uint, width Z, height Y,
/// depth X; those past `row_words(channels)` 1x1x1.
fn row_textures(
    ctx: &GpuContext,
    grid: &Grid,
    channels: usize,
) -> Result<[(wgpu::Texture, wgpu::TextureView); 3]> {
    let [x, y, z] = grid.dims;
    let max = ctx.limits.max_texture_dimension_3d;
    if x.max(y).max(z) > max {
        bail!(
            "grid {:?}: the projection layer takes at most {max} voxels along an axis on this device",
            grid.dims
        );
    }
    let used = row_words(channels).div_ceil(4);
    Ok(std::array::from_fn(|j| {
        let size = if j < used {
            wgpu::Extent3d {
                width: z,
                height: y,
                depth_or_array_layers: x,
            }
        } else {
            wgpu::Extent3d {
                width: 1,
                height: 1,
                depth_or_array_layers: 1,
            }
        };
        let tex = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("project rows"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D3,
            format: wgpu::TextureFormat::Rgba32Uint,
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = tex.create_view(&wgpu::TextureViewDescriptor::default());
        (tex, view)
    }))
}

impl GpuVolume {
    /// Host copies of `V` (X,Y,Z) and the per-voxel class probabilities (X,Y,Z,C).
    pub fn read(&self, ctx: &GpuContext) -> Result<(Vec<f32>, Vec<f32>)> {
        let (n, c) = (self.grid.voxels(), self.channels);
        let r = row_words(c);
        // Each used texture copied out (rows padded to the copy alignment), its texels put
        // back in voxel order as words 4j .. 4j+3 of the rows.
        let [x, y, z] = self.grid.dims.map(|d| d as usize);
        let pitch = (z * 16).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as usize);
        let mut rows = vec![0u32; n * r];
        for (j, (tex, _)) in self.row_tex.iter().take(r / 4).enumerate() {
            let buf = ctx.scratch((pitch * y * x) as u64);
            ctx.copy_texture(tex, &buf, pitch as u32);
            let padded: Vec<u32> = ctx.read(&buf, pitch / 4 * y * x)?;
            for (line, texels) in padded.chunks_exact(pitch / 4).enumerate() {
                for (k, t) in texels[..z * 4].chunks_exact(4).enumerate() {
                    let i = line * z + k;
                    rows[i * r + 4 * j..i * r + 4 * j + 4].copy_from_slice(t);
                }
            }
        }
        let v = rows.iter().step_by(r).map(|&w| f32::from_bits(w)).collect();
        let sigma = rows
            .chunks_exact(r)
            .flat_map(|w| {
                (0..c).map(move |k| ((w[1 + k / 2] >> (16 * (k % 2))) & 0xffff) as f32 / 65535.0)
            })
            .collect();
        Ok((v, sigma))
    }

    /// Label per voxel: empty where `V >= 0.5`, else the most probable non-empty class.
    pub fn labels(&self, ctx: &GpuContext) -> Result<Vec<u8>> {
        let (v, sigma) = self.read(ctx)?;
        let c = self.channels;
        Ok((0..v.len())
            .map(|i| {
                if v[i] >= 0.5 {
                    return 0;
                }
                (1..c)
                    .max_by(|&a, &b| sigma[i * c + a].total_cmp(&sigma[i * c + b]))
                    .unwrap_or(0) as u8
            })
            .collect())
    }
}

/// Projected maps still on the GPU: per camera group, depth (pixels) and seg (pixels x C).
pub struct GpuProjection {
    pub cameras: Vec<Camera>,
    pub channels: usize,
    groups: Vec<(usize, usize, u32, GpuBuffer, GpuBuffer)>,
}

impl GpuProjection {
    /// Depth and seg buffers of camera `k` with its pixel offset inside them.
    pub fn buffers(&self, k: usize) -> (&wgpu::Buffer, &wgpu::Buffer, usize) {
        let g = self
            .groups
            .iter()
            .find(|g| k >= g.0 && k < g.0 + g.1)
            .expect("camera index in range");
        let offset = self.cameras[g.0..k].iter().map(|c| c.pixels()).sum();
        (&g.3, &g.4, offset)
    }

    /// Per camera its depth and the class a preview shows at each pixel
    /// (`labels::probs_color`'s choice, [`Preview::NONE`] for black), found on the GPU so that
    /// a word per pixel comes back instead of the C probabilities.
    pub fn read_previews(&self, ctx: &GpuContext) -> Result<Vec<Preview>> {
        let mut out = Vec::with_capacity(self.cameras.len());
        for (first, count, pixels, depth, seg) in &self.groups {
            let classes = ctx.scratch(*pixels as u64 * 4);
            let params = Params {
                total_pixels: *pixels,
                ..Params::zeroed()
            };
            launch(
                ctx,
                self.channels,
                kernels::project::PREVIEW,
                &params,
                &[at(6, seg), at(16, &classes)],
                crate::gpu::groups(*pixels as usize),
            )?;
            let d: Vec<f32> = ctx.read(depth, *pixels as usize)?;
            let k: Vec<u32> = ctx.read(&classes, *pixels as usize)?;
            let mut off = 0;
            for cam in &self.cameras[*first..first + count] {
                let n = cam.pixels();
                out.push(Preview {
                    width: cam.width,
                    height: cam.height,
                    depth: d[off..off + n].to_vec(),
                    class: k[off..off + n].to_vec(),
                });
                off += n;
            }
        }
        Ok(out)
    }

    /// Read every camera's maps back.
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<ProjMaps>> {
        let c = self.channels;
        let mut out = Vec::with_capacity(self.cameras.len());
        for (first, count, pixels, depth, seg) in &self.groups {
            let cams = &self.cameras[*first..first + count];
            if let [cam] = cams {
                // One camera: its maps are the group's first pixels, read as they are.
                out.push(ProjMaps {
                    width: cam.width,
                    height: cam.height,
                    depth: ctx.read(depth, cam.pixels())?,
                    seg: ctx.read(seg, cam.pixels() * c)?,
                });
                continue;
            }
            let d: Vec<f32> = ctx.read(depth, *pixels as usize)?;
            let s: Vec<f32> = ctx.read(seg, *pixels as usize * c)?;
            let mut off = 0;
            for cam in cams {
                let n = cam.pixels();
                out.push(ProjMaps {
                    width: cam.width,
                    height: cam.height,
                    depth: d[off..off + n].to_vec(),
                    seg: s[off * c..(off + n) * c].to_vec(),
                });
                off += n;
            }
        }
        Ok(out)
    }
}

/// Project a resident volume into every camera; the maps stay on the GPU.
pub fn project(
    ctx: &GpuContext,
    vol: &GpuVolume,
    cameras: &[Camera],
    far: f32,
) -> Result<GpuProjection> {
    if !(far.is_finite() && far > 0.0) {
        bail!("far plane {far} must be positive");
    }
    let c = vol.channels;
    let mut groups_out = Vec::new();
    for (first, count, _) in groups(ctx, cameras, c)? {
        let cams = &cameras[first..first + count];
        let prep = prepare(&vol.grid, cams, far);
        let depth = ctx.scratch(prep.pixels as u64 * 4);
        let seg = ctx.scratch(prep.pixels as u64 * 4 * c as u64);
        record_forward(ctx, vol, &prep, &depth, &seg)?;
        groups_out.push((first, count, prep.pixels, depth, seg));
    }
    Ok(GpuProjection {
        cameras: cameras.to_vec(),
        channels: c,
        groups: groups_out,
    })
}

/// Record the forward kernel of one dispatch group `prep` through `vol` into `depth` and `seg`
/// (the bricked entry where the volume has clear bricks; a volume packed without brick flags,
/// as the tape's, never has).
fn record_forward(
    ctx: &GpuContext,
    vol: &GpuVolume,
    prep: &Prepared,
    depth: &impl Buffered,
    seg: &impl Buffered,
) -> Result<()> {
    let entry = if vol.any_clear {
        kernels::project::FORWARD_BRICKED
    } else {
        kernels::project::FORWARD
    };
    launch(
        ctx,
        vol.channels,
        entry,
        &prep.params,
        &[
            Bind::data(1, &prep.cams),
            at(5, depth),
            at(6, seg),
            Bind::texture(11, &vol.row_tex[0].1),
            Bind::texture(14, &vol.row_tex[1].1),
            Bind::texture(15, &vol.row_tex[2].1),
            at(13, &vol.bricks),
        ],
        Groups::Spill(prep.pixels.div_ceil(PIXEL_BLOCK) as u64),
    )
}

/// Forward pass: depth and class probabilities for every camera; rays escape at `far`.
pub fn forward(
    ctx: &GpuContext,
    vol: &Volume,
    cameras: &[Camera],
    far: f32,
) -> Result<Vec<ProjMaps>> {
    let g = GpuVolume::upload(ctx, vol)?;
    project(ctx, &g, cameras, far)?.read(ctx)
}

/// Backward pass: dL/dV (X,Y,Z) and dL/ds (X,Y,Z,C) for `L = sum G depth + sum GS seg`, with
/// `grad_depth[k]` (H,W) and optional `grad_seg[k]` (H,W,C) per camera.
pub fn backward(
    ctx: &GpuContext,
    vol: &Volume,
    cameras: &[Camera],
    far: f32,
    grad_depth: &[Vec<f32>],
    grad_seg: Option<&[Vec<f32>]>,
) -> Result<(Vec<f32>, Vec<f32>)> {
    vol.validate()?;
    let c = vol.channels;
    if grad_depth.len() != cameras.len() || grad_seg.is_some_and(|g| g.len() != cameras.len()) {
        bail!("one gradient map per camera is needed");
    }
    for (k, cam) in cameras.iter().enumerate() {
        if grad_depth[k].len() != cam.pixels() {
            bail!(
                "depth gradient {k} holds {} values, camera is {}x{}",
                grad_depth[k].len(),
                cam.width,
                cam.height
            );
        }
        if let Some(g) = grad_seg {
            if g[k].len() != cam.pixels() * c {
                bail!(
                    "seg gradient {k} holds {} values, expected {}x{}x{c}",
                    g[k].len(),
                    cam.height,
                    cam.width
                );
            }
        }
    }
    // The backward walks every voxel: no brick flags (and no read-back) needed.
    let logits = ctx.upload(vol.s);
    let gvol = GpuVolume::pack(ctx, vol.grid, c, &ctx.upload(vol.v), &logits, false)?;
    let seg = grad_seg.is_some();
    let mut parts = Vec::new();
    for (first, count, _) in groups(ctx, cameras, c)? {
        let mut prep = prepare(vol.grid, &cameras[first..first + count], far);
        prep.params.has_seg_grad = seg as u32;
        let gd = ctx.upload(&grad_depth[first..first + count].concat());
        let gsd = ctx.upload(&grad_seg.map_or(vec![0.0; 4], |g| g[first..first + count].concat()));
        parts.push((prep, gd, gsd));
    }
    let gv = ctx.scratch(vol.v.len() as u64 * 4);
    let gs = ctx.scratch(vol.s.len() as u64 * 4);
    let parts: Vec<_> = parts
        .iter()
        .map(|(p, d, s)| (p, d.gpu_buffer(), s.gpu_buffer()))
        .collect();
    record_backward(ctx, &gvol, &logits, cameras, far, seg, &parts, &gv, &gs)?;
    let grad_v = ctx.read(&gv, vol.v.len())?;
    let grad_s = ctx.read(&gs, vol.s.len())?;
    Ok((grad_v, grad_s))
}

/// No `|d_k - A_k|` of a ray exceeds this: the far plane or the camera depth of the grid's
/// farthest corner, whichever is larger (the fixed-point scale's bound).
fn reach(grid: &Grid, cameras: &[Camera], far: f32) -> f32 {
    let lo = glam::Vec3::from(grid.origin);
    let size = glam::Vec3::from(grid.dims.map(|d| d as f32)) * grid.voxel_size;
    let mut r = far;
    for cam in cameras {
        let from_world = cam.world_from_camera.inverse();
        for k in 0..8 {
            let corner =
                lo + size * glam::Vec3::new((k & 1) as f32, (k >> 1 & 1) as f32, (k >> 2) as f32);
            r = r.max(from_world.transform_point3(corner).z.abs());
        }
    }
    r * 1.01
}

/// Record the backward pass of one gradient: `parts` are the dispatch groups (parameters with
/// `has_seg_grad` set, depth and seg gradients), `gv` (X,Y,Z) and `gs` (X,Y,Z,C) receive dL/dV
/// and dL/ds. `logits` are the volume's `s` (X,Y,Z,C), from which `finish` takes the softmax's
/// Jacobian in f32 (the rows hold 16-bit probabilities).
#[allow(clippy::too_many_arguments)]
fn record_backward(
    ctx: &GpuContext,
    vol: &GpuVolume,
    logits: &impl crate::gpu::Buffered,
    cameras: &[Camera],
    far: f32,
    seg: bool,
    parts: &[(&Prepared, &wgpu::Buffer, &wgpu::Buffer)],
    gv: &impl crate::gpu::Buffered,
    gs: &impl crate::gpu::Buffered,
) -> Result<()> {
    let missing = crate::gpu::BACKWARD_FEATURES - ctx.features;
    if !missing.is_empty() {
        bail!(
            "the projection layer's backward pass needs {missing:?}, which adapter {:?} lacks",
            ctx.info.name
        );
    }
    let (n, c) = (vol.grid.voxels() as u64, vol.channels as u64);
    let need = n * if seg { c } else { 1 } * 8;
    if need > ctx.max_binding() {
        bail!(
            "grid {:?} x {c} classes is too large for the layer's backward pass (its sums need {} MiB in one binding)",
            vol.grid.dims,
            need >> 20
        );
    }
    let bounds = ctx.zeroed(8);
    let acc_v = ctx.zeroed(n * 8);
    let acc_w = ctx.zeroed(if seg { n * c * 8 } else { 8 });
    let reach = reach(&vol.grid, cameras, far);
    let rays_total: u32 = parts.iter().map(|p| p.0.pixels).sum();
    let params = |prep: &Prepared| Params {
        reach,
        rays_total,
        has_seg_grad: seg as u32,
        ..prep.params
    };
    for (prep, gd, gsd) in parts {
        launch(
            ctx,
            vol.channels,
            kernels::project_backward::BOUND,
            &params(prep),
            &[at(3, *gd), at(4, *gsd), at(7, &bounds)],
            crate::gpu::groups((prep.pixels as usize).div_ceil(64)),
        )?;
    }
    // Rays of most grids fit the kernel's per-ray history of steps; longer ones take the
    // two-walk form.
    let d = vol.grid.dims;
    let entry = if (d[0] + d[1] + d[2]) as usize <= HIST_VOXELS + 2 {
        kernels::project_backward::BACKWARD
    } else {
        kernels::project_backward::BACKWARD_LONG
    };
    for (prep, gd, gsd) in parts {
        launch(
            ctx,
            vol.channels,
            entry,
            &params(prep),
            &[
                Bind::data(1, &prep.cams),
                Bind::texture(2, &vol.row_tex[0].1),
                Bind::texture(11, &vol.row_tex[1].1),
                Bind::texture(12, &vol.row_tex[2].1),
                at(3, *gd),
                at(4, *gsd),
                at(5, &acc_v),
                at(6, &acc_w),
                at(7, &bounds),
            ],
            Groups::Spill(prep.pixels.div_ceil(PIXEL_BLOCK) as u64),
        )?;
    }
    let fin = params(&prepare(&vol.grid, &[], far));
    launch(
        ctx,
        vol.channels,
        kernels::project_backward::FINISH,
        &fin,
        &[
            at(5, &acc_v),
            at(6, &acc_w),
            at(7, &bounds),
            at(8, gv),
            at(9, gs),
            at(10, logits),
        ],
        crate::gpu::groups(n as usize),
    )
}

/// Which output of the layer a tape node carries.
#[derive(Clone, Copy, PartialEq)]
enum Output {
    Depth,
    Seg,
}

/// The projection layer on the tape (the joint training's path from the 2-D losses into the
/// volume net): `v` (the grid's voxels, `[X][Y][Z]`) and logits `s` (`[X][Y][Z][C]`) into
/// every camera of `cameras` (one size, one dispatch group): depth (K, 1, H, W) and class
/// probabilities (K, H*W, C). Each output's backward runs the layer's backward kernel with
/// that output's gradient.
pub fn project_on_tape(
    t: &crate::nn::tape::Tape,
    grid: &Grid,
    channels: usize,
    v: &crate::nn::tape::Var,
    s: &crate::nn::tape::Var,
    cameras: &[Camera],
    far: f32,
) -> Result<(crate::nn::tape::Var, crate::nn::tape::Var)> {
    use crate::nn::Tensor;
    let ctx = t.ctx();
    let n = grid.voxels();
    let c = channels;
    if v.numel() != n || s.numel() != n * c || c == 0 || c > MAX_C {
        bail!(
            "the layer takes V of {n} voxels and S of {n} x C (C <= {MAX_C}) logits, got {:?} and {:?}",
            v.shape,
            s.shape
        );
    }
    let Some(first) = cameras.first() else {
        bail!("no camera to project into");
    };
    if cameras
        .iter()
        .any(|k| (k.width, k.height) != (first.width, first.height))
    {
        bail!("the cameras of one projection must share one size");
    }
    if groups(ctx, cameras, c)?.len() != 1 {
        bail!(
            "{} cameras do not fit one projection dispatch",
            cameras.len()
        );
    }
    let (k, h, w) = (cameras.len(), first.height as usize, first.width as usize);
    let prep = prepare(grid, cameras, far);
    let vol = Arc::new(GpuVolume::pack(ctx, grid, c, &**v, &**s, false)?);
    let depth = Tensor::empty(ctx, &[k, 1, h, w])?;
    let seg = Tensor::empty(ctx, &[k, h * w, c])?;
    record_forward(ctx, &vol, &prep, &depth, &seg)?;
    let record = |out: Tensor, which: Output| {
        let (vol, logits) = (vol.clone(), s.clone());
        let (vshape, sshape) = (v.shape.clone(), s.shape.clone());
        let cameras = cameras.to_vec();
        let prep = prepare(grid, &cameras, far);
        let pixels = prep.pixels as usize;
        t.record(&[v, s], out, move |ctx, g| {
            let gv = Tensor::empty(ctx, &vshape)?;
            let gs = Tensor::empty(ctx, &sshape)?;
            let seg = which == Output::Seg;
            let zero = Tensor::zeros(ctx, &[if seg { pixels } else { 1 }])?;
            let (gd, gsd) = if seg { (&zero, g) } else { (g, &zero) };
            record_backward(
                ctx,
                &vol,
                &*logits,
                &cameras,
                far,
                seg,
                &[(&prep, gd.gpu_buffer(), gsd.gpu_buffer())],
                &gv,
                &gs,
            )?;
            Ok(vec![Some(gv), Some(gs)])
        })
    };
    Ok((record(depth, Output::Depth), record(seg, Output::Seg)))
}
