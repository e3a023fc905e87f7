//! Layers as objects: each owns its parameters, keeps what its backward pass needs from the
//! last forward pass, and accumulates parameter gradients on `backward`. Activations are
//! shared as `Arc<Tensor>` so a layer can keep its input without a copy.

use super::batchnorm;
use super::conv::{self, ConvSpec};
use super::elementwise::{self, Activation};
use super::init::{bias_uniform, kaiming_uniform};
use super::linear as lin;
use super::param::Param;
use super::pconv::{self, PconvCache};
use super::pool::{self, Window};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use crate::rng::Rng;
use anyhow::{anyhow, Result};
use std::sync::Arc;

pub type T = Arc<Tensor>;

fn cached<'a, X>(c: &'a Option<X>, what: &str) -> Result<&'a X> {
    c.as_ref()
        .ok_or_else(|| anyhow!("{what}: backward called before forward"))
}

/// Convolution 2-D / 3-D with optional bias (`<name>.weight`, `<name>.bias`).
pub struct Conv {
    pub spec: ConvSpec,
    pub w: Param,
    pub b: Option<Param>,
    x: Option<T>,
}

impl Conv {
    pub fn new(
        ctx: &GpuContext,
        name: &str,
        spec: ConvSpec,
        bias: bool,
        rng: &mut Rng,
    ) -> Result<Conv> {
        let fan_in = spec.in_ch * spec.taps();
        let ws = spec.weight_shape();
        let w = Param::new(
            ctx,
            format!("{name}.weight"),
            &ws,
            &kaiming_uniform(rng, ws.iter().product(), fan_in),
        )?;
        let b = if bias {
            Some(Param::new(
                ctx,
                format!("{name}.bias"),
                &[spec.out_ch],
                &bias_uniform(rng, spec.out_ch, fan_in),
            )?)
        } else {
            None
        };
        Ok(Conv {
            spec,
            w,
            b,
            x: None,
        })
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let y = conv::forward(
            ctx,
            &self.spec,
            &x,
            &self.w.value,
            self.b.as_ref().map(|b| &b.value),
        )?;
        self.x = Some(x);
        Ok(Arc::new(y))
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let x = cached(&self.x, "conv")?;
        conv::backward_weight(
            ctx,
            &self.spec,
            x,
            dy,
            &self.w.grad,
            self.b.as_ref().map(|b| &b.grad),
            true,
        )?;
        let dx = Tensor::empty(ctx, &x.shape)?;
        conv::backward_data(ctx, &self.spec, dy, &self.w.value, &dx, false)?;
        Ok(dx)
    }

    pub fn params(&mut self) -> Vec<&mut Param> {
        let mut v = vec![&mut self.w];
        v.extend(self.b.as_mut());
        v
    }
}

/// Partial convolution 2-D: `forward(x, mask) -> (y, new mask)`.
pub struct PartialConv {
    pub spec: ConvSpec,
    pub w: Param,
    pub b: Option<Param>,
    cache: Option<(T, T, PconvCache)>,
}

impl PartialConv {
    pub fn new(
        ctx: &GpuContext,
        name: &str,
        spec: ConvSpec,
        bias: bool,
        rng: &mut Rng,
    ) -> Result<PartialConv> {
        let c = Conv::new(ctx, name, spec, bias, rng)?;
        Ok(PartialConv {
            spec,
            w: c.w,
            b: c.b,
            cache: None,
        })
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T, m: T) -> Result<(T, T)> {
        let (y, cache) = pconv::forward(
            ctx,
            &self.spec,
            &x,
            &m,
            &self.w.value,
            self.b.as_ref().map(|b| &b.value),
        )?;
        let nm = cache.new_mask.clone();
        self.cache = Some((x, m, cache));
        Ok((Arc::new(y), nm))
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let (x, m, c) = cached(&self.cache, "partial conv")?;
        pconv::backward(
            ctx,
            &self.spec,
            x,
            m,
            c,
            &self.w.value,
            dy,
            &self.w.grad,
            self.b.as_ref().map(|b| &b.grad),
        )
    }

    pub fn params(&mut self) -> Vec<&mut Param> {
        let mut v = vec![&mut self.w];
        v.extend(self.b.as_mut());
        v
    }
}

