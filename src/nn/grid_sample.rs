//! Bilinear grid sampling (appearance flow), forward and backward to both the input and the
//! grid (`shaders/grid_sample.wgsl`); PyTorch's `grid_sample` with `align_corners=False` and
//! zero padding.

use super::launch::{groups_1d, launch, Binding};
use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    c: u32,
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    _p: [u32; 2],
}

fn params(x: &Tensor, grid: &Tensor) -> Result<Params> {
    match (&x.shape[..], &grid.shape[..]) {
        ([n, c, h, w], [gn, ho, wo, 2]) if n == gn => Ok(Params {
            n: *n as u32,
            c: *c as u32,
            h: *h as u32,
            w: *w as u32,
            ho: *ho as u32,
            wo: *wo as u32,
            _p: [0; 2],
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
    launch(
        ctx,
        "grid_sample",
        "forward",
        &p,
        &[
            Binding::Read(1, x),
            Binding::Read(2, grid),
            Binding::Write(4, &y),
        ],
        groups_1d(y.numel())?,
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
    launch(
        ctx,
        "grid_sample",
        "backward_input",
        &p,
        &[
            Binding::Read(2, grid),
            Binding::Read(3, dy),
            Binding::Write(5, &dx),
        ],
        groups_1d(dy.numel())?,
    )?;
    launch(
        ctx,
        "grid_sample",
        "backward_grid",
        &p,
        &[
            Binding::Read(1, x),
            Binding::Read(2, grid),
            Binding::Read(3, dy),
            Binding::Write(4, &dgrid),
        ],
        groups_1d(grid.numel() / 2)?,
    )?;
    Ok((dx, dgrid))
}
