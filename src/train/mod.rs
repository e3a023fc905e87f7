//! Training the method's nets the seed's way (its "Joint Training" paragraph): `seg` and
//! `volume` independently; `inpaint-label` with those fixed; `inpaint-depth` and `inpaint-rgb`
//! with the other three fixed; `joint`: all together, the 2-D losses back-propagated through
//! the projection layer into the volume net.
//!
//! - [`data`]: scenes, fixed splits, the caches, the background loader.
//! - [`stages`]: sampling shared by the stages; segmentation and volume.
//! - [`inpaint`]: the label, depth and color stages and their losses.
//! - [`joint`]: the volume and inpainting nets together, through the projection layer.
//! - [`trainer`]: the loop: progress, validation, logs and curves, checkpoints, resume.
//! - [`metrics`]: the per-stage figures (mIoU, accuracy, L1, RMSE, PSNR, SSIM, voxel IoU).
//! - [`eval`]: learned against classical on the test split, in the seed's Tables 5/6 form.

pub mod data;
pub mod eval;
pub mod inpaint;
pub mod joint;
pub mod metrics;
pub mod stages;
pub mod trainer;

/// What `cssc train` trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageKind {
    Seg,
    Volume,
    InpaintLabel,
    InpaintDepth,
    InpaintRgb,
    Joint,
}

impl StageKind {
    pub const ALL: [StageKind; 6] = [
        StageKind::Seg,
        StageKind::Volume,
        StageKind::InpaintLabel,
        StageKind::InpaintDepth,
        StageKind::InpaintRgb,
        StageKind::Joint,
    ];

    /// What it trains (for `--help`).
    pub fn what(self) -> &'static str {
        match self {
            StageKind::Seg => "the segmentation net",
            StageKind::Volume => "the volume net (SSCNet)",
            StageKind::InpaintLabel => "the label inpainting net (seg and volume fixed)",
            StageKind::InpaintDepth => "the depth inpainting net (the other three fixed)",
            StageKind::InpaintRgb => "the color inpainting net (the other three fixed)",
            StageKind::Joint => {
                "the volume and inpainting nets together, through the projection layer"
            }
        }
    }

    /// The name `cssc train` takes.
    pub fn name(self) -> &'static str {
        match self {
            StageKind::Seg => "seg",
            StageKind::Volume => "volume",
            StageKind::InpaintLabel => "inpaint-label",
            StageKind::InpaintDepth => "inpaint-depth",
            StageKind::InpaintRgb => "inpaint-rgb",
            StageKind::Joint => "joint",
        }
    }
}
