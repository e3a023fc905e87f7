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
use crate::nn::broadcast::{binary, BinOp};
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{BatchNorm, PartialConv};
use crate::nn::module::{Init, Item, Module};
use crate::nn::ops::{activation, cat, upsample};
use crate::nn::tape::{Tape, Var};
use anyhow::{bail, Result};

/// Input channels of the label inpainting: the splat's labels (one-hot), color, depth, the
/// projected `Sc` and `Dc`, and the hole mask.
pub const LABEL_INPUTS: usize = crate::labels::CHANNELS + 3 + 1 + crate::labels::CHANNELS + 1 + 1;
/// Input channels of the depth inpainting: depth, color, `Dc`, the inpainted label
/// probabilities and the hole mask.
pub const DEPTH_INPUTS: usize = 1 + 3 + 1 + crate::labels::CHANNELS + 1;

/// Sizes of one partial-convolution U-Net.
#[derive(Clone, Debug, PartialEq)]
pub struct InpaintConfig {
    pub in_ch: usize,
    pub out_ch: usize,
    /// Channels per encoder level (each halves the resolution).
    pub widths: Vec<usize>,
    /// Input resolution (width, height) the config is meant for.
    pub resolution: (usize, usize),
}

impl InpaintConfig {
    pub fn new(size: Size, in_ch: usize, out_ch: usize) -> Self {
        let (widths, resolution) = match size {
            Size::Toy => (vec![4, 6], (16, 16)),
            Size::Tiny => (vec![16, 32, 48, 64], (320, 240)),
            Size::Paper => (vec![64, 128, 256, 512, 512], (640, 480)),
        };
        InpaintConfig {
            in_ch,
            out_ch,
            widths,
            resolution,
        }
    }

    /// Inputs must be multiples of this.
    pub fn multiple(&self) -> usize {
        1 << self.widths.len()
    }
}

/// Encoder kernel of level `l` (Liu et al.: 7, 5, 5, then 3).
fn kernel(l: usize) -> usize {
    match l {
        0 => 7,
        1 | 2 => 5,
        _ => 3,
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
                let k = kernel(l);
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
                PBlock::new(
                    &init.sub(format!("dec.{l}")),
                    ConvSpec::conv2d(w[l] + skip, cout, 3, 1, 1, 1),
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
            // either valid: a + b - a b for 0/1 masks
            let ctx = t.ctx();
            let both = binary(ctx, BinOp::Mul, &up_m, skip_m)?;
            let either = binary(
                ctx,
                BinOp::Sub,
                &binary(ctx, BinOp::Add, &up_m, skip_m)?,
                &both,
            )?;
            (h, m) = self.dec[l].forward(t, &cat(t, &[&up, skip])?, &Var::constant(either))?;
        }
        Ok(h)
    }
}

impl Module for InpaintNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in self.enc.iter().chain(&self.dec) {
            b.visit(f);
        }
    }
}
