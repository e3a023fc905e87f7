//! The color inpainting network (the seed follows StructureFlow): an appearance-flow branch
//! predicts, per pixel, where in the image to copy color from; bilinear grid sampling of the
//! known pixels at those places gives a warped image; a partial-convolution U-Net refines the
//! known colors, the warped ones and the guidance into the output color.
//!
//! How it works: the flow branch is a plain-convolution encoder-decoder over the masked color,
//! `Dc`, the inpainted labels and the hole mask; its two output channels, squashed by tanh to
//! at most `max_flow` (in grid units, where the image spans [-1, 1]), offset the identity
//! sampling grid. The refinement is [`InpaintNet`] on everything concatenated, with a sigmoid
//! to colors in [0, 1].

use super::inpaint::{InpaintConfig, InpaintNet};
use super::Size;
use crate::gpu::GpuContext;
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{Conv, ConvBlock};
use crate::nn::module::{Forward, Init, Item, Module};
use crate::nn::ops::{activation, add, cat, grid_sample, reshape, scaled, transpose, upsample};
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use anyhow::{bail, Result};

/// Guidance channels of the color inpainting: `Dc`, the inpainted label probabilities, the
/// hole mask.
pub const RGB_GUIDE: usize = 1 + crate::labels::CHANNELS + 1;

/// Sizes of the color inpainting network.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbConfig {
    /// Guidance channels beside the color: `Dc`, the labels (one-hot), the hole mask.
    pub guide_ch: usize,
    /// Channels of the flow branch at 1/2, 1/4, 1/8 resolution.
    pub flow_widths: [usize; 3],
    /// Largest flow offset in grid units (2 = the whole image).
    pub max_flow: f32,
    pub refine: InpaintConfig,
}

impl RgbConfig {
    pub fn new(size: Size, guide_ch: usize) -> Self {
        let flow_widths = match size {
            Size::Toy => [4, 4, 4],
            Size::Tiny => [16, 24, 32],
            Size::Paper => [32, 64, 128],
        };
        RgbConfig {
            guide_ch,
            flow_widths,
            max_flow: 0.5,
            // masked color, warped color, guidance
            refine: InpaintConfig::new(size, 6 + guide_ch, 3),
        }
    }
}

pub struct RgbNet {
    pub config: RgbConfig,
    flow_enc: [ConvBlock; 3],
    flow_dec: [ConvBlock; 2],
    flow_head: Conv,
    refine: InpaintNet,
}

/// What the color network gives: the color and the warped known colors (for the
/// flow-sampling loss).
pub struct RgbOut {
    pub rgb: Var,
    pub warped: Var,
}

/// The identity sampling grid (N, H, W, 2) at pixel centres (`align_corners = false`).
pub fn identity_grid(ctx: &GpuContext, n: usize, h: usize, w: usize) -> Result<Tensor> {
    let mut g = Vec::with_capacity(n * h * w * 2);
    for _ in 0..n {
        for y in 0..h {
            for x in 0..w {
                g.push((2 * x + 1) as f32 / w as f32 - 1.0);
                g.push((2 * y + 1) as f32 / h as f32 - 1.0);
            }
        }
    }
    Tensor::from_slice(ctx, &[n, h, w, 2], &g)
}

impl RgbNet {
    pub fn new(ctx: &GpuContext, config: RgbConfig, seed: u64) -> Result<Self> {
        let init = Init::new(ctx, seed);
        let [f0, f1, f2] = config.flow_widths;
        let cin = 3 + config.guide_ch;
        let relu = Some(Activation::Relu);
        let b = |name: &str, spec| ConvBlock::new(&init.sub(name), spec, true, relu);
        Ok(RgbNet {
            flow_enc: [
                b("flow.enc.0", ConvSpec::conv2d(cin, f0, 5, 2, 2, 1))?,
                b("flow.enc.1", ConvSpec::conv2d(f0, f1, 3, 2, 1, 1))?,
                b("flow.enc.2", ConvSpec::conv2d(f1, f2, 3, 2, 1, 1))?,
            ],
            flow_dec: [
                b("flow.dec.1", ConvSpec::conv2d(f2 + f1, f1, 3, 1, 1, 1))?,
                b("flow.dec.0", ConvSpec::conv2d(f1 + f0, f0, 3, 1, 1, 1))?,
            ],
            flow_head: Conv::new(
                &init.sub("flow.head"),
                ConvSpec::conv2d(f0, 2, 3, 1, 1, 1),
                true,
            )?,
            refine: InpaintNet::build(&init.sub("refine"), config.refine.clone())?,
            config,
        })
    }

    /// `rgb` (N, 3, H, W) with unknown pixels zeroed, `guide` (N, guide_ch, H, W), and the
    /// validity mask (N, 1, H, W) of the refinement.
    pub fn forward(&self, t: &Tape, rgb: &Var, guide: &Var, mask: &Var) -> Result<RgbOut> {
        let [n, _, h, w] = rgb.shape[..] else {
            bail!("the color net takes (N, 3, H, W), got {:?}", rgb.shape);
        };
        let k = self.config.refine.multiple().max(8);
        if h % k != 0 || w % k != 0 || guide.shape != [n, self.config.guide_ch, h, w] {
            bail!(
                "the color net takes color (N, 3, H, W) and guidance (N, {}, H, W), H and W multiples of {k}; got {:?} and {:?}",
                self.config.guide_ch,
                rgb.shape,
                guide.shape
            );
        }
        // appearance flow
        let x = cat(t, &[rgb, guide])?;
        let e0 = self.flow_enc[0].forward(t, &x)?;
        let e1 = self.flow_enc[1].forward(t, &e0)?;
        let e2 = self.flow_enc[2].forward(t, &e1)?;
        let d1 = self.flow_dec[0].forward(t, &cat(t, &[&upsample(t, &e2, [1, 2, 2])?, &e1])?)?;
        let d0 = self.flow_dec[1].forward(t, &cat(t, &[&upsample(t, &d1, [1, 2, 2])?, &e0])?)?;
        let flow = self.flow_head.forward(t, &upsample(t, &d0, [1, 2, 2])?)?;
        let flow = scaled(
            t,
            &activation(t, Activation::Tanh, &flow)?,
            self.config.max_flow,
        )?;
        // (N, 2, H, W) -> (N, H, W, 2), added to the identity grid
        let flow = reshape(
            t,
            &transpose(t, &reshape(t, &flow, &[n, 2, h * w])?)?,
            &[n, h, w, 2],
        )?;
        let grid = add(t, &flow, &Var::constant(identity_grid(t.ctx(), n, h, w)?))?;
        let warped = grid_sample(t, rgb, &grid)?;
        // refinement
        let x = cat(t, &[rgb, &warped, guide])?;
        let out = self.refine.forward(t, &x, mask)?;
        Ok(RgbOut {
            rgb: activation(t, Activation::Sigmoid, &out)?,
            warped,
        })
    }
}

impl Module for RgbNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in self.flow_enc.iter().chain(&self.flow_dec) {
            b.visit(f);
        }
        self.flow_head.visit(f);
        self.refine.visit(f);
    }
}

/// The color net at a size.
pub fn rgb_net(ctx: &GpuContext, size: Size, seed: u64) -> Result<RgbNet> {
    RgbNet::new(ctx, RgbConfig::new(size, RGB_GUIDE), seed)
}
