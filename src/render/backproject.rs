//! Back-projection (`shaders/backproject.wgsl`): every pixel with a valid depth becomes a point at
//! its pixel centre `(i + 0.5, j + 0.5)`, `x = (u - cx) z / fx`, `y = (v - cy) z / fy`, moved to
//! the world by `world_from_camera`, with the pixel's color and label. Points come out in
//! row-major pixel order on both the GPU and the CPU reference [`backproject_cpu`].
//! An optional mask selects pixels (the method back-projects only inpainted hole pixels).

use crate::camera::{Camera, GpuPinhole};
use crate::cloud::{pack_attr, PointCloud};
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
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
    _pad: [u32; 3],
}

/// Back-project on the GPU and read the points back.
pub fn backproject(ctx: &GpuContext, inp: &RgbdInput, cam: &Camera) -> Result<PointCloud> {
    inp.validate(cam)?;
    let n = cam.pixels();
    let attr: Vec<u32> = (0..n).map(|p| inp.attr(p)).collect();
    let depth = ctx.upload(&inp.depth.data);
    let attr = ctx.upload(&attr);
    let mask = inp
        .mask
        .map(|m| ctx.upload(&m.iter().map(|&v| v as u32).collect::<Vec<u32>>()));
    let (out, total) = backproject_buffers(ctx, &depth, &attr, mask.as_deref(), cam)?;
    let packed: Vec<[u32; 4]> = ctx.read(&out, total)?;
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
    let n = cam.pixels();
    if (n as u64) * 16 > ctx.max_binding() {
        bail!(
            "a {}x{} image exceeds the device's storage binding limit",
            cam.width,
            cam.height
        );
    }
    let params = Params {
        cam: GpuPinhole::world_from_camera(cam),
        use_mask: mask.is_some() as u32,
        _pad: [0; 3],
    };
    let no_mask = ctx.zeroed(16);
    let mask = mask.unwrap_or(&no_mask);
    let counts = ctx.zeroed((cam.height as u64 + 1) * 4);
    let out = ctx.zeroed(n as u64 * 16);
    // every entry binds what it uses of the family's set
    let binds = [
        Bind::buf(1, depth),
        Bind::buf(2, attr),
        Bind::buf(3, mask),
        at(4, &counts),
        at(5, &out),
    ];
    for (entry, wgs) in [
        ("count_rows", crate::gpu::groups(cam.height as usize)),
        ("scan_rows", Groups::Spill(1)),
        ("emit_rows", crate::gpu::groups(cam.height as usize)),
    ] {
        ctx.dispatch("backproject", entry, &params, &binds, wgs)?;
    }
    // Only the total (the last row offset) comes back.
    let total = ctx.read_at::<u32>(&counts, cam.height as usize, 1)?[0] as usize;
    Ok((out, total))
}
