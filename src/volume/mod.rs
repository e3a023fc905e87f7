//! The volume path: grids, voxelization and SSCNet's input encoding ([`voxelize`], [`tsdf`]),
//! and the differentiable projection layer ([`project`], f64 reference [`project_cpu`]).
//! Volumes are `[X][Y][Z]` (or `[X][Y][Z][C]`) float32 arrays over an axis-aligned [`Grid`].

pub mod project;
pub mod project_cpu;
pub mod tsdf;
pub mod tsdf_cpu;
pub mod voxelize;
pub mod voxelize_cpu;

use anyhow::{bail, Context, Result};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// An axis-aligned voxel grid: `origin` is its minimum corner (meters).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub origin: [f32; 3],
    pub voxel_size: f32,
    pub dims: [u32; 3],
}

impl Grid {
    pub fn voxels(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// Linear index of voxel (x, y, z) in `[X][Y][Z]` order.
    pub fn index(&self, x: u32, y: u32, z: u32) -> usize {
        (x as usize * self.dims[1] as usize + y as usize) * self.dims[2] as usize + z as usize
    }

    pub fn max_corner(&self) -> Vec3 {
        Vec3::from(self.origin)
            + Vec3::new(
                self.dims[0] as f32,
                self.dims[1] as f32,
                self.dims[2] as f32,
            ) * self.voxel_size
    }

    /// Whether `p` lies inside the grid's box.
    pub fn contains(&self, p: Vec3) -> bool {
        let (lo, hi) = (Vec3::from(self.origin), self.max_corner());
        p.cmpge(lo).all() && p.cmplt(hi).all()
    }

    /// The grid coarsened by `f` per axis (dims must be divisible by `f`).
    pub fn downsampled(&self, f: u32) -> Result<Grid> {
        if f == 0 || self.dims.iter().any(|d| d % f != 0) {
            bail!("grid dims {:?} are not divisible by {f}", self.dims);
        }
        Ok(Grid {
            origin: self.origin,
            voxel_size: self.voxel_size * f as f32,
            dims: self.dims.map(|d| d / f),
        })
    }

    pub fn validate(&self, what: &str) -> Result<()> {
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            bail!("{what}: voxel_size {} must be positive", self.voxel_size);
        }
        if self.dims.contains(&0) {
            bail!("{what}: dims {:?} must all be positive", self.dims);
        }
        if self.voxels() > 1 << 30 {
            bail!("{what}: dims {:?} hold more than 2^30 voxels", self.dims);
        }
        if self.origin.iter().any(|v| !v.is_finite()) {
            bail!("{what}: origin {:?} is not finite", self.origin);
        }
        Ok(())
    }

    pub fn load(path: &Path) -> Result<Grid> {
        let what = path.display().to_string();
        let text = std::fs::read_to_string(path).with_context(|| format!("{what}: cannot read"))?;
        let g: Grid =
            serde_json::from_str(&text).with_context(|| format!("{what}: invalid grid JSON"))?;
        g.validate(&what)?;
        Ok(g)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::write(path, serde_json::to_string_pretty(self).unwrap().as_bytes())
    }
}
