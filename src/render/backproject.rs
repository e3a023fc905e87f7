//! Back-projection (`shaders/backproject.wgsl`): every pixel with a valid depth becomes a point at
//! its pixel centre `(i + 0.5, j + 0.5)`, `x = (u - cx) z / fx`, `y = (v - cy) z / fy`, moved to
//! the world by `world_from_camera`, with the pixel's color and label. Points come out in
//! row-major pixel order on both the GPU and the CPU reference [`backproject_cpu`].
//! An optional mask selects pixels (the method back-projects only inpainted hole pixels).

use crate::camera::{Camera, GpuPinhole};
use crate::cloud::{pack_attr, PointCloud};
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::gpu::kernels;
use crate::gpu::{at, Bind, GpuBuffer, GpuContext, Groups};
use anyhow::{bail, Result};

/// The images one back-projection reads.
pub struct RgbdInput<'a> {
    pub depth: &'a DepthImage,
    pub rgb: Option<&'a RgbImage>,
    pub label: Option<&'a LabelImage>,
    /// Pixels to emit (non-zero = yes); `None` = all.
    pub mask: Option<&'a [u8]>,
}

impl RgbdInput<'_> {
    /// Check every image matches the camera's size.
    pub fn validate(&self, cam: &Camera) -> Result<()> {
        cam.validate("camera")?;
        let want = (cam.width, cam.height);
        let check = |what: &str, w: u32, h: u32| {
            if (w, h) != want {
                bail!("{what} is {w}x{h} but the camera is {}x{}", want.0, want.1);
            }
            Ok(())
        };
        check("depth image", self.depth.width, self.depth.height)?;
        if let Some(r) = self.rgb {
            check("RGB image", r.width, r.height)?;
        }
        if let Some(l) = self.label {
            check("label image", l.width, l.height)?;
        }
        if let Some(m) = self.mask {
            if m.len() != cam.pixels() {
                bail!(
                    "mask has {} pixels but the camera has {}",
                    m.len(),
                    cam.pixels()
                );
            }
        }
        Ok(())
    }

    pub(super) fn attr(&self, p: usize) -> u32 {
        let c = self.rgb.map_or([128, 128, 128], |r| r.data[p]);
        let l = self.label.map_or(0, |l| l.data[p]);
        pack_attr(c, l)
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    cam: GpuPinhole,
    use_mask: u32,
    /// Image row of the band's first row (the band's height is `cam.height`).
    row0: u32,
    _pad: [u32; 2],
}

/// Back-project on the GPU and read the points back. Images whose points would not fit one
/// storage binding (16 bytes a pixel: 4096x4096 needs 256 MiB, lavapipe binds 128 MiB) go in
/// bands of rows, each its own dispatch and read-back; the points come out in the same order.
pub fn backproject(ctx: &GpuContext, inp: &RgbdInput, cam: &Camera) -> Result<PointCloud> {
    inp.validate(cam)?;
    let w = cam.width as usize;
    let band = (ctx.max_binding() / (w as u64 * 16)).min(cam.height as u64) as u32;
    if band == 0 {
        bail!(
            "one {}-pixel row of points needs {} MiB, over the device's {} MiB storage binding limit",
            cam.width,
            (w as u64 * 16) >> 20,
            ctx.max_binding() >> 20
        );
    }
    let mut packed: Vec<[u32; 4]> = Vec::new();
    for row0 in (0..cam.height).step_by(band as usize) {
        let rows = band.min(cam.height - row0);
        let px = row0 as usize * w..(row0 + rows) as usize * w;
        let attr: Vec<u32> = px.clone().map(|p| inp.attr(p)).collect();
        let depth = ctx.upload(&inp.depth.data[px.clone()]);
        let attr = ctx.upload(&attr);
        let mask = inp.mask.map(|m| {
            ctx.upload(
                &m[px.clone()]
                    .iter()
                    .map(|&v| v as u32)
                    .collect::<Vec<u32>>(),
            )
        });
        let (out, total) = backproject_band(ctx, &depth, &attr, mask.as_deref(), cam, row0, rows)?;
        packed.extend(ctx.read::<[u32; 4]>(&out, total)?);
    }
    let mut cloud = PointCloud::from_packed(&packed);
    cloud.has_labels = inp.label.is_some();
    Ok(cloud)
}

/// Back-project images already on the GPU: `depth` (f32 per pixel, meters), `attr` (packed
/// color and label per pixel, [`pack_attr`]) and an optional `mask` (u32 per pixel, non-zero =
/// emit). Returns the packed points (in row-major pixel order) and their count; only the count
/// is read back.
pub fn backproject_buffers(
    ctx: &GpuContext,
    depth: &wgpu::Buffer,
    attr: &wgpu::Buffer,
    mask: Option<&wgpu::Buffer>,
    cam: &Camera,
) -> Result<(GpuBuffer, usize)> {
    cam.validate("camera")?;
    backproject_band(ctx, depth, attr, mask, cam, 0, cam.height)
}

/// Rows `row0 .. row0 + rows` of `cam`'s image, whose pixels `depth`, `attr` and `mask` hold
/// (row-major, the band only).
fn backproject_band(
    ctx: &GpuContext,
    depth: &wgpu::Buffer,
    attr: &wgpu::Buffer,
    mask: Option<&wgpu::Buffer>,
    cam: &Camera,
    row0: u32,
    rows: u32,
) -> Result<(GpuBuffer, usize)> {
    let n = cam.width as u64 * rows as u64;
    if n * 16 > ctx.max_binding() {
        bail!(
            "the points of a {}x{} image need {} MiB, over the device's {} MiB storage binding limit",
            cam.width,
            rows,
            (n * 16) >> 20,
            ctx.max_binding() >> 20
        );
    }
    let mut pinhole = GpuPinhole::world_from_camera(cam);
    pinhole.height = rows;
    let params = Params {
        cam: pinhole,
        use_mask: mask.is_some() as u32,
        row0,
        _pad: [0; 2],
    };
    let cam = &Camera {
        height: rows,
        ..*cam
    };
    let no_mask = ctx.zeroed(16);
    let mask = mask.unwrap_or(&no_mask);
    let counts = ctx.zeroed((cam.height as u64 + 1) * 4);
    let out = ctx.zeroed(n * 16);
    // every entry binds what it uses of the family's set
    let binds = [
        Bind::buf(1, depth),
        Bind::buf(2, attr),
        Bind::buf(3, mask),
        at(4, &counts),
        at(5, &out),
    ];
    for (entry, wgs) in [
        (
            kernels::backproject::COUNT_ROWS,
            crate::gpu::groups(cam.height as usize),
        ),
        (kernels::backproject::SCAN_ROWS, Groups::Spill(1)),
        (
            kernels::backproject::EMIT_ROWS,
            crate::gpu::groups(cam.height as usize),
        ),
    ] {
        ctx.dispatch(entry, &params, &binds, wgs)?;
    }
    // Only the total (the last row offset) comes back.
    let total = ctx.read_at::<u32>(&counts, cam.height as usize, 1)?[0] as usize;
    Ok((out, total))
}
