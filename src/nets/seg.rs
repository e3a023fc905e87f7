//! The segmentation network (the seed uses DANet on 640x480 RGB-D): RGB-D in, 12-class logits
//! out at the input resolution.
//!
//! How it works: three strided conv blocks take the input to 1/8 resolution and a dilated
//! block widens the context there; DANet's two attention modules then run side by side: the
//! position module lets every position attend to every other (`softmax(Q^T K)` over positions),
//! the channel module lets every channel attend to every other (`softmax(-X X^T)` over channels,
//! DANet's max-shifted form); each adds its result scaled by a learnt gain (initialised to 0, as
//! in DANet) to its input. Their sum is decoded by nearest up-sampling with skip
//! concatenation back to full resolution and a 1x1 head.

use super::Size;
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nn::conv::ConvSpec;
use crate::nn::elementwise::Activation;
use crate::nn::layers::{Conv, ConvBlock};
use crate::nn::module::{Forward, Init, Item, Module};
use crate::nn::ops::{add, cat, matmul, mul, reshape, scaled, softmax, upsample};
use crate::nn::param::Param;
use crate::nn::tape::{Tape, Var};
use anyhow::{bail, Result};

/// Sizes of the segmentation network.
#[derive(Clone, Debug, PartialEq)]
pub struct SegConfig {
    /// Input channels: RGB and depth.
    pub in_ch: usize,
    /// Channels at 1/2, 1/4 and 1/8 resolution.
    pub widths: [usize; 3],
    /// Channels of the attention branches.
    pub attn: usize,
    /// Input resolution (width, height) the config is meant for (multiples of 8).
    pub resolution: (usize, usize),
}

impl SegConfig {
    pub fn new(size: Size) -> Self {
        match size {
            Size::Toy => SegConfig {
                in_ch: 4,
                widths: [4, 6, 8],
                attn: 8,
                resolution: (16, 16),
            },
            Size::Tiny => SegConfig {
                in_ch: 4,
                widths: [16, 24, 32],
                attn: 32,
                resolution: (320, 240),
            },
            Size::Paper => SegConfig {
                in_ch: 4,
                widths: [64, 128, 256],
                attn: 256,
                resolution: (640, 480),
            },
        }
    }
}

fn block(init: &Init, name: &str, spec: ConvSpec) -> Result<ConvBlock> {
    ConvBlock::new(&init.sub(name), spec, true, Some(Activation::Relu))
}

/// DANet's position attention module on (N, C, H, W).
pub struct PositionAttention {
    query: Conv,
    key: Conv,
    value: Conv,
    gamma: Param,
}

impl PositionAttention {
    pub fn new(init: &Init, c: usize) -> Result<Self> {
        let r = (c / 8).max(1);
        let one = |name: &str, out: usize| {
            Conv::new(&init.sub(name), ConvSpec::conv2d(c, out, 1, 1, 0, 1), true)
        };
        Ok(PositionAttention {
            query: one("query", r)?,
            key: one("key", r)?,
            value: one("value", c)?,
            gamma: init.constant("gamma", &[1], 0.0)?,
        })
    }
}

impl Module for PositionAttention {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        self.query.visit(f);
        self.key.visit(f);
        self.value.visit(f);
        f(Item::Param(&self.gamma));
    }
}

impl Forward for PositionAttention {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let (n, c, h, w) = nchw(x)?;
        let flat = |v: Var, ch: usize| reshape(t, &v, &[n, ch, h * w]);
        let q = flat(self.query.forward(t, x)?, self.query.spec.out_ch)?;
        let k = flat(self.key.forward(t, x)?, self.key.spec.out_ch)?;
        let v = flat(self.value.forward(t, x)?, c)?;
        // energy[i, j] = q_i . k_j; each position's weights over all positions
        let attn = softmax(t, &matmul(t, &q, &k, true, false)?, 2)?;
        let out = matmul(t, &v, &attn, false, true)?;
        let out = reshape(t, &out, &[n, c, h, w])?;
        add(t, &mul(t, &out, &t.param(&self.gamma))?, x)
    }
}

/// DANet's channel attention module on (N, C, H, W).
pub struct ChannelAttention {
    beta: Param,
}

impl ChannelAttention {
    pub fn new(init: &Init) -> Result<Self> {
        Ok(ChannelAttention {
            beta: init.constant("beta", &[1], 0.0)?,
        })
    }
}

impl Module for ChannelAttention {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        f(Item::Param(&self.beta));
    }
}

