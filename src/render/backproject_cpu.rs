//! CPU reference of [`backproject`](super::backproject): the same points in the same
//! (row-major pixel) order.

use super::backproject::RgbdInput;
use crate::camera::Camera;
use crate::cloud::PointCloud;
use anyhow::Result;

fn selected(inp: &RgbdInput, p: usize) -> bool {
    let d = inp.depth.data[p];
    d.is_finite() && d > 0.0 && inp.mask.is_none_or(|m| m[p] != 0)
}

/// CPU reference of the kernel: same arithmetic, same order.
pub fn backproject(inp: &RgbdInput, cam: &Camera) -> Result<PointCloud> {
    inp.validate(cam)?;
    let m = cam.world_from_camera;
    let rows: Vec<[f32; 4]> = (0..3).map(|i| m.row(i).to_array()).collect();
    let dot = |r: [f32; 4], c: [f32; 3]| r[0] * c[0] + r[1] * c[1] + r[2] * c[2] + r[3];
    let mut cloud = PointCloud::with_capacity(cam.pixels());
    cloud.has_labels = inp.label.is_some();
    let w = cam.width as usize;
    for p in 0..cam.pixels() {
        if !selected(inp, p) {
            continue;
        }
        let (i, j) = ((p % w) as f32, (p / w) as f32);
        let z = inp.depth.data[p];
        let x = ((i + 0.5 - cam.cx) * z) / cam.fx;
        let y = ((j + 0.5 - cam.cy) * z) / cam.fy;
        let c = [x, y, z];
        let (rgb, l) = crate::cloud::unpack_attr(inp.attr(p));
        cloud.push([dot(rows[0], c), dot(rows[1], c), dot(rows[2], c)], rgb, l);
    }
    Ok(cloud)
}
