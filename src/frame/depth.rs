//! Depth as sensors give it, and colour in the depth camera: a 16-bit PNG at any scale (units a
//! metre) or a float32 `.npy` in metres (H, W); 0, NaN and infinities are missing; flying pixels
//! (the mixed depths a sensor reports across an object's edge, which back-project to points in
//! mid-air) dropped; a colour or label image of another resolution resampled into the depth
//! camera.

use super::camera::Pinhole;
use crate::formats::png::{DepthImage, LabelImage, RgbImage};
use crate::formats::{npy, png};
use anyhow::{bail, Result};
use std::path::Path;

/// A depth file: `.npy` (float32 metres) or a 16-bit PNG in `scale` units a metre. Missing
/// values (0, NaN, infinite, negative) are 0 in the result; their count comes with it.
pub fn read(path: &Path, scale: f32) -> Result<(DepthImage, usize)> {
    let img = if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
    {
        let a = npy::read(path)?;
        let [h, w] = a.shape[..] else {
            bail!(
                "{}: a depth .npy is (height, width) float32 metres, found shape {:?}",
                path.display(),
                a.shape
            );
        };
        if w == 0 || h == 0 || w > 8192 || h > 8192 {
            bail!(
                "{}: depth of {w}x{h} pixels (at most 8192 a side)",
                path.display()
            );
        }
        DepthImage {
            width: w as u32,
            height: h as u32,
            data: a.data,
        }
    } else {
        png::read_depth(path, scale)?
    };
    let mut img = img;
    let mut missing = 0;
    for d in &mut img.data {
        if !(d.is_finite() && *d > 0.0) {
            *d = 0.0;
            missing += 1;
        }
    }
    Ok((img, missing))
}

/// Drop flying pixels: a pixel whose depth agrees (within `max(2 cm, 3%)`) with fewer than 3 of
/// its 8 neighbours that have depth, where at least one neighbour has depth. A pixel on a
/// surface's edge agrees with those on its own side; one interpolated between a near and a far
/// surface agrees with neither. Returns how many were dropped.
pub fn drop_flying(d: &mut DepthImage) -> usize {
    let (w, h) = (d.width as i64, d.height as i64);
    let src = d.data.clone();
    let at = |x: i64, y: i64| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            src[(y * w + x) as usize]
        }
    };
    let mut dropped = 0;
    for y in 0..h {
        for x in 0..w {
            let z = at(x, y);
            if z <= 0.0 {
                continue;
            }
            let tol = (0.02f32).max(0.03 * z);
            let (mut with, mut agree) = (0, 0);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let n = at(x + dx, y + dy);
                if n > 0.0 {
                    with += 1;
                    if (n - z).abs() <= tol {
                        agree += 1;
                    }
                }
            }
            if with > 0 && agree < 3.min(with) {
                d.data[(y * w + x) as usize] = 0.0;
                dropped += 1;
            }
        }
    }
    dropped
}

/// Where depth pixel `(u, v)`'s ray meets the colour image: through `rgb_cam` when given (both
/// cameras at the same centre and orientation, as registered RGB-D sensors are), else by the
/// images' size ratio (the same field of view).
fn colour_at(
    u: f32,
    v: f32,
    depth_cam: &Pinhole,
    rgb_cam: Option<&Pinhole>,
    (dw, dh): (u32, u32),
    (cw, ch): (u32, u32),
) -> (f32, f32) {
    match rgb_cam {
        Some(c) => (
            c.fx * (u - depth_cam.cx) / depth_cam.fx + c.cx,
            c.fy * (v - depth_cam.cy) / depth_cam.fy + c.cy,
        ),
        None => (u * cw as f32 / dw as f32, v * ch as f32 / dh as f32),
    }
}

