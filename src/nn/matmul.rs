//! Batched matrix products with optional transposes (`shaders/matmul.wgsl`) and their tape op:
//! DANet's position and channel attention.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::matmul::Params;
use crate::gpu::{at, groups, GpuContext};
use anyhow::{bail, Result};

/// (batch, m, k, n) of `op(a) op(b)` for (B, r, c) operands, or an error naming the shapes.
pub fn dims(a: &[usize], b: &[usize], ta: bool, tb: bool) -> Result<(usize, usize, usize, usize)> {
    let (&[ba, a1, a2], &[bb, b1, b2]) = (a, b) else {
        bail!("batched products take (B, rows, cols) tensors, got {a:?} and {b:?}");
    };
    let (m, ka) = if ta { (a2, a1) } else { (a1, a2) };
    let (kb, n) = if tb { (b2, b1) } else { (b1, b2) };
    if ba != bb || ka != kb {
        bail!("cannot multiply {a:?} (transposed: {ta}) by {b:?} (transposed: {tb})");
    }
    Ok((ba, m, ka, n))
}

/// `op(a) op(b)` per batch item: (B, m, n). A transposed `b` is first copied into (K, N) order
/// (see `shaders/matmul.wgsl`): the product then reads it lane-contiguously, and each output is
/// the same sum in the same order.
pub fn bmm(ctx: &GpuContext, a: &Tensor, b: &Tensor, ta: bool, tb: bool) -> Result<Tensor> {
    let (batch, m, k, n) = dims(&a.shape, &b.shape, ta, tb)?;
    let bt;
    let (b, tb) = if tb && n > 1 {
        bt = transpose_last(ctx, b)?;
        (&bt, false)
    } else {
        (b, tb)
    };
    let c = Tensor::empty(ctx, &[batch, m, n])?;
    super::stats::count(2.0 * (batch * m * n * k) as f64);
    let p = Params {
        batch: batch as u32,
        m: m as u32,
        n: n as u32,
        k: k as u32,
        ta: ta as u32,
        tb: tb as u32,
        groups_n: n.div_ceil(4) as u32,
        groups_m: m.div_ceil(4) as u32,
    };
    ctx.dispatch_with(
        kernels::matmul::BMM,
        &[("TA", ta as u32), ("TB", tb as u32)],
        &p,
        &[at(1, a), at(2, b), at(3, &c)],
        groups(batch * m.div_ceil(4) * n.div_ceil(4)),
    )?;
    Ok(c)
}

/// `op(a) op(b)` on the tape (see the module docs of `shaders/matmul.wgsl` for the layout).
pub fn matmul(t: &Tape, a: &Var, b: &Var, ta: bool, tb: bool) -> Result<Var> {
    let c = bmm(t.ctx(), a, b, ta, tb)?;
    let (av, bv) = (a.arc(), b.arc());
    let want = (a.is_tracked(), b.is_tracked());
    Ok(t.record(&[a, b], c, move |ctx, dc| {
        // the closed forms of each transpose case
        let ga = want
            .0
            .then(|| match (ta, tb) {
                (false, false) => bmm(ctx, dc, &bv, false, true),
                (true, false) => bmm(ctx, &bv, dc, false, true),
                (false, true) => bmm(ctx, dc, &bv, false, false),
                (true, true) => bmm(ctx, &bv, dc, true, true),
            })
            .transpose()?;
        let gb = want
            .1
            .then(|| match (ta, tb) {
                (false, false) => bmm(ctx, &av, dc, true, false),
                (true, false) => bmm(ctx, &av, dc, false, false),
                (false, true) => bmm(ctx, dc, &av, true, false),
                (true, true) => bmm(ctx, dc, &av, true, true),
            })
            .transpose()?;
        Ok(vec![ga, gb])
    }))
}

/// The last two axes of a (B, R, C) tensor swapped: (B, C, R).
pub fn transpose_last(ctx: &GpuContext, a: &Tensor) -> Result<Tensor> {
    let [b, r, c] = a.shape[..] else {
        bail!(
            "transposing takes a (B, rows, cols) tensor, got {:?}",
            a.shape
        );
    };
    let out = Tensor::empty(ctx, &[b, c, r])?;
    let p = Params {
        batch: b as u32,
        m: r as u32,
        n: c as u32,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::matmul::TRANSPOSE,
        &p,
        &[at(1, a), at(2, a), at(3, &out)],
        groups(b * r * c),
    )?;
    Ok(out)
}

/// The last two axes swapped, on the tape.
pub fn transpose(t: &Tape, x: &Var) -> Result<Var> {
    let y = transpose_last(t.ctx(), x)?;
    Ok(t.record(&[x], y, |ctx, dy| Ok(vec![Some(transpose_last(ctx, dy)?)])))
}
