//! Renderers between points and images: [`backproject`] (RGB-D + labels -> points) and [`splat`]
//! (points -> RGB-D + labels + holes), each a WGSL kernel family with a CPU reference
//! ([`backproject_cpu`], [`splat_cpu`]); [`turntable`] strips of a cloud built on the splat.

pub mod backproject;
pub mod backproject_cpu;
pub mod coverage;
pub mod raster;
pub mod raster_cpu;
pub mod region;
pub mod splat;
pub mod splat_cpu;
pub mod turntable;

use crate::formats::png::{DepthImage, LabelImage, RgbImage};

/// The maps of one view: depth in meters (0 = hole), color and label per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewMaps {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<f32>,
    pub rgb: Vec<[u8; 3]>,
    pub label: Vec<u8>,
}

impl ViewMaps {
    /// All-hole maps.
    pub fn empty(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self {
            width,
            height,
            depth: vec![0.0; n],
            rgb: vec![[0; 3]; n],
            label: vec![0; n],
        }
    }

    /// Maps from a GPU depth buffer and packed color+label words ([`crate::cloud::pack_attr`]).
    pub fn from_packed(width: u32, height: u32, depth: Vec<f32>, attr: &[u32]) -> Self {
        let (rgb, label) = attr.iter().map(|&a| crate::cloud::unpack_attr(a)).unzip();
        Self {
            width,
            height,
            depth,
            rgb,
            label,
        }
    }

    pub fn is_hole(&self, i: usize) -> bool {
        self.depth[i] == 0.0
    }

    pub fn hole_count(&self) -> u64 {
        self.depth.iter().filter(|&&d| d == 0.0).count() as u64
    }

    pub fn depth_image(&self) -> DepthImage {
        DepthImage {
            width: self.width,
            height: self.height,
            data: self.depth.clone(),
        }
    }

    pub fn rgb_image(&self) -> RgbImage {
        RgbImage {
            width: self.width,
            height: self.height,
            data: self.rgb.clone(),
        }
    }

    pub fn label_image(&self) -> LabelImage {
        LabelImage {
            width: self.width,
            height: self.height,
            data: self.label.clone(),
        }
    }

    /// Hole mask: 255 where no point landed.
    pub fn hole_mask(&self) -> Vec<u8> {
        self.depth
            .iter()
            .map(|&d| if d == 0.0 { 255 } else { 0 })
            .collect()
    }
}
