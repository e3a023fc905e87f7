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
pub mod weights;

/// The sizes every network comes in (`--config tiny|paper`; `toy` is for the tests).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Size {
    /// A few channels at a few pixels: whole-network gradient checks.
    #[value(skip)]
    Toy,
    /// What trains on a CPU in minutes (CI, lavapipe).
    Tiny,
    /// The seed's resolutions.
    Paper,
}

impl Size {
    /// The name `--config` takes, of the weights folder and in checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Size::Toy => "toy",
            Size::Tiny => "tiny",
            Size::Paper => "paper",
        }
    }

    /// Checkpoint metadata of `net` at this size.
    pub fn meta(self, net: NetId) -> [(&'static str, &'static str); 2] {
        [("net", net.file_stem()), ("size", self.name())]
    }
}

impl std::fmt::Display for Size {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Every network file of the method (SPEC.md's "Weights"): `weights/<size>/<stem>.safetensors`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NetId {
    Seg,
    Volume,
    InpaintLabel,
    InpaintDepth,
    InpaintRgb,
    AgentA3c,
    AgentA3cNoHole,
    AgentA3cNo3d,
    AgentDqn,
}

impl NetId {
    /// The five nets of the learned stages.
    pub const STAGES: [NetId; 5] = [
        NetId::Seg,
        NetId::Volume,
        NetId::InpaintLabel,
        NetId::InpaintDepth,
        NetId::InpaintRgb,
    ];

    /// The file's name without `.safetensors`, also the checkpoint's `net` metadata.
    pub fn file_stem(self) -> &'static str {
        match self {
            NetId::Seg => "seg",
            NetId::Volume => "volume",
            NetId::InpaintLabel => "inpaint_label",
            NetId::InpaintDepth => "inpaint_depth",
            NetId::InpaintRgb => "inpaint_rgb",
            NetId::AgentA3c => "agent_a3c",
            NetId::AgentA3cNoHole => "agent_a3c_no_hole",
            NetId::AgentA3cNo3d => "agent_a3c_no_3d",
            NetId::AgentDqn => "agent_dqn",
        }
    }

    pub fn file_name(self) -> String {
        format!("{}.safetensors", self.file_stem())
    }
}

impl std::fmt::Display for NetId {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.file_stem())
    }
}
