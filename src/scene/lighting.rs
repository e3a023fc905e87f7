//! Other lighting for a rendered input view (`cssc dataset --lighting S`): the renderer draws
//! albedo only, so every generated room is lit the same; rooms "rendered differently" test
//! whether the segmentation net holds up.
//!
//! How it works: per scene a point light somewhere under the ceiling, Lambertian shading
//! `max(0, n.l)` with a distance falloff `1 / (1 + (d / 2.5 m)^2)` (normals from the depth
//! image's neighbours in camera coordinates), an ambient share, a colour cast per channel and an
//! exposure, all drawn from the scene's seed. `S` in [0, 1] mixes the light in:
//! `rgb' = rgb * ((1 - S) + S * light)`, the light scaled so its mean over the image is the
//! exposure. Pixels without depth keep their colour.

use crate::camera::Camera;
use crate::formats::png::{DepthImage, RgbImage};
use crate::rng::Rng;
use glam::Vec3;
use rayon::prelude::*;

/// `rgb` relit with strength `s` by a light drawn from `seed` in a room of `size` (floor plan
/// x in [0, size.x], z in [0, size.z], ceiling at size.y).
pub fn relight(
    rgb: &mut RgbImage,
    depth: &DepthImage,
    cam: &Camera,
    size: Vec3,
    s: f32,
    seed: u64,
) {
    if s <= 0.0 {
        return;
    }
    let mut rng = Rng::new(seed ^ 0x1167_7a11);
    let light_w = Vec3::new(
        rng.range(0.15, 0.85) * size.x,
        size.y - rng.range(0.1, 0.4),
        rng.range(0.15, 0.85) * size.z,
    );
    let ambient = rng.range(0.15, 0.4);
    let cast = Vec3::new(
        rng.range(0.8, 1.2),
        rng.range(0.85, 1.15),
        rng.range(0.75, 1.25),
    );
    let exposure = rng.range(0.6, 1.4);
    let light = cam.camera_from_world().transform_point3(light_w);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let point = |x: usize, y: usize| {
        let z = depth.data[y * w + x];
        (z > 0.0).then(|| {
            Vec3::new(
                (x as f32 + 0.5 - cam.cx) * z / cam.fx,
                (y as f32 + 0.5 - cam.cy) * z / cam.fy,
                z,
            )
        })
    };
    // the shading per pixel (None without depth)
    let shade: Vec<Option<f32>> = (0..w * h)
        .into_par_iter()
        .map(|p| {
            let (x, y) = (p % w, p / w);
            let q = point(x, y)?;
            let nb = |dx: isize, dy: isize| {
                let (u, v) = (x as isize + dx, y as isize + dy);
                if u < 0 || v < 0 || u >= w as isize || v >= h as isize {
                    return None;
                }
                point(u as usize, v as usize)
            };
            let tx = nb(1, 0).or(nb(-1, 0)).map(|r| r - q);
            let ty = nb(0, 1).or(nb(0, -1)).map(|r| r - q);
            let mut n = match (tx, ty) {
                (Some(a), Some(b)) => a.cross(b).normalize_or_zero(),
                _ => Vec3::ZERO,
            };
            if n.dot(q) > 0.0 {
                n = -n; // facing the camera
            }
            let to = light - q;
            let d = to.length().max(1e-3);
            let diffuse = n.dot(to / d).max(0.0) / (1.0 + (d / 2.5).powi(2));
            Some(ambient + (1.0 - ambient) * diffuse)
        })
        .collect();
    let (sum, lit) = shade
        .iter()
        .flatten()
        .fold((0.0f32, 0usize), |(s, n), &l| (s + l, n + 1));
    if lit == 0 {
        return;
    }
    let mean = sum / lit as f32;
    let scale = exposure / mean.max(1e-3);
    rgb.data.par_iter_mut().zip(&shade).for_each(|(c, sh)| {
        if let Some(l) = sh {
            let g = (1.0 - s) + s * l * scale;
            for k in 0..3 {
                let v = c[k] as f32 * g * ((1.0 - s) + s * cast[k]);
                c[k] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    #[test]
    fn relighting_changes_lit_pixels_only_and_nothing_at_zero() {
        let cam = Camera::look_at(
            Vec3::new(2.0, 1.5, 4.0),
            Vec3::new(2.0, 1.0, 0.0),
            Vec3::Y,
            Intrinsics::centred(64, 48, 50.0),
        )
        .unwrap();
        let n = 64 * 48;
        // a wall 3 m away in the left half of the image, nothing on the right
        let depth = DepthImage {
            width: 64,
            height: 48,
            data: (0..n)
                .map(|p| if p % 64 < 32 { 3.0 } else { 0.0 })
                .collect(),
        };
        let grey = RgbImage {
            width: 64,
            height: 48,
            data: vec![[128, 128, 128]; n],
        };
        let size = Vec3::new(4.0, 2.8, 5.0);
        let mut same = grey.clone();
        relight(&mut same, &depth, &cam, size, 0.0, 3);
        assert_eq!(same.data, grey.data);
        let mut lit = grey.clone();
        relight(&mut lit, &depth, &cam, size, 1.0, 3);
        let changed = (0..n).filter(|&p| lit.data[p] != grey.data[p]).count();
        assert!(changed > n / 4, "{changed}");
        for p in 0..n {
            if p % 64 >= 32 {
                assert_eq!(lit.data[p], grey.data[p], "no depth, no light");
            }
        }
        let mut again = grey.clone();
        relight(&mut again, &depth, &cam, size, 1.0, 3);
        assert_eq!(again.data, lit.data, "deterministic for a seed");
    }
}
