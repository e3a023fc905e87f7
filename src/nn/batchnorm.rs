//! Batch normalisation over (N, spatial) per channel, training and inference, forward and
//! backward (`shaders/batchnorm.wgsl`; channel sums from [`reduce`](super::reduce)).

use super::concat::join;
use super::launch::{groups_1d, Batch, Binding};
use super::reduce::channel_sum;
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    count: u32,
    c: u32,
    plane: u32,
    m: f32,
    eps: f32,
    momentum: f32,
    training: u32,
    _p: u32,
}

fn params(x: &Tensor, eps: f32, momentum: f32, training: bool) -> Result<Params> {
    if x.shape.len() < 2 {
        bail!("batch norm needs an (N, C, ...) tensor, got {:?}", x.shape);
    }
    let plane: usize = x.shape[2..].iter().product();
    Ok(Params {
        count: x.numel() as u32,
        c: x.shape[1] as u32,
        plane: plane as u32,
        m: (x.shape[0] * plane) as f32,
        eps,
        momentum,
        training: training as u32,
        _p: 0,
    })
}

/// Forward: returns (y, stats = (mean[C], invstd[C])). `running` = (mean[C], var[C]) is moved
/// by `momentum` in training and used as the statistics in inference.
pub fn forward(
    ctx: &GpuContext,
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    running: &Tensor,
    eps: f32,
    momentum: f32,
    training: bool,
) -> Result<(Tensor, Tensor)> {
    let p = params(x, eps, momentum, training)?;
    let c = x.shape[1];
    if gamma.numel() != c || beta.numel() != c || running.numel() != 2 * c {
        bail!("batch-norm parameters do not match {c} channels");
    }
    let sums = Tensor::zeros(ctx, &[2 * c])?;
    if training {
        let (s1, s2) = (Tensor::empty(ctx, &[c])?, Tensor::empty(ctx, &[c])?);
        channel_sum(ctx, x, None, &s1, 1.0, false)?;
        channel_sum(ctx, x, Some(x), &s2, 1.0, false)?;
        join(ctx, &[&s1, &s2], &sums)?;
    }
    let stats = Tensor::empty(ctx, &[2 * c])?;
    let y = Tensor::empty(ctx, &x.shape)?;
    let mut b = Batch::new(ctx);
    b.dispatch(
        "batchnorm",
        "stats",
        &p,
        &[
            Binding::Read(2, &sums),
            Binding::Write(5, &stats),
            Binding::Write(6, running),
        ],
        [c.div_ceil(64) as u32, 1, 1],
    )?;
    b.dispatch(
        "batchnorm",
        "normalize",
        &p,
        &[
            Binding::Read(1, x),
            Binding::Read(2, &stats),
            Binding::Read(3, gamma),
            Binding::Read(4, beta),
            Binding::Write(5, &y),
        ],
        groups_1d(x.numel())?,
    )?;
    b.submit();
    Ok((y, stats))
}

/// Backward: dx, with dgamma and dbeta accumulated.
pub fn backward(
    ctx: &GpuContext,
    x: &Tensor,
    dy: &Tensor,
    gamma: &Tensor,
    stats: &Tensor,
    dgamma: &Tensor,
    dbeta: &Tensor,
    training: bool,
) -> Result<Tensor> {
    let p = params(x, 0.0, 0.0, training)?;
    let c = x.shape[1];
    if dy.shape != x.shape || dgamma.numel() != c || dbeta.numel() != c {
        bail!("batch-norm backward shapes do not match {:?}", x.shape);
    }
    let s1 = Tensor::empty(ctx, &[c])?;
    let s2 = Tensor::empty(ctx, &[c])?;
    channel_sum(ctx, dy, None, &s1, 1.0, false)?;
    channel_sum(ctx, dy, Some(x), &s2, 1.0, false)?;
    let sums = Tensor::empty(ctx, &[2 * c])?;
    join(ctx, &[&s1, &s2], &sums)?;
    let dx = Tensor::empty(ctx, &x.shape)?;
    let mut b = Batch::new(ctx);
    b.dispatch(
        "batchnorm",
        "backward",
        &p,
        &[
            Binding::Read(1, x),
            Binding::Read(2, &sums),
            Binding::Read(3, gamma),
            Binding::Read(4, stats),
            Binding::Write(5, &dx),
            Binding::Read(7, dy),
        ],
        groups_1d(x.numel())?,
    )?;
    b.dispatch(
        "batchnorm",
        "params",
        &p,
        &[
            Binding::Read(2, &sums),
            Binding::Read(4, stats),
            Binding::Write(5, dgamma),
            Binding::Write(6, dbeta),
        ],
        [c.div_ceil(64) as u32, 1, 1],
    )?;
    b.submit();
    Ok(dx)
}
