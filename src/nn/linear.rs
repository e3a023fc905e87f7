//! Fully connected layer `y = x W^T + b`, x (N, I), W (O, I), forward and backward
//! (`shaders/linear.wgsl`; the bias gradient is a channel sum from [`reduce`](super::reduce)).

use super::launch::{groups_1d, launch, Binding};
use super::reduce::channel_sum;
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    i: u32,
    o: u32,
    has_bias: u32,
    add: u32,
    _p: [u32; 3],
}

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
    launch(
        ctx,
        "linear",
        "forward",
        &p,
        &[
            Binding::Read(1, x),
            Binding::Read(2, w),
            Binding::Read(3, b.unwrap_or(w)),
            Binding::Write(4, &y),
        ],
        groups_1d(y.numel())?,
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
    launch(
        ctx,
        "linear",
        "backward_data",
        &p,
        &[
            Binding::Read(1, dy),
            Binding::Read(2, w),
            Binding::Write(4, &dx),
        ],
        groups_1d(dx.numel())?,
    )?;
    launch(
        ctx,
        "linear",
        "backward_weight",
        &p,
        &[
            Binding::Read(1, dy),
            Binding::Read(2, x),
            Binding::Write(4, dw),
        ],
        groups_1d(dw.numel())?,
    )?;
    if let Some(db) = db {
        channel_sum(ctx, dy, None, db, 1.0, true)?;
    }
    Ok(dx)
}
