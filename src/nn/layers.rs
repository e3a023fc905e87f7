//! Layers as modules: each owns its parameters (named by the [`Init`] that built it) and runs
//! forward on `&self` with a [`Tape`]; what a backward pass needs lives on the tape, not in the
//! layer. Initialisation is PyTorch's default (Kaiming-uniform weights, uniform bias).

use super::batchnorm::batch_norm;
use super::conv::{conv, ConvSpec};
use super::elementwise::{activation, Activation};
use super::init::{bias_uniform, kaiming_uniform};
use super::linear::linear;
use super::module::{Buffer, Forward, Init, Item, Module};
use super::param::Param;
use super::pconv::pconv;
use super::pool::{max_pool, Window};
use super::tape::{Tape, Var};
use anyhow::Result;
use std::sync::atomic::{AtomicBool, Ordering};

/// Weight (`<name>.weight`) and optional bias (`<name>.bias`) of a layer with `fan_in` inputs
/// per output.
fn weight_and_bias(
    init: &Init,
    shape: &[usize],
    fan_in: usize,
    outputs: usize,
    bias: bool,
) -> Result<(Param, Option<Param>)> {
    let w = init.param("weight", shape, |r, n| kaiming_uniform(r, n, fan_in))?;
    let b = bias
        .then(|| init.param("bias", &[outputs], |r, n| bias_uniform(r, n, fan_in)))
        .transpose()?;
    Ok((w, b))
}

fn visit_wb<'a>(w: &'a Param, b: &'a Option<Param>, f: &mut dyn FnMut(Item<'a>)) {
    f(Item::Param(w));
    if let Some(b) = b {
        f(Item::Param(b));
    }
}

/// Convolution 2-D / 3-D with optional bias.
pub struct Conv {
    pub spec: ConvSpec,
    pub w: Param,
    pub b: Option<Param>,
}

impl Conv {
    pub fn new(init: &Init, spec: ConvSpec, bias: bool) -> Result<Conv> {
        let (w, b) = weight_and_bias(
            init,
            &spec.weight_shape(),
            spec.in_ch * spec.taps(),
            spec.out_ch,
            bias,
        )?;
        Ok(Conv { spec, w, b })
    }
}

impl Module for Conv {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        visit_wb(&self.w, &self.b, f)
    }
}

impl Forward for Conv {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let b = self.b.as_ref().map(|b| t.param(b));
        conv(t, &self.spec, x, &t.param(&self.w), b.as_ref())
    }
}

/// Partial convolution 2-D: `forward(x, mask) -> (y, updated mask)`.
pub struct PartialConv {
    pub spec: ConvSpec,
    pub w: Param,
    pub b: Option<Param>,
}

impl PartialConv {
    pub fn new(init: &Init, spec: ConvSpec, bias: bool) -> Result<PartialConv> {
        let c = Conv::new(init, spec, bias)?;
        Ok(PartialConv {
            spec,
            w: c.w,
            b: c.b,
        })
    }

    pub fn forward(&self, t: &Tape, x: &Var, m: &Var) -> Result<(Var, Var)> {
        let b = self.b.as_ref().map(|b| t.param(b));
        pconv(t, &self.spec, x, m, &t.param(&self.w), b.as_ref())
    }
}

impl Module for PartialConv {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        visit_wb(&self.w, &self.b, f)
    }
}

/// Batch normalisation (`<name>.weight`, `<name>.bias`, running statistics in the buffer
/// `<name>.running` = (mean[C], var[C])).
pub struct BatchNorm {
    pub gamma: Param,
    pub beta: Param,
    pub running: Buffer,
    pub eps: f32,
    pub momentum: f32,
    pub training: AtomicBool,
}

impl BatchNorm {
    pub fn new(init: &Init, channels: usize) -> Result<BatchNorm> {
        let mut run = vec![0.0; channels];
        run.extend(vec![1.0; channels]);
        Ok(BatchNorm {
            gamma: init.constant("weight", &[channels], 1.0)?,
            beta: init.constant("bias", &[channels], 0.0)?,
            running: init.buffer("running", &[2, channels], &run)?,
            eps: 1e-5,
            momentum: 0.1,
            training: AtomicBool::new(true),
        })
    }
}

impl Module for BatchNorm {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        f(Item::Param(&self.gamma));
        f(Item::Param(&self.beta));
        f(Item::Buffer(&self.running));
        f(Item::Mode(&self.training));
    }
}

impl BatchNorm {
    /// Normalise, then `act` (ReLU or LeakyReLU) in the same pass.
    pub fn forward_act(&self, t: &Tape, x: &Var, act: Option<Activation>) -> Result<Var> {
        batch_norm(
            t,
            x,
            &t.param(&self.gamma),
            &t.param(&self.beta),
            &self.running.value,
            self.eps,
            self.momentum,
            self.training.load(Ordering::Relaxed),
            act,
        )
    }
}

impl Forward for BatchNorm {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        self.forward_act(t, x, None)
    }
}

/// An activation function as a layer.
pub struct Act(pub Activation);

impl Module for Act {
    fn visit<'a>(&'a self, _: &mut dyn FnMut(Item<'a>)) {}
}

impl Forward for Act {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        activation(t, self.0, x)
    }
}

/// Max pooling as a layer.
pub struct MaxPool(pub Window);

impl Module for MaxPool {
    fn visit<'a>(&'a self, _: &mut dyn FnMut(Item<'a>)) {}
}

impl Forward for MaxPool {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        max_pool(t, x, &self.0)
    }
}

/// Fully connected layer (`<name>.weight` (O, I), `<name>.bias`).
pub struct Linear {
    pub w: Param,
    pub b: Option<Param>,
}

impl Linear {
    pub fn new(init: &Init, inputs: usize, outputs: usize, bias: bool) -> Result<Linear> {
        let (w, b) = weight_and_bias(init, &[outputs, inputs], inputs, outputs, bias)?;
        Ok(Linear { w, b })
    }
}

impl Module for Linear {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        visit_wb(&self.w, &self.b, f)
    }
}

impl Forward for Linear {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let b = self.b.as_ref().map(|b| t.param(b));
        linear(t, x, &t.param(&self.w), b.as_ref())
    }
}

/// Convolution, then batch norm (when given; the convolution has no bias then), then an
/// activation (when given): the block most of the networks are made of (`<name>.conv`,
/// `<name>.bn`).
pub struct ConvBlock {
    pub conv: Conv,
    pub bn: Option<BatchNorm>,
    pub act: Option<Activation>,
}

impl ConvBlock {
    pub fn new(init: &Init, spec: ConvSpec, bn: bool, act: Option<Activation>) -> Result<Self> {
        Ok(ConvBlock {
            conv: Conv::new(&init.sub("conv"), spec, !bn)?,
            bn: bn
                .then(|| BatchNorm::new(&init.sub("bn"), spec.out_ch))
                .transpose()?,
            act,
        })
    }
}

impl Module for ConvBlock {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Item<'a>)) {
        self.conv.visit(f);
        if let Some(bn) = &self.bn {
            bn.visit(f);
        }
    }
}

impl Forward for ConvBlock {
    fn forward(&self, t: &Tape, x: &Var) -> Result<Var> {
        let h = self.conv.forward(t, x)?;
        match (&self.bn, self.act) {
            (Some(bn), a @ (None | Some(Activation::Relu | Activation::LeakyRelu(_)))) => {
                bn.forward_act(t, &h, a)
            }
            (Some(bn), Some(a)) => activation(t, a, &bn.forward(t, &h)?),
            (None, Some(a)) => activation(t, a, &h),
            (None, None) => Ok(h),
        }
    }
}
