//! `Area(P)` of a growing cloud at fixed cameras, kept up to date as points are appended
//! (`cover_delta` and `count_holes` in `shaders/splat.wgsl`): what the method measures after
//! every step at its 20 action views, where the cloud grows by a few thousand points a step.
//!
//! How it works: per pixel of every camera the number of footprints that cover it (u32), and
//! for the adaptive footprint the density counts of the points covered so far. An update after
//! points were appended counts the new points into a copy of the density counts, then one pass
//! over the cloud changes the pixel counts: each new point adds its footprint; each old point
//! whose cell's count changed (and with it its radius) takes its old footprint away and adds its
//! new one; every other point returns at once. Holes are the pixels at zero, counted per band
//! as the splat's resolve does. All of it is integer, so the counts after any sequence of
//! appends are those of covering the whole cloud at once: [`hole_counts`] is a fresh coverage
//! updated once, and equals the splat's holes (tests compare). Where the cloud's size moves the
//! density hash to another table size, an update starts over from no points.

use super::region::Holes;
use super::splat::{
    band_block, group_mask, pixel_limit, plan_groups, point_groups, read_holes, Band, CamBand,
    Footprint, GpuCloud, Params, RESOLVE_BLOCK,
};
use crate::camera::Camera;
use crate::gpu::kernels;
use crate::gpu::{at, Bind, GpuBuffer, GpuContext, Groups};
use anyhow::{bail, Result};

/// Per-pixel footprint counts of one group of bands.
struct Group {
    bands: Vec<Band>,
    block: Vec<CamBand>,
    pixels: u32,
    covered: GpuBuffer,
    /// Which pixels' holes are recoverable (a dummy without masks).
    mask: GpuBuffer,
}

/// The hole counts of one cloud at fixed cameras, updated as the cloud grows (module docs).
pub struct Coverage {
    cameras: Vec<Camera>,
    fp: Footprint,
    groups: Vec<Group>,
    /// Density counts of the covered points (adaptive footprint), `hash_size` entries.
    counts: GpuBuffer,
    hash_size: usize,
    /// Points of the cloud covered so far: the next update covers those after them.
    points: usize,
    /// Whether holes count as recoverable only where the groups' masks say.
    masked: bool,
}

impl Coverage {
    /// No points covered yet at `cameras` (every pixel a hole).
    pub fn new(ctx: &GpuContext, cameras: &[Camera], fp: &Footprint) -> Result<Self> {
        Self::with_limit(ctx, cameras, fp, pixel_limit(ctx, 4))
    }

    /// [`Self::new`] with an explicit pixel limit per count buffer (tests force bands).
    pub fn with_limit(
        ctx: &GpuContext,
        cameras: &[Camera],
        fp: &Footprint,
        max_pixels: u32,
    ) -> Result<Self> {
        for (i, c) in cameras.iter().enumerate() {
            c.validate(&format!("camera {i}"))?;
        }
        fp.validate()?;
        let groups = plan_groups(cameras, max_pixels)?
            .into_iter()
            .map(|bands| {
                let (block, pixels) = band_block(&bands, cameras);
                Group {
                    bands,
                    block,
                    pixels,
                    covered: ctx.zeroed(pixels as u64 * 4),
                    mask: ctx.zeroed(16),
                }
            })
            .collect();
        Ok(Coverage {
            cameras: cameras.to_vec(),
            fp: *fp,
            groups,
            counts: ctx.zeroed(16),
            hash_size: 0,
            points: 0,
            masked: false,
        })
    }

    /// Count apart the holes that `recoverable` marks, one mask per camera of its pixels
    /// (row-major; [`super::region`]), in [`Holes::recoverable`].
    pub fn with_recoverable(
        mut self,
        ctx: &GpuContext,
        recoverable: Option<&[Vec<bool>]>,
    ) -> Result<Self> {
        for g in &mut self.groups {
            g.mask = group_mask(ctx, &g.bands, g.pixels, &self.cameras, recoverable)?;
        }
        self.masked = recoverable.is_some();
        Ok(self)
    }

