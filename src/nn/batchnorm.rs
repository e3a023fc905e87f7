//! Batch normalisation over (N, spatial) per channel, training and inference, forward and
//! backward (`shaders/batchnorm.wgsl`; channel sums from [`reduce`](super::reduce)).

use super::elementwise::Activation;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::batchnorm::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, Groups};
use anyhow::{bail, Result};

/// Positions summed by one invocation of the moment passes (over the whole batch).
const CHUNK: usize = 2048;

/// What may follow the normalisation in the same pass.
fn act_code(act: Option<Activation>) -> Result<(u32, f32)> {
    Ok(match act {
        None => (0, 0.0),
        Some(Activation::Relu) => (1, 0.0),
        Some(Activation::LeakyRelu(a)) => (2, a),
        Some(f) => bail!("batch norm fuses ReLU and LeakyReLU, not {f:?}"),
    })
}

fn params(x: &Tensor, act: Option<Activation>, training: bool) -> Result<Params> {
    if x.shape.len() < 2 {
        bail!("batch norm needs an (N, C, ...) tensor, got {:?}", x.shape);
    }
    let (n, c) = (x.shape[0], x.shape[1]);
    let plane: usize = x.shape[2..].iter().product();
    if c > 65535 || n > 65535 {
        bail!("batch norm of {:?} exceeds one dispatch", x.shape);
    }
    let chunk = CHUNK.div_ceil(n).max(64);
    let (act, alpha) = act_code(act)?;
    Ok(Params {
        n: n as u32,
        c: c as u32,
        plane: plane as u32,
        m: (n * plane) as f32,
        training: training as u32,
        act,
        alpha,
        chunk: chunk as u32,
        chunks: plane.div_ceil(chunk).max(1) as u32,
        ..Default::default()
    })
}

/// The grid of the per-element passes: positions along x (each invocation striding over the
/// plane), channel along y, batch item along z.
fn plane_grid(p: &Params) -> Groups {
    crate::gpu::plane_groups(p.plane as usize, p.c, p.n)
}

fn moment_grid(p: &Params) -> Groups {
    Groups::Grid([p.chunks.div_ceil(64), p.c, 1])
}

fn channel_grid(p: &Params) -> Groups {
    Groups::Grid([p.c.div_ceil(64), 1, 1])
}

/// Forward, `act` applied after the affine map: returns (y, stats = (mean[C], invstd[C])).
/// `running` = (mean[C], var[C]) is moved by `momentum` in training and used as the
/// statistics in inference.
pub fn forward(
    ctx: &GpuContext,
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    running: &Tensor,
    eps: f32,
    momentum: f32,
    training: bool,
    act: Option<Activation>,
) -> Result<(Tensor, Tensor)> {
    let p = Params {
        eps,
        momentum,
        ..params(x, act, training)?
    };
    let c = p.c as usize;
    if gamma.numel() != c || beta.numel() != c || running.numel() != 2 * c {
        bail!("batch-norm parameters do not match {c} channels");
    }
    let part = Tensor::empty(ctx, &[2, c, p.chunks as usize])?;
    if training {
        ctx.dispatch(
            kernels::batchnorm::MOMENTS,
            &p,
            &[at(1, x), at(8, &part)],
            moment_grid(&p),
        )?;
    }
    let stats = Tensor::empty(ctx, &[2 * c])?;
    ctx.dispatch(
        kernels::batchnorm::STATS,
        &p,
        &[at(5, &stats), at(6, running), at(8, &part)],
        channel_grid(&p),
    )?;
    let y = Tensor::empty(ctx, &x.shape)?;
    ctx.dispatch(
        kernels::batchnorm::NORMALIZE,
        &p,
        &[
            at(1, x),
            at(2, &stats),
            at(3, gamma),
            at(4, beta),
            at(5, &y),
        ],
        plane_grid(&p),
    )?;
    Ok((y, stats))
}

/// Backward of [`forward`] (the same `act`, the output gradient `dy`): dx, with dgamma and
/// dbeta accumulated.
pub fn backward(
    ctx: &GpuContext,
    x: &Tensor,
    dy: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    stats: &Tensor,
    dgamma: &Tensor,
    dbeta: &Tensor,
    training: bool,
    act: Option<Activation>,
) -> Result<Tensor> {
    let p = params(x, act, training)?;
    let c = p.c as usize;
    if dy.shape != x.shape || dgamma.numel() != c || dbeta.numel() != c {
        bail!("batch-norm backward shapes do not match {:?}", x.shape);
    }
    let part = Tensor::empty(ctx, &[2, c, p.chunks as usize])?;
    let common = || vec![at(1, x), at(2, stats), at(3, gamma), at(4, beta), at(7, dy)];
    let mut binds = common();
    binds.push(at(8, &part));
    ctx.dispatch(
        kernels::batchnorm::GRAD_MOMENTS,
        &p,
        &binds,
        moment_grid(&p),
    )?;
    let gsums = Tensor::empty(ctx, &[2 * c])?;
    ctx.dispatch(
        kernels::batchnorm::GRAD_STATS,
        &p,
        &[at(5, &gsums), at(8, &part)],
        channel_grid(&p),
    )?;
    let dx = Tensor::empty(ctx, &x.shape)?;
    let mut binds = common();
    binds.extend([at(5, &dx), at(9, &gsums)]);
    ctx.dispatch(kernels::batchnorm::BACKWARD, &p, &binds, plane_grid(&p))?;
    ctx.dispatch(
        kernels::batchnorm::PARAMS,
        &p,
        &[at(2, stats), at(9, &gsums), at(10, dgamma), at(11, dbeta)],
        channel_grid(&p),
    )?;
    Ok(dx)
}

/// Batch norm on the tape, then `act` in the same pass: batch statistics (moving `running`
/// by `momentum`) when `training`, else the running statistics.
pub fn batch_norm(
    t: &Tape,
    x: &Var,
    gamma: &Var,
    beta: &Var,
    running: &Tensor,
    eps: f32,
    momentum: f32,
    training: bool,
    act: Option<Activation>,
) -> Result<Var> {
    let (y, stats) = forward(
        t.ctx(),
        x,
        gamma,
        beta,
        running,
        eps,
        momentum,
        training,
        act,
    )?;
    let (xs, gs, bs) = (x.arc(), gamma.arc(), beta.arc());
    Ok(t.record(&[x, gamma, beta], y, move |ctx, dy| {
        let c = gs.numel();
        let (dg, db) = (Tensor::zeros(ctx, &[c])?, Tensor::zeros(ctx, &[c])?);
        let dx = backward(ctx, &xs, dy, &gs, &bs, &stats, &dg, &db, training, act)?;
        Ok(vec![Some(dx), Some(dg), Some(db)])
    }))
}
