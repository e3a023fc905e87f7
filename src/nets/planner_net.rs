//! The view-planning network (the seed's MVCNN actor-critic): one CNN shared by the 20 action
//! views (color, depth and one-hot labels of `P_{i-1}` rendered at each), view max-pooling, a
//! fully connected layer to 512 features split 256 / 256 into the policy over the 20 views
//! (used views masked out) and the state value; the DQN baseline puts 20 Q-values on the same
//! trunk.

use super::Size;
use crate::camera::NUM_ACTIONS;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{ConvBlock, Linear};
use crate::nn::module::{Forward, Init, Item, Module};
use crate::nn::ops::{
    activation, avg_pool, masked_fill, reshape, split_channels, view_max, Window,
};
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use anyhow::{bail, Result};

/// Sizes of the planning network.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannerConfig {
    /// Per view: color (3), depth (1), one-hot labels (12).
    pub in_ch: usize,
    /// Channels of the shared CNN's stride-2 blocks.
    pub widths: Vec<usize>,
    /// Features after the fully connected layer (split in halves for policy and value).
    pub fc: usize,
    /// View resolution (square).
    pub resolution: usize,
    pub views: usize,
}

impl PlannerConfig {
    pub fn new(size: Size) -> Self {
        let (widths, fc, resolution) = match size {
            Size::Toy => (vec![4, 4], 8, 16),
            Size::Tiny => (vec![16, 32, 32], 512, 64),
            Size::Paper => (vec![32, 64, 128, 128], 512, 224),
        };
        PlannerConfig {
            in_ch: 4 + CHANNELS,
            widths,
            fc,
            resolution,
            views: NUM_ACTIONS,
        }
    }
}

/// Which head the trunk carries.
pub enum Head {
    /// A3C: policy logits and state value from the two halves of the features.
    ActorCritic { policy: Linear, value: Linear },
    /// DQN: one Q-value per view from all features.
    Q(Linear),
}

pub struct PlannerNet {
    pub config: PlannerConfig,
    trunk: Vec<ConvBlock>,
    fc: Linear,
    pub head: Head,
}

/// What the planner gives per state: logits (A3C) or Q-values (DQN) over the views with used
/// views at -1e9, and the state value (A3C only).
pub struct PlanOut {
    pub scores: Var,
    pub value: Option<Var>,
}

impl PlannerNet {
    pub const A3C: &'static str = "agent_a3c";
    pub const DQN: &'static str = "agent_dqn";

    /// The actor-critic (`dqn = false`) or the Q-network.
    pub fn new(ctx: &GpuContext, config: PlannerConfig, dqn: bool, seed: u64) -> Result<Self> {
        let init = Init::new(ctx, seed);
        let mut trunk = Vec::new();
        let mut cin = config.in_ch;
        for (l, &w) in config.widths.iter().enumerate() {
            let k = if l == 0 { 5 } else { 3 };
            trunk.push(ConvBlock::new(
                &init.sub(format!("trunk.{l}")),
                ConvSpec::conv2d(cin, w, k, 2, k / 2, 1),
                false,
                Some(Activation::Relu),
            )?);
            cin = w;
        }
        let fc = Linear::new(&init.sub("fc"), cin, config.fc, true)?;
        let half = config.fc / 2;
        let head = if dqn {
            Head::Q(Linear::new(&init.sub("q"), config.fc, config.views, true)?)
        } else {
            Head::ActorCritic {
                policy: Linear::new(&init.sub("policy"), half, config.views, true)?,
                value: Linear::new(&init.sub("value"), config.fc - half, 1, true)?,
            }
        };
        Ok(PlannerNet {
            config,
            trunk,
            fc,
            head,
        })
    }

    pub fn name(&self) -> &'static str {
        match self.head {
            Head::ActorCritic { .. } => Self::A3C,
            Head::Q(_) => Self::DQN,
        }
    }

    /// `views` (N * 20, in_ch, A, A), the views of each state consecutive, and `used`
    /// (N, 20: 1 = already inpainted) to the scores and value of each state.
    pub fn forward(&self, t: &Tape, views: &Var, used: &Tensor) -> Result<PlanOut> {
        let c = &self.config;
        let a = c.resolution;
        match views.shape[..] {
            [nv, ch, h, w] if ch == c.in_ch && h == a && w == a && nv % c.views == 0 => {}
            _ => bail!(
                "the planner takes (N x {}, {}, {a}, {a}) views, got {:?}",
                c.views,
                c.in_ch,
                views.shape
            ),
        }
        let n = views.shape[0] / c.views;
        if used.shape != [n, c.views] {
            bail!("used views {:?} do not fit {n} states", used.shape);
        }
        let mut h = views.clone();
        for b in &self.trunk {
            h = b.forward(t, &h)?;
        }
        let [_, f, hh, ww] = h.shape[..] else {
            unreachable!("conv blocks keep 4-D tensors")
        };
        let h = avg_pool(
            t,
            &h,
            &Window {
                kernel: [1, hh, ww],
                stride: [1, hh, ww],
                pad: [0; 3],
            },
        )?;
        let h = reshape(t, &view_max(t, &h, c.views)?, &[n, f])?;
        let feat = activation(t, Activation::Relu, &self.fc.forward(t, &h)?)?;
        match &self.head {
            Head::Q(q) => Ok(PlanOut {
                scores: masked_fill(t, &q.forward(t, &feat)?, used, -1e9)?,
                value: None,
            }),
            Head::ActorCritic { policy, value } => {
                let half = c.fc / 2;
                let parts = split_channels(t, &feat, &[half, c.fc - half])?;
                Ok(PlanOut {
                    scores: masked_fill(t, &policy.forward(t, &parts[0])?, used, -1e9)?,
                    value: Some(value.forward(t, &parts[1])?),
                })
            }
        }
    }
}

impl Module for PlannerNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in &self.trunk {
            b.visit(f);
        }
        self.fc.visit(f);
        match &self.head {
            Head::ActorCritic { policy, value } => {
                policy.visit(f);
                value.visit(f);
            }
            Head::Q(q) => q.visit(f),
        }
    }
}
