//! Bilinear grid sampling (appearance flow), forward and backward to both the input and the
//! grid (`shaders/grid_sample.wgsl`); PyTorch's `grid_sample` with `align_corners=False` and
//! zero padding.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::grid_sample::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups};
use anyhow::{bail, Result};

fn params(x: &Tensor, grid: &Tensor) -> Result<Params> {
    match (&x.shape[..], &grid.shape[..]) {
        ([n, c, h, w], [gn, ho, wo, 2]) if n == gn => Ok(Params {
            n: *n as u32,
            c: *c as u32,
            h: *h as u32,
            w: *w as u32,
            ho: *ho as u32,
            wo: *wo as u32,
            ..Default::default()
        }),
        _ => bail!(
            "grid sampling takes x (N, C, H, W) and grid (N, Ho, Wo, 2), got {:?} and {:?}",
            x.shape,
            grid.shape
        ),
    }
}

pub fn forward(ctx: &GpuContext, x: &Tensor, grid: &Tensor) -> Result<Tensor> {
    let p = params(x, grid)?;
    let y = Tensor::empty(ctx, &[x.shape[0], x.shape[1], grid.shape[1], grid.shape[2]])?;
    ctx.dispatch(
        kernels::grid_sample::FORWARD,
        &p,
        &[at(1, x), at(2, grid), at(4, &y)],
        groups(y.numel()),
    )?;
    Ok(y)
}

/// (dx, dgrid) for the output gradient `dy`.
pub fn backward(
    ctx: &GpuContext,
    x: &Tensor,
    grid: &Tensor,
    dy: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let p = params(x, grid)?;
    if dy.shape != [x.shape[0], x.shape[1], grid.shape[1], grid.shape[2]] {
        bail!("grid-sample gradient {:?} does not fit", dy.shape);
    }
    let dx = Tensor::zeros(ctx, &x.shape)?;
    let dgrid = Tensor::empty(ctx, &grid.shape)?;
    ctx.dispatch(
        kernels::grid_sample::BACKWARD_INPUT,
        &p,
        &[at(2, grid), at(3, dy), at(5, &dx)],
        groups(dy.numel()),
    )?;
    ctx.dispatch(
        kernels::grid_sample::BACKWARD_GRID,
        &p,
        &[at(1, x), at(2, grid), at(3, dy), at(4, &dgrid)],
        groups(grid.numel() / 2),
    )?;
    Ok((dx, dgrid))
}

/// Bilinear sampling of `x` at `grid` on the tape (gradients to both).
pub fn grid_sample(t: &Tape, x: &Var, grid: &Var) -> Result<Var> {
    let y = forward(t.ctx(), x, grid)?;
    let (xs, gs) = (x.arc(), grid.arc());
    Ok(t.record(&[x, grid], y, move |ctx, dy| {
        let (dx, dg) = backward(ctx, &xs, &gs, dy)?;
        Ok(vec![Some(dx), Some(dg)])
    }))
}
