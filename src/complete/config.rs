//! The two sizes of the method: `paper` (the seed's resolutions) and `tiny` (CPUs and CI).

use crate::camera::Intrinsics;
use crate::nets::Size;

/// Sizes and thresholds of one completion run.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Which of the two (also the size of the nets and the weights folder it uses).
    pub size: Size,
    /// Resolution of the step views (splat, project, inpaint, back-project).
    pub step: Intrinsics,
    /// Resolution of the 20 action views that measure `Area(P)`.
    pub area_size: u32,
    /// The completed volume `Vc`: dims and voxel edge (4.8 x 2.88 x 4.8 m like SSCNet).
    pub volume_dims: [u32; 3],
    pub volume_voxel: f32,
    /// Place `Vc` over the input cloud's bounds (dims from `volume_voxel`) instead of SSCNet's
    /// box in front of the camera.
    pub fit_volume_to_input: bool,
    /// View budget (SPEC.md: at most the 20 action views).
    pub max_views: usize,
    /// Stop once `Area(P_i) / Area(P_0)` falls below this.
    pub stop_ratio: f64,
    /// Far plane of the projection layer (m).
    pub far: f32,
}

impl Config {
    pub fn paper() -> Self {
        Config {
            size: Size::Paper,
            step: Intrinsics::default_input(),
            area_size: 224,
            volume_dims: [60, 36, 60],
            volume_voxel: 0.08,
            fit_volume_to_input: false,
            max_views: 20,
            stop_ratio: 0.07,
            far: 6.0,
        }
    }

    /// Half-resolution step views, 64x64 area views, and a 5 cm volume over the input's bounds:
    /// finer than `paper`'s (the non-learned inpainting takes depth from it) at a CPU's budget.
    pub fn tiny() -> Self {
        let p = Self::paper();
        Config {
            size: Size::Tiny,
            step: Intrinsics::centred(320, 240, p.step.fx / 2.0),
            area_size: 64,
            volume_dims: [96, 58, 96],
            volume_voxel: 0.05,
            fit_volume_to_input: true,
            max_views: 8,
            ..p
        }
    }

    /// The config of `size` (`toy` nets run in `tiny`'s).
    pub fn of(size: Size) -> Self {
        match size {
            Size::Paper => Self::paper(),
            Size::Tiny => Self::tiny(),
            Size::Toy => Config {
                size,
                ..Self::tiny()
            },
        }
    }

    /// The config `size`, or by default `tiny` on a CPU adapter (lavapipe) and `paper` on a GPU.
    pub fn given_or_for(size: Option<Size>, cpu_adapter: bool) -> Self {
        match size {
            Some(s) => Self::of(s),
            None if cpu_adapter => Self::tiny(),
            None => Self::paper(),
        }
    }
}
