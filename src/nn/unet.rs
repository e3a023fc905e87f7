//! A small 2-D U-Net built from [`layers`](super::layers): per level conv 3x3 -> batch norm
//! -> ReLU, 2x2 max pooling down, nearest 2x up-sampling and skip concatenation up, 1x1 head.
//! Used by the training sanity test; the method's networks build on the same layers.

use super::concat::{concat, split};
use super::conv::ConvSpec;
use super::elementwise::{axpy, Activation};
use super::layers::{Act, BatchNorm, Conv, MaxPool, T};
use super::param::Param;
use super::pool::{upsample_backward, upsample_forward, Window};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use crate::rng::Rng;
use anyhow::Result;
use std::sync::Arc;

struct Block {
    conv: Conv,
    bn: BatchNorm,
    act: Act,
}

impl Block {
    fn new(ctx: &GpuContext, name: &str, cin: usize, cout: usize, rng: &mut Rng) -> Result<Block> {
        Ok(Block {
            conv: Conv::new(
                ctx,
                &format!("{name}.conv"),
                ConvSpec::conv2d(cin, cout, 3, 1, 1, 1),
                false,
                rng,
            )?,
            bn: BatchNorm::new(ctx, &format!("{name}.bn"), cout)?,
            act: Act::new(Activation::Relu),
        })
    }
    fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let h = self.conv.forward(ctx, x)?;
        let h = self.bn.forward(ctx, h)?;
        self.act.forward(ctx, h)
    }
    fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let g = self.act.backward(ctx, dy)?;
        let g = self.bn.backward(ctx, &g)?;
        self.conv.backward(ctx, &g)
    }
    fn params(&mut self) -> Vec<&mut Param> {
        let mut v = self.conv.params();
        v.extend(self.bn.params());
        v
    }
}

pub struct UNet {
    enc: Vec<Block>,
    pools: Vec<MaxPool>,
    dec: Vec<Block>,
    head: Conv,
    channels: Vec<usize>,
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
        let mut rng = Rng::new(seed);
        let channels: Vec<usize> = (0..=depth).map(|l| base << l).collect();
        let mut enc = Vec::new();
        for l in 0..=depth {
            let cin = if l == 0 { in_ch } else { channels[l - 1] };
            enc.push(Block::new(
                ctx,
                &format!("enc{l}"),
                cin,
                channels[l],
                &mut rng,
            )?);
        }
        let dec = (0..depth)
            .map(|l| {
                Block::new(
                    ctx,
                    &format!("dec{l}"),
                    channels[l + 1] + channels[l],
                    channels[l],
                    &mut rng,
                )
            })
            .collect::<Result<_>>()?;
        Ok(UNet {
            enc,
            pools: (0..depth)
                .map(|_| MaxPool::new(Window::square(2, 2, 0)))
                .collect(),
            dec,
            head: Conv::new(
                ctx,
                "head",
                ConvSpec::conv2d(channels[0], out_ch, 1, 1, 0, 1),
                true,
                &mut rng,
            )?,
            channels,
        })
    }

    fn depth(&self) -> usize {
        self.pools.len()
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let d = self.depth();
        let mut skips = Vec::new();
        let mut h = x;
        for l in 0..d {
            h = self.enc[l].forward(ctx, h)?;
            skips.push(h.clone());
            h = self.pools[l].forward(ctx, h)?;
        }
        h = self.enc[d].forward(ctx, h)?;
        for l in (0..d).rev() {
            let up = upsample_forward(ctx, &h, [1, 2, 2])?;
            let cat = concat(ctx, &[&up, &skips[l]])?;
            h = self.dec[l].forward(ctx, Arc::new(cat))?;
        }
        self.head.forward(ctx, h)
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let d = self.depth();
        let mut g = self.head.backward(ctx, dy)?;
        let mut skip_grads: Vec<Tensor> = Vec::with_capacity(d);
        for l in 0..d {
            let gc = self.dec[l].backward(ctx, &g)?;
            let mut parts = split(ctx, &gc, &[self.channels[l + 1], self.channels[l]])?;
            skip_grads.push(parts.pop().expect("two parts"));
            g = upsample_backward(ctx, &parts[0], [1, 2, 2])?;
        }
        g = self.enc[d].backward(ctx, &g)?;
        for l in (0..d).rev() {
            g = self.pools[l].backward(ctx, &g)?;
            axpy(ctx, 1.0, &skip_grads[l], &g)?;
            g = self.enc[l].backward(ctx, &g)?;
        }
        Ok(g)
    }

    pub fn params(&mut self) -> Vec<&mut Param> {
        let mut v = Vec::new();
        for b in self.enc.iter_mut().chain(self.dec.iter_mut()) {
            v.extend(b.params());
        }
        v.extend(self.head.params());
        v
    }
}
