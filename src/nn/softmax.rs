//! Softmax and log-softmax along one axis (`shaders/softmax.wgsl`), forward and backward, and
//! their tape ops: attention weights (DANet), policies (the planner), entropies.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels::softmax::Params;
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::{at, groups, GpuContext};
use anyhow::{bail, Result};

fn params(shape: &[usize], axis: usize) -> Result<Params> {
    if axis >= shape.len() {
        bail!("softmax over axis {axis} of a tensor of shape {shape:?}");
    }
    let inner: usize = shape[axis + 1..].iter().product();
    let outer: usize = shape[..axis].iter().product();
    Ok(Params {
        rows: (outer * inner) as u32,
        axis: shape[axis] as u32,
        inner: inner as u32,
        _p: 0,
    })
}

fn run(ctx: &GpuContext, entry: Kernel, p: &Params, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let y = Tensor::empty(ctx, &a.shape)?;
    ctx.dispatch(
        entry,
        p,
        &[at(1, a), at(2, b), at(3, &y)],
        groups(p.rows as usize),
    )?;
    Ok(y)
}

/// Softmax of `x` along `axis`.
pub fn forward(ctx: &GpuContext, x: &Tensor, axis: usize, log: bool) -> Result<Tensor> {
    let p = params(&x.shape, axis)?;
    run(
        ctx,
        if log {
            kernels::softmax::LOG_SOFTMAX
        } else {
            kernels::softmax::SOFTMAX
        },
        &p,
        x,
        x,
    )
}

/// The input gradient given the output `y` and its gradient `dy`.
pub fn backward(
    ctx: &GpuContext,
    y: &Tensor,
    dy: &Tensor,
    axis: usize,
    log: bool,
) -> Result<Tensor> {
    if y.shape != dy.shape {
        bail!("softmax gradient {:?} does not fit {:?}", dy.shape, y.shape);
    }
    let p = params(&y.shape, axis)?;
    run(
        ctx,
        if log {
            kernels::softmax::LOG_SOFTMAX_BACK
        } else {
            kernels::softmax::SOFTMAX_BACK
        },
        &p,
        y,
        dy,
    )
}

fn op(t: &Tape, x: &Var, axis: usize, log: bool) -> Result<Var> {
    let y = std::sync::Arc::new(forward(t.ctx(), x, axis, log)?);
    let yk = y.clone();
    // the output keeps the value the backward pass reads (no second copy)
    let out = t.record(&[x], y.view(&y.shape)?, move |ctx, dy| {
        Ok(vec![Some(backward(ctx, &yk, dy, axis, log)?)])
    });
    Ok(out)
}

/// Softmax along `axis`, on the tape.
pub fn softmax(t: &Tape, x: &Var, axis: usize) -> Result<Var> {
    op(t, x, axis, false)
}

/// Log-softmax along `axis`, on the tape.
pub fn log_softmax(t: &Tape, x: &Var, axis: usize) -> Result<Var> {
    op(t, x, axis, true)
}
