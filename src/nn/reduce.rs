//! Sums on the GPU (`shaders/reduce.wgsl`): per channel of an NC... tensor (bias gradients,
//! batch statistics) and over everything (losses, gradient norms), in two stages of short loops.

use super::elementwise::fill_scaled;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::reduce::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
use anyhow::{bail, Result};

const CHUNK: usize = 2048;

/// `out[c] (+)= alpha * sum_{n,q} a[n,c,q] (* b[n,c,q])` for an (N, C, ...) tensor; `b` may
/// also have one channel (a mask, `b[n,0,q]`).
pub fn channel_sum(
    ctx: &GpuContext,
    a: &Tensor,
    b: Option<&Tensor>,
    out: &Tensor,
    alpha: f32,
    add: bool,
) -> Result<()> {
    if a.shape.len() < 2 {
        bail!("channel sums need an (N, C, ...) tensor, got {:?}", a.shape);
    }
    let (n, c) = (a.shape[0], a.shape[1]);
    let plane: usize = a.shape[2..].iter().product();
    let one_channel = |b: &Tensor| {
        b.shape.len() == a.shape.len() && b.shape[..2] == [n, 1] && b.shape[2..] == a.shape[2..]
    };
    if out.numel() != c || b.is_some_and(|b| b.shape != a.shape && !one_channel(b)) {
        bail!(
            "channel sum of {:?} into {:?} does not fit",
            a.shape,
            out.shape
        );
    }
    // chunks of the plane, each summed over the batch: about CHUNK elements an invocation
    let chunk = CHUNK.div_ceil(n).max(64);
    let chunks = plane.div_ceil(chunk).max(1);
    if c > 65535 {
        bail!("{c} channels exceed one dispatch");
    }
    let part = Tensor::empty(ctx, &[c, chunks])?;
    let p = Params {
        n: n as u32,
        channels: c as u32,
        plane: plane as u32,
        chunk: chunk as u32,
        chunks: chunks as u32,
        with_b: match b {
            None => 0,
            Some(b) if b.shape == a.shape => 1,
            Some(_) => 2,
        },
        alpha,
        add: add as u32,
    };
    ctx.dispatch(
        kernels::reduce::CHANNEL_PARTIAL,
        &p,
        &[at(1, a), at(2, b.unwrap_or(a)), at(3, &part)],
        Groups::Grid([chunks.div_ceil(64) as u32, c as u32, 1]),
    )?;
    ctx.dispatch(
        kernels::reduce::FINISH,
        &p,
        &[at(1, &part), at(3, out)],
        Groups::Grid([c.div_ceil(64) as u32, 1, 1]),
    )?;
    Ok(())
}

/// `out[0] (+)= alpha * sum_i a[i] (* b[i])`.
pub fn sum(
    ctx: &GpuContext,
    a: &Tensor,
    b: Option<&Tensor>,
    out: &Tensor,
    alpha: f32,
    add: bool,
) -> Result<()> {
    if b.is_some_and(|b| b.numel() != a.numel()) {
        bail!(
            "sum of products: sizes of {:?} and {:?} differ",
            a.shape,
            b.unwrap().shape
        );
    }
    let chunks = a.numel().div_ceil(CHUNK).max(1);
    let part = Tensor::empty(ctx, &[chunks])?;
    let p = Params {
        n: a.numel() as u32,
        channels: 1,
        chunk: CHUNK as u32,
        chunks: chunks as u32,
        with_b: b.is_some() as u32,
        alpha,
        add: add as u32,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::reduce::SUM_PARTIAL,
        &p,
        &[at(1, a), at(2, b.unwrap_or(a)), at(3, &part)],
        groups(chunks),
    )?;
    ctx.dispatch(
        kernels::reduce::FINISH,
        &p,
        &[at(1, &part), at(3, out)],
        Groups::Grid([1, 1, 1]),
    )?;
    Ok(())
}

/// The sum of all elements, read back.
pub fn total(ctx: &GpuContext, a: &Tensor) -> Result<f32> {
    let out = Tensor::empty(ctx, &[1])?;
    sum(ctx, a, None, &out, 1.0, false)?;
    Ok(out.read(ctx)?[0])
}

/// `alpha * sum(x)` as a one-element tensor, on the tape.
pub fn sum_scaled(t: &Tape, x: &Var, alpha: f32) -> Result<Var> {
    let ctx = t.ctx();
    let out = Tensor::empty(ctx, &[1])?;
    sum(ctx, x, None, &out, alpha, false)?;
    let shape = x.shape.clone();
    Ok(t.record(&[x], out, move |ctx, dy| {
        let dx = Tensor::empty(ctx, &shape)?;
        fill_scaled(ctx, &dx, dy, alpha)?;
        Ok(vec![Some(dx)])
    }))
}

/// The mean of all elements as a one-element tensor, on the tape.
pub fn mean(t: &Tape, x: &Var) -> Result<Var> {
    sum_scaled(t, x, 1.0 / x.numel().max(1) as f32)
}
