//! The partial-convolution U-Net (Liu et al. 2018) that inpaints the labels and the depth of a
//! step view.
//!
//! How it works: the encoder is a stack of stride-2 partial convolutions (kernels 7, 5, 5, 3,
//! ...; batch norm after all but the first; ReLU), each renormalising by the share of valid
//! pixels under its window and updating the mask to "any valid pixel"; the decoder up-samples
//! features and mask by 2 (nearest), concatenates the encoder's features of that level (the
//! input itself at the last level) with the masks combined by "either valid", and applies a
//! 3x3 partial convolution (batch norm and LeakyReLU 0.2 but at the last level). The mask is
//! one channel per pixel; where it marks a pixel valid is the stage's choice (the splat's
//! known pixels, and holes where the projected volume shows a surface).

use super::Size;
use crate::gpu::GpuContext;
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::maximum;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{BatchNorm, PartialConv};
use crate::nn::module::{Init, Item, Module};
use crate::nn::ops::{activation, add, cat, mul, scaled, split_channels, upsample};
use crate::nn::tape::{Tape, Var};
use anyhow::{bail, Result};

/// Input channels of the label inpainting: the splat's labels (one-hot), color, depth, the
/// projected `Sc` and `Dc`, and the hole mask.
pub const LABEL_INPUTS: usize = crate::labels::CHANNELS + 3 + 1 + crate::labels::CHANNELS + 1 + 1;
/// Input channels of the depth inpainting: depth, color, `Dc`, the rule-based fill at
/// unguided holes, the inpainted label probabilities and the hole mask.
pub const DEPTH_INPUTS: usize = super::inputs::DEPTH_PRE + crate::labels::CHANNELS + 1;

/// Sizes of one partial-convolution U-Net.
#[derive(Clone, Debug, PartialEq)]
pub struct InpaintConfig {
    pub in_ch: usize,
    pub out_ch: usize,
    /// Channels per encoder level (each halves the resolution).
    pub widths: Vec<usize>,
    /// Encoder kernel per level (Liu et al.: 7, 5, 5, 3, ...).
    pub kernels: Vec<usize>,
    /// Kernel of the last decoder level, at the input resolution (Liu et al.: 3).
    pub last_kernel: usize,
    /// Input resolution (width, height) the config is meant for.
    pub resolution: (usize, usize),
    /// What the output adds to the net's own (see [`Prior`]).
    pub prior: Prior,
}

/// A fixed term added to the net's output, so that the net starts from the volume-guided
/// answer and learns what to change (as the volume net starts from the observed volume).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Prior {
    None,
    /// Label logits: [`LABEL_PRIOR`] times the projected `Sc` (input channels `sc ..
    /// sc + CHANNELS`): where `Vc` shows a surface its class leads, as the non-learned
    /// inpainting labels it.
    Labels {
        sc: usize,
    },
    /// Depth: the input's depth at known pixels, `Dc` at holes the mask marks valid (where
    /// `Vc` shows a surface) and the rule-based fill of known depth at the other holes
    /// (already 0 elsewhere in its plane), from input channels `depth`, `dc`, `fill` and
    /// `holes`.
    Depth {
        depth: usize,
        dc: usize,
        fill: usize,
        holes: usize,
    },
}

/// The label prior's logit per unit of `Sc`.
pub const LABEL_PRIOR: f32 = 4.0;

impl InpaintConfig {
    /// `tiny` keeps Liu et al.'s shape at a CPU's budget: 3x3 kernels throughout and a 1x1 last
    /// level, whose full-resolution 3x3 over the input's 30 channels would cost more than the
    /// rest of the net together.
    pub fn new(size: Size, in_ch: usize, out_ch: usize) -> Self {
        let (widths, kernels, last_kernel, resolution) = match size {
            Size::Toy => (vec![4, 6], vec![5, 3], 3, (16, 16)),
            Size::Tiny => (vec![12, 24, 32, 48], vec![3, 3, 3, 3], 1, (320, 240)),
            Size::Paper => (
                vec![64, 128, 256, 512, 512],
                vec![7, 5, 5, 3, 3],
                3,
                (640, 480),
            ),
        };
        InpaintConfig {
            in_ch,
            out_ch,
            widths,
            kernels,
            last_kernel,
            resolution,
            prior: Prior::None,
        }
    }

    pub fn with_prior(self, prior: Prior) -> Self {
        InpaintConfig { prior, ..self }
    }

    /// Inputs must be multiples of this.
    pub fn multiple(&self) -> usize {
        1 << self.widths.len()
    }
}

/// A partial convolution with optional batch norm and activation.
struct PBlock {
    conv: PartialConv,
    bn: Option<BatchNorm>,
    act: Option<Activation>,
}

impl PBlock {
    fn new(init: &Init, spec: ConvSpec, bn: bool, act: Option<Activation>) -> Result<Self> {
        Ok(PBlock {
            conv: PartialConv::new(&init.sub("conv"), spec, !bn)?,
            bn: bn
                .then(|| BatchNorm::new(&init.sub("bn"), spec.out_ch))
                .transpose()?,
            act,
        })
    }

    fn forward(&self, t: &Tape, x: &Var, m: &Var) -> Result<(Var, Var)> {
        let (h, m) = self.conv.forward(t, x, m)?;
        let h = match (&self.bn, self.act) {
            (Some(bn), a) => bn.forward_act(t, &h, a)?,
            (None, Some(a)) => activation(t, a, &h)?,
            (None, None) => h,
        };
        Ok((h, m))
    }
}

impl Module for PBlock {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        self.conv.visit(f);
        if let Some(bn) = &self.bn {
            bn.visit(f);
        }
    }
}

pub struct InpaintNet {
    pub config: InpaintConfig,
    enc: Vec<PBlock>,
    dec: Vec<PBlock>,
}

