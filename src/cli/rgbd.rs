//! The RGB-D input arguments shared by the commands that read one frame (`complete`,
//! `backproject`): the images, the camera in any of the formats sensors and datasets use, the
//! pose given or found ([`cssc::frame`]).

use anyhow::Result;
pub use cssc::frame::Frame;
use cssc::frame::{self, Source};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RgbdArgs {
    /// Colour image (8-bit PNG); at another resolution than the depth it is resampled into the
    /// depth camera (see --rgb-camera).
    #[arg(long)]
    pub rgb: PathBuf,
    /// Depth: a 16-bit PNG (--depth-scale units a metre; 0 = missing) or a float32 .npy in
    /// metres (0, NaN, inf = missing).
    #[arg(long)]
    pub depth: PathBuf,
    /// 8-bit label PNG of class ids 0..=11 (segmentation).
    #[arg(long)]
    pub label: Option<PathBuf>,
    /// The depth camera: a camera file (SPEC.md JSON, its world_from_camera optional; Open3D's
    /// PinholeCameraIntrinsic / PinholeCameraParameters JSON; ScanNet's intrinsic_depth.txt),
    /// or a TUM RGB-D camera: fr1, fr2, fr3 (depth scale 5000).
    #[arg(long, required_unless_present = "intrinsics")]
    pub camera: Option<String>,
    /// The depth camera's intrinsics instead of a file: fx,fy,cx,cy (pixels).
    #[arg(long, conflicts_with = "camera")]
    pub intrinsics: Option<String>,
    /// The camera's pose: a 4x4 camera-to-world text matrix (ScanNet's pose/*.txt, row-major)
    /// or JSON; without one (here or in the camera file) the pose is found from the floor and
    /// the walls in the depth.
    #[arg(long)]
    pub pose: Option<PathBuf>,
    /// Find the pose from the depth even though one is given.
    #[arg(long)]
    pub estimate_pose: bool,
    /// The given pose's world has Z up (ScanNet, many SLAM systems): turn it to Y up.
    #[arg(long)]
    pub pose_z_up: bool,
    /// The colour camera (a camera file or fx,fy,cx,cy at the colour image's resolution), where
    /// it differs from the depth camera (same centre assumed, as registered RGB-D sensors).
    #[arg(long)]
    pub rgb_camera: Option<String>,
    /// Depth units a metre (default 1000, millimetres; 5000 for the TUM cameras).
    #[arg(long)]
    pub depth_scale: Option<f32>,
    /// Keep the depth's flying pixels (mixed depths across object edges) instead of dropping
    /// them.
    #[arg(long)]
    pub keep_flying_pixels: bool,
}

impl RgbdArgs {
    /// Read and make the frame.
    pub fn load(&self) -> Result<Frame> {
        self.load_keeping(self.keep_flying_pixels)
    }

    /// The frame, its flying pixels kept where `keep` (`cssc backproject` keeps every pixel).
    pub fn load_keeping(&self, keep: bool) -> Result<Frame> {
        frame::load(&Source {
            rgb: Some(&self.rgb),
            depth: Some(&self.depth),
            label: self.label.as_deref(),
            camera: self.camera.as_deref(),
            intrinsics: self.intrinsics.as_deref(),
            pose: self.pose.as_deref(),
            rgb_camera: self.rgb_camera.as_deref(),
            depth_scale: self.depth_scale,
            estimate_pose: self.estimate_pose,
            pose_z_up: self.pose_z_up,
            keep_flying: keep,
        })
    }
}