impl Forward for ChannelAttention {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let (n, c, h, w) = nchw(x)?;
        let xf = reshape(t, x, &[n, c, h * w])?;
        let energy = matmul(t, &xf, &xf, false, true)?;
        // DANet's softmax(max(E) - E) is softmax(-E): the softmax ignores the row's shift
        let attn = softmax(t, &scaled(t, &energy, -1.0)?, 2)?;
        let out = reshape(t, &matmul(t, &attn, &xf, false, false)?, &[n, c, h, w])?;
        add(t, &mul(t, &out, &t.param(&self.beta))?, x)
    }
}

fn nchw(x: &Var) -> Result<(usize, usize, usize, usize)> {
    match x.shape[..] {
        [n, c, h, w] => Ok((n, c, h, w)),
        _ => bail!("expected an (N, C, H, W) tensor, got {:?}", x.shape),
    }
}

pub struct SegNet {
    pub config: SegConfig,
    enc: [ConvBlock; 4],
    pam_in: ConvBlock,
    pam: PositionAttention,
    pam_out: ConvBlock,
    cam_in: ConvBlock,
    cam: ChannelAttention,
    cam_out: ConvBlock,
    dec: [ConvBlock; 3],
    head: Conv,
}

impl SegNet {
    pub fn new(ctx: &GpuContext, config: SegConfig, seed: u64) -> Result<Self> {
        let init = Init::new(ctx, seed);
        let [w0, w1, w2] = config.widths;
        let (i, a) = (config.in_ch, config.attn);
        let c3 = |cin, cout| ConvSpec::conv2d(cin, cout, 3, 1, 1, 1);
        Ok(SegNet {
            enc: [
                block(&init, "enc.0", ConvSpec::conv2d(i, w0, 7, 2, 3, 1))?,
                block(&init, "enc.1", ConvSpec::conv2d(w0, w1, 3, 2, 1, 1))?,
                block(&init, "enc.2", ConvSpec::conv2d(w1, w2, 3, 2, 1, 1))?,
                block(&init, "enc.3", ConvSpec::conv2d(w2, w2, 3, 1, 2, 2))?,
            ],
            pam_in: block(&init, "pam_in", c3(w2, a))?,
            pam: PositionAttention::new(&init.sub("pam"), a)?,
            pam_out: block(&init, "pam_out", c3(a, a))?,
            cam_in: block(&init, "cam_in", c3(w2, a))?,
            cam: ChannelAttention::new(&init.sub("cam"))?,
            cam_out: block(&init, "cam_out", c3(a, a))?,
            dec: [
                block(&init, "dec.2", c3(a + w1, w1))?,
                block(&init, "dec.1", c3(w1 + w0, w0))?,
                block(&init, "dec.0", c3(w0, w0))?,
            ],
            head: Conv::new(
                &init.sub("head"),
                ConvSpec::conv2d(w0, CHANNELS, 1, 1, 0, 1),
                true,
            )?,
            config,
        })
    }
}

impl Module for SegNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        for b in &self.enc {
            b.visit(f);
        }
        self.pam_in.visit(f);
        self.pam.visit(f);
        self.pam_out.visit(f);
        self.cam_in.visit(f);
        self.cam.visit(f);
        self.cam_out.visit(f);
        for b in &self.dec {
            b.visit(f);
        }
        self.head.visit(f);
    }
}

impl Forward for SegNet {
    /// (N, 4, H, W) RGB-D (H, W multiples of 8) to (N, 12, H, W) logits.
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let (_, c, h, w) = nchw(x)?;
        if c != self.config.in_ch || h % 8 != 0 || w % 8 != 0 {
            bail!(
                "the segmentation net takes (N, {}, H, W) with H, W multiples of 8, got {:?}",
                self.config.in_ch,
                x.shape
            );
        }
        let e0 = self.enc[0].forward(t, x)?;
        let e1 = self.enc[1].forward(t, &e0)?;
        let e2 = self.enc[2].forward(t, &e1)?;
        let e3 = self.enc[3].forward(t, &e2)?;
        let p = self
            .pam_out
            .forward(t, &self.pam.forward(t, &self.pam_in.forward(t, &e3)?)?)?;
        let q = self
            .cam_out
            .forward(t, &self.cam.forward(t, &self.cam_in.forward(t, &e3)?)?)?;
        let mut d = add(t, &p, &q)?;
        for (k, skip) in [Some(&e1), Some(&e0), None].into_iter().enumerate() {
            let up = upsample(t, &d, [1, 2, 2])?;
            let inp = match skip {
                Some(s) => cat(t, &[&up, s])?,
                None => up,
            };
            d = self.dec[k].forward(t, &inp)?;
        }
        self.head.forward(t, &d)
    }
}
