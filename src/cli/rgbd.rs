//! The RGB-D input arguments shared by the commands that read one frame (`complete`,
//! `backproject`): the images and camera, checked against each other.

use anyhow::{bail, Result};
use cssc::camera::Camera;
use cssc::formats::png::{self, DepthImage, LabelImage, RgbImage};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RgbdArgs {
    /// 8-bit sRGB PNG.
    #[arg(long)]
    pub rgb: PathBuf,
    /// 16-bit depth PNG (millimeters by default, 0 = missing).
    #[arg(long)]
    pub depth: PathBuf,
    /// 8-bit label PNG of class ids 0..=11 (segmentation).
    #[arg(long)]
    pub label: Option<PathBuf>,
    /// Camera JSON (SPEC.md).
    #[arg(long)]
    pub camera: PathBuf,
    /// Depth units per meter (1000 = millimeters).
    #[arg(long, default_value_t = 1000.0)]
    pub depth_scale: f32,
}

/// One frame read from [`RgbdArgs`].
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthImage,
    pub label: Option<LabelImage>,
    pub camera: Camera,
}

impl RgbdArgs {
    /// Read every file; the images must match the camera's size.
    pub fn load(&self) -> Result<Frame> {
        let camera = Camera::load(&self.camera)?;
        let rgb = png::read_rgb(&self.rgb)?;
        let depth = png::read_depth(&self.depth, self.depth_scale)?;
        let label = self.label.as_deref().map(png::read_label).transpose()?;
        let want = (camera.width, camera.height);
        for (path, what, size) in [
            (&self.rgb, "RGB image", (rgb.width, rgb.height)),
            (&self.depth, "depth image", (depth.width, depth.height)),
        ]
        .into_iter()
        .chain(label.iter().map(|l| {
            let path = self.label.as_ref().expect("read from it");
            (path, "label image", (l.width, l.height))
        })) {
            if size != want {
                bail!(
                    "{}: {what} is {}x{} but the camera is {}x{}",
                    path.display(),
                    size.0,
                    size.1,
                    want.0,
                    want.1
                );
            }
        }
        Ok(Frame {
            rgb,
            depth,
            label,
            camera,
        })
    }
}
