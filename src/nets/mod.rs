//! The networks of the method, one file each, every one a [`Module`](crate::nn::module::Module)
//! built from one config struct whose sizes (`toy` for gradient checks, `tiny` for CPUs and CI,
//! `paper` for the seed's resolutions) differ only in widths and resolutions:
//!
//! - [`seg`]: RGB-D semantic segmentation, an encoder-decoder with DANet's position and
//!   channel attention at the bottleneck.
//! - [`volume`]: SSCNet's semantic scene completion from the flipped TSDF.
//! - [`inpaint`]: the partial-convolution U-Net that inpaints labels and depth.
//! - [`inpaint_rgb`]: color inpainting with an appearance-flow branch, bilinear sampling of
//!   known pixels and a partial-convolution refinement (StructureFlow's idea).
//! - [`planner_net`]: the MVCNN actor-critic over the 20 action views, and the DQN head.
//!
//! A network never reads files; checkpoints go through [`crate::nn::checkpoint`] with the
//! net's name and size as metadata.

pub mod bench;
pub mod inpaint;
pub mod inpaint_rgb;
pub mod inputs;
pub mod planner_net;
pub mod seg;
pub mod volume;

use anyhow::{bail, Result};

/// The sizes every network comes in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Size {
    /// A few channels at a few pixels: whole-network gradient checks.
    Toy,
    /// What trains on a CPU in minutes (CI, lavapipe).
    Tiny,
    /// The seed's resolutions.
    Paper,
}

impl Size {
    pub fn name(self) -> &'static str {
        match self {
            Size::Toy => "toy",
            Size::Tiny => "tiny",
            Size::Paper => "paper",
        }
    }

    pub fn by_name(s: &str) -> Result<Size> {
        match s {
            "toy" => Ok(Size::Toy),
            "tiny" => Ok(Size::Tiny),
            "paper" => Ok(Size::Paper),
            _ => bail!("unknown size {s:?}: use tiny or paper"),
        }
    }

    /// Checkpoint metadata of net `net` at this size.
    pub fn meta(self, net: &'static str) -> [(&'static str, &'static str); 2] {
        [("net", net), ("size", self.name())]
    }
}
