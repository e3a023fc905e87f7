//! Turntable strips: a cloud splatted from 8 azimuths (45 degrees apart) around its bounding
//! sphere's centre, side by side in one image (`cssc view`, the benchmark's per-scene strips).
//!
//! How it works: the cameras sit at 1.6 bounding radii from the centre, 25 degrees above it
//! (world Y up), looking at the centre with a 60 degree field of view; azimuth 0 faces `front`
//! (the input camera's side, so the first tile looks into the room as the input did) or +Z. Each
//! tile is one [`splat_cloud`] view with the default footprint; holes are white. A strip of
//! several clouds (input, completion, ground truth) uses one set of cameras for all, so the
//! tiles line up.

use super::splat::{splat_cloud, Footprint};
use crate::camera::{Camera, Intrinsics};
use crate::cloud::PointCloud;
use crate::gpu::GpuContext;
use crate::plot::Canvas;
use anyhow::{bail, Context, Result};
use glam::Vec3;

pub const AZIMUTHS: usize = 8;

/// The 8 turntable cameras of `cloud` (tiles of `w` x `h`).
pub fn cameras(cloud: &PointCloud, front: Option<Vec3>, w: u32, h: u32) -> Result<Vec<Camera>> {
    let (centre, radius) = cloud
        .bounding_sphere()
        .context("the cloud has no points to look at")?;
    if !(radius > 0.0) {
        bail!("the cloud has no extent (all points coincide)");
    }
    let mut z = front.map_or(Vec3::Z, |f| f - centre);
    z.y = 0.0;
    let z = if z.length() < 1e-6 {
        Vec3::Z
    } else {
        z.normalize()
    };
    let x = Vec3::Y.cross(z);
    let (d, el) = (1.6 * radius, 25f32.to_radians());
    let f = w as f32 / 2.0 / (30f32.to_radians()).tan();
    let intr = Intrinsics {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: w as f32 / 2.0,
        cy: h as f32 / 2.0,
    };
    (0..AZIMUTHS)
        .map(|k| {
            let a = (k as f32 * 360.0 / AZIMUTHS as f32).to_radians();
            let dir = (z * a.cos() + x * a.sin()) * el.cos() + Vec3::Y * el.sin();
            Camera::look_at(centre + dir * d, centre, Vec3::Y, intr)
        })
        .collect()
}

/// Height of the strip's title bands: the strip's title, the columns' azimuths, each row's
/// name.
const BAND: usize = 16;

/// One row of tiles per cloud, all from `cams`, with titles drawn in: `title` (when given)
/// above, each column's azimuth, and each row's name (when `names` has one) with its number of
/// points.
pub fn strip(
    ctx: &GpuContext,
    clouds: &[&PointCloud],
    names: &[&str],
    title: Option<&str>,
    cams: &[Camera],
) -> Result<Canvas> {
    let (w, h) = (cams[0].width as usize, cams[0].height as usize);
    let head = BAND * (1 + title.is_some() as usize);
    let mut c = Canvas::new(w * cams.len(), head + (h + BAND) * clouds.len());
    if let Some(t) = title {
        c.title(4, 0, c.w - 8, BAND, t);
    }
    for k in 0..cams.len() {
        let deg = k * 360 / cams.len();
        c.title(
            k * w + 4,
            head - BAND,
            w - 8,
            BAND,
            &format!("AZIMUTH {deg}"),
        );
    }
    for (r, cloud) in clouds.iter().enumerate() {
        let y0 = head + r * (h + BAND);
        let maps = splat_cloud(ctx, cloud, cams, &Footprint::default())?;
        for (k, m) in maps.iter().enumerate() {
            let px: Vec<[u8; 3]> = (0..w * h)
                .map(|i| if m.depth[i] > 0.0 { m.rgb[i] } else { [255; 3] })
                .collect();
            c.blit(k * w, y0 + BAND, w, h, &px);
        }
        let name = names.get(r).map_or(String::new(), |n| format!("{n}, "));
        c.title(
            4,
            y0,
            c.w - 8,
            BAND,
            &format!("{name}{} POINTS", cloud.len()),
        );
    }
    Ok(c)
}