impl InpaintNet {
    pub fn new(ctx: &GpuContext, config: InpaintConfig, seed: u64) -> Result<Self> {
        Self::build(&Init::new(ctx, seed), config)
    }

    /// The net with its parameters named under `init`'s prefix.
    pub fn build(init: &Init, config: InpaintConfig) -> Result<Self> {
        let w = &config.widths;
        let levels = w.len();
        let enc = (0..levels)
            .map(|l| {
                let cin = if l == 0 { config.in_ch } else { w[l - 1] };
                let k = config.kernels[l];
                PBlock::new(
                    &init.sub(format!("enc.{l}")),
                    ConvSpec::conv2d(cin, w[l], k, 2, k / 2, 1),
                    l > 0,
                    Some(Activation::Relu),
                )
            })
            .collect::<Result<_>>()?;
        // decoder level l takes up(level l + 1) and the encoder's level l - 1 (the input at 0)
        let dec = (0..levels)
            .map(|l| {
                let skip = if l == 0 { config.in_ch } else { w[l - 1] };
                let last = l == 0;
                let cout = if last { config.out_ch } else { w[l - 1] };
                let k = if last { config.last_kernel } else { 3 };
                PBlock::new(
                    &init.sub(format!("dec.{l}")),
                    ConvSpec::conv2d(w[l] + skip, cout, k, 1, k / 2, 1),
                    !last,
                    (!last).then_some(Activation::LeakyRelu(0.2)),
                )
            })
            .collect::<Result<_>>()?;
        Ok(InpaintNet { config, enc, dec })
    }

    /// `x` (N, in_ch, H, W) with its validity mask (N, 1, H, W) to (N, out_ch, H, W).
    pub fn forward(&self, t: &Tape, x: &Var, mask: &Var) -> Result<Var> {
        let k = self.config.multiple();
        match x.shape[..] {
            [n, c, h, w] if c == self.config.in_ch && h % k == 0 && w % k == 0 => {
                if mask.shape != [n, 1, h, w] {
                    bail!("mask {:?} does not fit input {:?}", mask.shape, x.shape);
                }
            }
            _ => bail!(
                "the inpainting net takes (N, {}, H, W) with H, W multiples of {k}, got {:?}",
                self.config.in_ch,
                x.shape
            ),
        }
        let mut feats = vec![(x.clone(), mask.clone())];
        for e in &self.enc {
            let (h, m) = feats.last().expect("the input is there");
            let next = e.forward(t, h, m)?;
            feats.push(next);
        }
        let (mut h, mut m) = feats.pop().expect("the deepest level");
        for l in (0..self.dec.len()).rev() {
            let (skip, skip_m) = &feats[l];
            let up = upsample(t, &h, [1, 2, 2])?;
            let up_m = upsample(t, &m.detach(), [1, 2, 2])?;
            // either valid
            let either = maximum(t.ctx(), &up_m, skip_m)?;
            (h, m) = self.dec[l].forward(t, &cat(t, &[&up, skip])?, &Var::constant(either))?;
        }
        self.add_prior(t, h, x, mask)
    }

    /// The output plus the config's [`Prior`] of input `x` and validity `mask`.
    fn add_prior(&self, t: &Tape, h: Var, x: &Var, mask: &Var) -> Result<Var> {
        let c = self.config.in_ch;
        // input channels `k .. k + len`
        let slice = |k: usize, len: usize| -> Result<Var> {
            let widths: Vec<usize> = [k, len, c - k - len]
                .into_iter()
                .filter(|&w| w > 0)
                .collect();
            let parts = split_channels(t, x, &widths)?;
            Ok(parts[usize::from(k > 0)].clone())
        };
        match self.config.prior {
            Prior::None => Ok(h),
            Prior::Labels { sc } => {
                let s = slice(sc, crate::labels::CHANNELS)?;
                add(t, &h, &scaled(t, &s, LABEL_PRIOR)?)
            }
            Prior::Depth {
                depth,
                dc,
                fill,
                holes,
            } => {
                let guided = mul(t, &mul(t, mask, &slice(holes, 1)?)?, &slice(dc, 1)?)?;
                let known_and_fill = add(t, &slice(depth, 1)?, &slice(fill, 1)?)?;
                add(t, &h, &add(t, &known_and_fill, &guided)?)
            }
        }
    }
}

impl Module for InpaintNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in self.enc.iter().chain(&self.dec) {
            b.visit(f);
        }
    }
}

/// The label net at a size: labels inpainted from the splat, `Sc`'s class added as its prior.
pub fn label_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<InpaintNet> {
    let c =
        InpaintConfig::new(size, LABEL_INPUTS, crate::labels::CHANNELS).with_prior(Prior::Labels {
            sc: crate::labels::CHANNELS + 4, // after the splat's labels, color and depth
        });
    InpaintNet::new(ctx, c, seed)
}

/// The depth net at a size: depth inpainted from the splat, `Dc`, the rule's fill and the label
/// net's probabilities, starting from its prior.
pub fn depth_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<InpaintNet> {
    // depth, color (3), Dc, the rule's fill, label probabilities, holes
    let c = InpaintConfig::new(size, DEPTH_INPUTS, 1).with_prior(Prior::Depth {
        depth: 0,
        dc: 4,
        fill: 5,
        holes: DEPTH_INPUTS - 1,
    });
    let net = InpaintNet::new(ctx, c, seed)?;
    // the last level starts at zero, so that a fresh net gives its prior (the rule's depth)
    // and learns the residual from there
    for p in net.params() {
        if p.name.starts_with("dec.0.") {
            p.value.write(ctx, &vec![0.0; p.value.numel()])?;
        }
    }
    Ok(net)
}
