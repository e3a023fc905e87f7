//! A small 2-D U-Net: per level conv 3x3 -> batch norm -> ReLU, 2x2 max pooling down, nearest
//! 2x up-sampling and skip concatenation up, 1x1 head. Used by the training tests and the
//! training-step benchmark; its backward pass is the tape's.

use super::concat::cat;
use super::conv::ConvSpec;
use super::elementwise::Activation;
use super::layers::{Conv, ConvBlock};
use super::module::{Forward, Init, Item, Module};
use super::pool::{max_pool, upsample, Window};
use super::tape::{Tape, Var};
use crate::gpu::GpuContext;
use anyhow::Result;

pub struct UNet {
    enc: Vec<ConvBlock>,
    dec: Vec<ConvBlock>,
    head: Conv,
}

impl UNet {
    /// `depth` poolings; level l has `base * 2^l` channels. Inputs need H, W divisible by 2^depth.
    pub fn new(
        ctx: &GpuContext,
        in_ch: usize,
        out_ch: usize,
        base: usize,
        depth: usize,
        seed: u64,
    ) -> Result<UNet> {
        let init = Init::new(ctx, seed);
        let channels: Vec<usize> = (0..=depth).map(|l| base << l).collect();
        let block = |name: String, cin: usize, cout: usize| {
            ConvBlock::new(
                &init.sub(name),
                ConvSpec::conv2d(cin, cout, 3, 1, 1, 1),
                true,
                Some(Activation::Relu),
            )
        };
        let enc = (0..=depth)
            .map(|l| {
                let cin = if l == 0 { in_ch } else { channels[l - 1] };
                block(format!("enc{l}"), cin, channels[l])
            })
            .collect::<Result<_>>()?;
        let dec = (0..depth)
            .map(|l| {
                block(
                    format!("dec{l}"),
                    channels[l + 1] + channels[l],
                    channels[l],
                )
            })
            .collect::<Result<_>>()?;
        let head = Conv::new(
            &init.sub("head"),
            ConvSpec::conv2d(channels[0], out_ch, 1, 1, 0, 1),
            true,
        )?;
        Ok(UNet { enc, dec, head })
    }
}

impl Module for UNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in self.enc.iter().chain(&self.dec) {
            b.visit(f);
        }
        self.head.visit(f);
    }
}

impl Forward for UNet {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let d = self.dec.len();
        let mut skips = Vec::with_capacity(d);
        let mut h = x.clone();
        for l in 0..d {
            h = self.enc[l].forward(t, &h)?;
            skips.push(h.clone());
            h = max_pool(t, &h, &Window::square(2, 2, 0))?;
        }
        h = self.enc[d].forward(t, &h)?;
        for l in (0..d).rev() {
            let up = upsample(t, &h, [1, 2, 2])?;
            h = self.dec[l].forward(t, &cat(t, &[&up, &skips[l]])?)?;
        }
        self.head.forward(t, &h)
    }
}