/// The colour image in the depth camera's pixels (bilinear, at pixel centres; black outside).
pub fn resample_rgb(
    rgb: &RgbImage,
    depth_cam: &Pinhole,
    rgb_cam: Option<&Pinhole>,
    (w, h): (u32, u32),
) -> RgbImage {
    let (cw, ch) = (rgb.width as i64, rgb.height as i64);
    let px = |x: i64, y: i64| rgb.data[(y.clamp(0, ch - 1) * cw + x.clamp(0, cw - 1)) as usize];
    let data = (0..w * h)
        .map(|i| {
            let (u, v) = ((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
            let (x, y) = colour_at(u, v, depth_cam, rgb_cam, (w, h), (rgb.width, rgb.height));
            if x < 0.0 || y < 0.0 || x > cw as f32 || y > ch as f32 {
                return [0; 3];
            }
            let (fx, fy) = (x - 0.5, y - 0.5);
            let (x0, y0) = (fx.floor() as i64, fy.floor() as i64);
            let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
            let mut out = [0u8; 3];
            for (k, o) in out.iter_mut().enumerate() {
                let c = |x, y| px(x, y)[k] as f32;
                let top = c(x0, y0) * (1.0 - ax) + c(x0 + 1, y0) * ax;
                let bottom = c(x0, y0 + 1) * (1.0 - ax) + c(x0 + 1, y0 + 1) * ax;
                *o = (top * (1.0 - ay) + bottom * ay).round().clamp(0.0, 255.0) as u8;
            }
            out
        })
        .collect();
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

/// A label image in the depth camera's pixels (nearest; 0 outside).
pub fn resample_labels(
    l: &LabelImage,
    depth_cam: &Pinhole,
    rgb_cam: Option<&Pinhole>,
    (w, h): (u32, u32),
) -> LabelImage {
    let data = (0..w * h)
        .map(|i| {
            let (u, v) = ((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
            let (x, y) = colour_at(u, v, depth_cam, rgb_cam, (w, h), (l.width, l.height));
            if x < 0.0 || y < 0.0 || x >= l.width as f32 || y >= l.height as f32 {
                0
            } else {
                l.data[y as usize * l.width as usize + x as usize]
            }
        })
        .collect();
    LabelImage {
        width: w,
        height: h,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_between_two_surfaces_is_flying() {
        // a near plane (1 m) left, a far one (3 m) right, one pixel of 2 m between
        let (w, h) = (9u32, 5u32);
        let mut d = DepthImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| match i % w {
                    0..=3 => 1.0,
                    4 => 2.0,
                    _ => 3.0,
                })
                .collect(),
        };
        // only the middle row's edge pixel is mixed
        for y in 0..h {
            if y != 2 {
                d.data[(y * w + 4) as usize] = 1.0;
            }
        }
        let n = drop_flying(&mut d);
        assert_eq!(n, 1);
        assert_eq!(d.data[(2 * w + 4) as usize], 0.0);
        // the surfaces' own edges stay
        assert!(d.data.iter().filter(|&&z| z > 0.0).count() == (w * h - 1) as usize);
    }

    #[test]
    fn colour_at_twice_the_resolution_lands_on_the_same_rays() {
        // the colour camera at twice the depth camera's resolution, on the same rays
        let pinhole =
            |f: f32, w: u32, h: u32| Pinhole::sized(f, f, w as f32 / 2.0, h as f32 / 2.0, w, h);
        let (depth, colour) = (pinhole(100.0, 16, 12), pinhole(200.0, 32, 24));
        // each 2x2 block of the colour image one colour: the depth pixel sees that colour
        let rgb = RgbImage {
            width: 32,
            height: 24,
            data: (0..32 * 24)
                .map(|i| {
                    let (x, y) = ((i % 32) / 2, (i / 32) / 2);
                    [(x * 10) as u8, (y * 10) as u8, 7]
                })
                .collect(),
        };
        for cam in [Some(&colour), None] {
            let r = resample_rgb(&rgb, &depth, cam, (16, 12));
            for y in 0..12u32 {
                for x in 0..16u32 {
                    assert_eq!(
                        r.data[(y * 16 + x) as usize],
                        [(x * 10) as u8, (y * 10) as u8, 7]
                    );
                }
            }
        }
    }
}