/// Batch normalisation (`<name>.weight`, `<name>.bias`; running statistics are state, kept
/// in `running` = (mean, var)).
pub struct BatchNorm {
    pub gamma: Param,
    pub beta: Param,
    pub running: Tensor,
    pub eps: f32,
    pub momentum: f32,
    pub training: bool,
    cache: Option<(T, Tensor)>,
}

impl BatchNorm {
    pub fn new(ctx: &GpuContext, name: &str, channels: usize) -> Result<BatchNorm> {
        let mut run = vec![0.0; channels];
        run.extend(vec![1.0; channels]);
        Ok(BatchNorm {
            gamma: Param::new(
                ctx,
                format!("{name}.weight"),
                &[channels],
                &vec![1.0; channels],
            )?,
            beta: Param::new(
                ctx,
                format!("{name}.bias"),
                &[channels],
                &vec![0.0; channels],
            )?,
            running: Tensor::from_slice(ctx, &[2 * channels], &run)?,
            eps: 1e-5,
            momentum: 0.1,
            training: true,
            cache: None,
        })
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let (y, stats) = batchnorm::forward(
            ctx,
            &x,
            &self.gamma.value,
            &self.beta.value,
            &self.running,
            self.eps,
            self.momentum,
            self.training,
        )?;
        self.cache = Some((x, stats));
        Ok(Arc::new(y))
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let (x, stats) = cached(&self.cache, "batch norm")?;
        batchnorm::backward(
            ctx,
            x,
            dy,
            &self.gamma.value,
            stats,
            &self.gamma.grad,
            &self.beta.grad,
            self.training,
        )
    }

    pub fn params(&mut self) -> Vec<&mut Param> {
        vec![&mut self.gamma, &mut self.beta]
    }
}

/// An activation function as a layer.
pub struct Act {
    pub f: Activation,
    cache: Option<(T, T)>,
}

impl Act {
    pub fn new(f: Activation) -> Act {
        Act { f, cache: None }
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let y = Arc::new(elementwise::act_forward(ctx, self.f, &x)?);
        self.cache = Some((x, y.clone()));
        Ok(y)
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let (x, y) = cached(&self.cache, "activation")?;
        elementwise::act_backward(ctx, self.f, x, y, dy)
    }
}

/// Max pooling.
pub struct MaxPool {
    pub window: Window,
    cache: Option<(Vec<usize>, Tensor)>,
}

impl MaxPool {
    pub fn new(window: Window) -> MaxPool {
        MaxPool {
            window,
            cache: None,
        }
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let (y, arg) = pool::max_forward(ctx, &x, &self.window)?;
        self.cache = Some((x.shape.clone(), arg));
        Ok(Arc::new(y))
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let (shape, arg) = cached(&self.cache, "max pool")?;
        pool::max_backward(ctx, shape, dy, arg, &self.window)
    }
}

/// Fully connected layer (`<name>.weight` (O, I), `<name>.bias`).
pub struct Linear {
    pub w: Param,
    pub b: Option<Param>,
    x: Option<T>,
}

impl Linear {
    pub fn new(
        ctx: &GpuContext,
        name: &str,
        inputs: usize,
        outputs: usize,
        bias: bool,
        rng: &mut Rng,
    ) -> Result<Linear> {
        let w = Param::new(
            ctx,
            format!("{name}.weight"),
            &[outputs, inputs],
            &kaiming_uniform(rng, outputs * inputs, inputs),
        )?;
        let b = if bias {
            Some(Param::new(
                ctx,
                format!("{name}.bias"),
                &[outputs],
                &bias_uniform(rng, outputs, inputs),
            )?)
        } else {
            None
        };
        Ok(Linear { w, b, x: None })
    }

    pub fn forward(&mut self, ctx: &GpuContext, x: T) -> Result<T> {
        let y = lin::forward(ctx, &x, &self.w.value, self.b.as_ref().map(|b| &b.value))?;
        self.x = Some(x);
        Ok(Arc::new(y))
    }

    pub fn backward(&mut self, ctx: &GpuContext, dy: &Tensor) -> Result<Tensor> {
        let x = cached(&self.x, "linear")?;
        lin::backward(
            ctx,
            x,
            &self.w.value,
            dy,
            &self.w.grad,
            self.b.as_ref().map(|b| &b.grad),
        )
    }

    pub fn params(&mut self) -> Vec<&mut Param> {
        let mut v = vec![&mut self.w];
        v.extend(self.b.as_mut());
        v
    }
}