    /// Points covered so far.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Cover what was appended to `cloud` since the last update (all of it the first time) and
    /// return the hole pixels per camera (all, and recoverable). `cloud` must be the one this
    /// coverage has followed, grown only by [`GpuCloud::append`].
    pub fn update(&mut self, ctx: &GpuContext, cloud: &GpuCloud) -> Result<Holes> {
        let n = cloud.len();
        if n < self.points {
            bail!(
                "a coverage follows one growing cloud: it covered {} points, the cloud has {n}",
                self.points
            );
        }
        let base = Params::new(&self.fp, n);
        let adaptive = self.fp.is_adaptive();
        let hash_size = if adaptive {
            base.hash_mask as usize + 1
        } else {
            4
        };
        if hash_size != self.hash_size {
            // Another density table: every radius may change, so start over.
            self.counts = ctx.zeroed(hash_size as u64 * 4);
            self.hash_size = hash_size;
            if self.points > 0 {
                self.points = 0;
                for g in &self.groups {
                    ctx.clear(&g.covered);
                }
            }
        }
        if n > self.points {
            self.cover_new(ctx, cloud, &base, adaptive)?;
            self.points = n;
        }
        self.hole_counts(ctx, &base.masked(self.masked))
    }

    /// The density counts of the new points, then the footprints that change.
    fn cover_new(
        &self,
        ctx: &GpuContext,
        cloud: &GpuCloud,
        base: &Params,
        adaptive: bool,
    ) -> Result<()> {
        // The part of each chunk (points, global index of its first) after the covered points.
        let first_new = |n: u32, b: u32| (self.points.saturating_sub(b as usize) as u32).min(n);
        // The counts before (read only where old points exist).
        let old_counts = if adaptive && self.points > 0 {
            let bytes = self.hash_size as u64 * 4;
            let old = ctx.scratch(bytes);
            ctx.copy(&self.counts, 0, &old, 0, bytes);
            old
        } else {
            ctx.zeroed(16)
        };
        if adaptive {
            for (buf, n, b) in cloud.chunks() {
                let first = first_new(n, b);
                if first < n {
                    let p = Params {
                        num_points: n,
                        base_index: b,
                        first,
                        ..*base
                    };
                    ctx.dispatch_with(
                        kernels::splat::COUNT,
                        &p.constants(),
                        &p,
                        &[at(2, buf), at(4, &self.counts)],
                        point_groups(n - first),
                    )?;
                }
            }
        }
        for g in &self.groups {
            for (buf, n, b) in cloud.chunks() {
                // Fixed footprints never change: only the new points need a pass.
                let first = if adaptive { 0 } else { first_new(n, b) };
                if first == n {
                    continue;
                }
                let p = Params {
                    num_points: n,
                    base_index: b,
                    num_cameras: g.bands.len() as u32,
                    first,
                    old_points: self.points as u32,
                    ..*base
                };
                ctx.dispatch_with(
                    kernels::splat::COVER_DELTA,
                    &p.constants(),
                    &p,
                    &[
                        Bind::data(1, &g.block),
                        at(2, buf),
                        at(4, &self.counts),
                        at(9, &g.covered),
                        at(10, &old_counts),
                    ],
                    point_groups(n - first),
                )?;
            }
        }
        Ok(())
    }

    /// Hole pixels per camera: the pixels no footprint covers.
    fn hole_counts(&self, ctx: &GpuContext, base: &Params) -> Result<Holes> {
        let mut reads = Vec::new();
        for g in &self.groups {
            let holes = ctx.zeroed(2 * g.bands.len() as u64 * 4);
            let p = Params {
                num_cameras: g.bands.len() as u32,
                ..*base
            };
            ctx.dispatch_with(
                kernels::splat::COUNT_HOLES,
                &p.constants(),
                &p,
                &[
                    Bind::data(1, &g.block),
                    at(8, &holes),
                    at(9, &g.covered),
                    at(11, &g.mask),
                ],
                Groups::Spill((g.pixels / RESOLVE_BLOCK) as u64),
            )?;
            reads.push(holes);
        }
        read_holes(
            ctx,
            self.groups
                .iter()
                .zip(&reads)
                .map(|(g, h)| (&g.bands[..], h)),
            self.cameras.len(),
        )
    }
}

/// Hole pixels per camera of `cloud` splatted with `fp`, without the maps: the footprints only
/// count the pixels they cover (no depth test, no z-buffer, no resolve), so the counts equal
/// [`super::splat::SplatResult::hole_counts`] at a fraction of the cost. `Area(P)` where no one
/// looks at the maps; [`Coverage`] keeps it for a growing cloud.
pub fn hole_counts(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
) -> Result<Vec<u64>> {
    Ok(Coverage::new(ctx, cameras, fp)?.update(ctx, cloud)?.all)
}

/// [`hole_counts`] with an explicit pixel limit per count buffer (tests force bands).
pub fn hole_counts_with_limit(
    ctx: &GpuContext,
    cloud: &GpuCloud,
    cameras: &[Camera],
    fp: &Footprint,
    max_pixels: u32,
) -> Result<Vec<u64>> {
    Ok(Coverage::with_limit(ctx, cameras, fp, max_pixels)?
        .update(ctx, cloud)?
        .all)
}
