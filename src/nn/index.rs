//! Indexing along the last axis of (R, C) rows (`shaders/index.wgsl`): arg-max (the greedy
//! action, predicted classes) and gather with its scatter gradient (the log-probability and
//! Q-value of the chosen action), and the tape op of gather.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::index::Params;
use crate::gpu::{at, groups, GpuContext};
use anyhow::{bail, Result};

fn rows(x: &Tensor) -> Result<Params> {
    let Some((&cols, lead)) = x.shape.split_last() else {
        bail!("indexing needs a tensor with an axis, got a scalar");
    };
    if cols == 0 {
        bail!("indexing an empty axis of {:?}", x.shape);
    }
    Ok(Params {
        rows: lead.iter().product::<usize>() as u32,
        cols: cols as u32,
        ..Default::default()
    })
}

/// The index of the largest value of each row (the first on ties), as f32: shape (R,).
pub fn argmax(ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
    let p = rows(x)?;
    let out = Tensor::empty(ctx, &[p.rows as usize])?;
    ctx.dispatch(
        kernels::index::ARGMAX,
        &p,
        &[at(1, x), at(2, x), at(3, &out)],
        groups(p.rows as usize),
    )?;
    Ok(out)
}

/// `x[r, idx[r]]` for every row on the tape; `idx` holds one index per row (as f32).
pub fn gather(t: &Tape, x: &Var, idx: &Tensor) -> Result<Var> {
    let p = rows(x)?;
    if idx.numel() != p.rows as usize {
        bail!(
            "gather: {} indices for {} rows of {:?}",
            idx.numel(),
            p.rows,
            x.shape
        );
    }
    let ctx = t.ctx();
    let out = Tensor::empty(ctx, &[p.rows as usize])?;
    ctx.dispatch(
        kernels::index::GATHER,
        &p,
        &[at(1, x), at(2, idx), at(3, &out)],
        groups(p.rows as usize),
    )?;
    let (idx, shape) = (idx.duplicate(ctx)?, x.shape.clone());
    Ok(t.record(&[x], out, move |ctx, dy| {
        let dx = Tensor::empty(ctx, &shape)?;
        ctx.dispatch(
            kernels::index::SCATTER,
            &p,
            &[at(1, dy), at(2, &idx), at(3, &dx)],
            groups((p.rows * p.cols) as usize),
        )?;
        Ok(vec![Some(dx)])
    }))
}
