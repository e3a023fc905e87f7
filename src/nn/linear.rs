//! Fully connected layer `y = x W^T + b`, x (N, I), W (O, I), forward and backward
//! (`shaders/linear.wgsl`; the bias gradient is a channel sum from [`reduce`](super::reduce)).

use super::reduce::channel_sum;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::linear::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups};
use anyhow::{bail, Result};

fn dims(x: &Tensor, w: &Tensor) -> Result<Params> {
    if x.shape.len() != 2 || w.shape.len() != 2 || x.shape[1] != w.shape[1] {
        bail!(
            "linear layer: input {:?} does not fit weight {:?} (N, I) x (O, I)",
            x.shape,
            w.shape
        );
    }
    Ok(Params {
        n: x.shape[0] as u32,
        i: x.shape[1] as u32,
        o: w.shape[0] as u32,
        ..Default::default()
    })
}

pub fn forward(ctx: &GpuContext, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    let mut p = dims(x, w)?;
    p.has_bias = b.is_some() as u32;
    let y = Tensor::empty(ctx, &[x.shape[0], w.shape[0]])?;
    super::stats::count(2.0 * (x.numel() * w.shape[0]) as f64);
    ctx.dispatch(
        kernels::linear::FORWARD,
        &p,
        &[at(1, x), at(2, w), at(3, b.unwrap_or(w)), at(4, &y)],
        groups(y.numel()),
    )?;
    Ok(y)
}

/// dx for input `x` (only its shape is used), dW and db accumulated.
pub fn backward(
    ctx: &GpuContext,
    x: &Tensor,
    w: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
) -> Result<Tensor> {
    let p = dims(x, w)?;
    if dy.shape != [x.shape[0], w.shape[0]] || dw.shape != w.shape {
        bail!("linear backward: gradient {:?} does not fit", dy.shape);
    }
    let dx = Tensor::empty(ctx, &x.shape)?;
    super::stats::count(4.0 * (x.numel() * w.shape[0]) as f64);
    ctx.dispatch(
        kernels::linear::BACKWARD_DATA,
        &p,
        &[at(1, dy), at(2, w), at(4, &dx)],
        groups(dx.numel()),
    )?;
    ctx.dispatch(
        kernels::linear::BACKWARD_WEIGHT,
        &p,
        &[at(1, dy), at(2, x), at(4, dw)],
        groups(dw.numel()),
    )?;
    if let Some(db) = db {
        channel_sum(ctx, dy, None, db, 1.0, true)?;
    }
    Ok(dx)
}

/// `x W^T + b` on the tape.
pub fn linear(t: &Tape, x: &Var, w: &Var, b: Option<&Var>) -> Result<Var> {
    let y = forward(t.ctx(), x, w, b.map(|b| &**b))?;
    let (xs, ws) = (x.arc(), w.arc());
    let has_bias = b.is_some();
    let mut inputs = vec![x, w];
    inputs.extend(b);
    Ok(t.record(&inputs, y, move |ctx, dy| {
        let dw = Tensor::zeros(ctx, &ws.shape)?;
        let db = has_bias
            .then(|| Tensor::zeros(ctx, &[ws.shape[0]]))
            .transpose()?;
        let dx = backward(ctx, &xs, &ws, dy, &dw, db.as_ref())?;
        let mut g = vec![Some(dx), Some(dw)];
        if has_bias {
            g.push(db);
        }
        Ok(g)
    }))
}
