//! Batch normalisation over (N, spatial) per channel, training and inference, forward and
//! backward (`shaders/batchnorm.wgsl`; channel sums from [`reduce`](super::reduce)).

use super::concat::join;
use super::reduce::channel_sum;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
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
    ctx.dispatch(
        "batchnorm",
        "stats",
        &p,
        &[at(2, &sums), at(5, &stats), at(6, running)],
        Groups::Grid([c.div_ceil(64) as u32, 1, 1]),
    )?;
    ctx.dispatch(
        "batchnorm",
        "normalize",
        &p,
        &[
            at(1, x),
            at(2, &stats),
            at(3, gamma),
            at(4, beta),
            at(5, &y),
        ],
        groups(x.numel()),
    )?;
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
    ctx.dispatch(
        "batchnorm",
        "backward",
        &p,
        &[
            at(1, x),
            at(2, &sums),
            at(3, gamma),
            at(4, stats),
            at(5, &dx),
            at(7, dy),
        ],
        groups(x.numel()),
    )?;
    ctx.dispatch(
        "batchnorm",
        "params",
        &p,
        &[at(2, &sums), at(4, stats), at(5, dgamma), at(6, dbeta)],
        Groups::Grid([c.div_ceil(64) as u32, 1, 1]),
    )?;
    Ok(dx)
}

/// Batch norm on the tape: batch statistics (moving `running` by `momentum`) when
/// `training`, else the running statistics.
pub fn batch_norm(
    t: &Tape,
    x: &Var,
    gamma: &Var,
    beta: &Var,
    running: &Tensor,
    eps: f32,
    momentum: f32,
    training: bool,
) -> Result<Var> {
    let (y, stats) = forward(t.ctx(), x, gamma, beta, running, eps, momentum, training)?;
    let (xs, gs) = (x.arc(), gamma.arc());
    Ok(t.record(&[x, gamma, beta], y, move |ctx, dy| {
        let c = gs.numel();
        let (dg, db) = (Tensor::zeros(ctx, &[c])?, Tensor::zeros(ctx, &[c])?);
        let dx = backward(ctx, &xs, dy, &gs, &stats, &dg, &db, training)?;
        Ok(vec![Some(dx), Some(dg), Some(db)])
    }))
}
