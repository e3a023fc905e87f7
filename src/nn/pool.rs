//! Max and average pooling, nearest up-sampling (2-D / 3-D) and MVCNN view max-pooling,
//! forward and backward (`shaders/pool.wgsl`).

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
use anyhow::{bail, Result};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    count: u32,
    c: u32,
    views: u32,
    plane: u32,
    i: [u32; 3],
    n: u32,
    o: [u32; 3],
    _p0: u32,
    k: [u32; 3],
    _p1: u32,
    s: [u32; 3],
    _p2: u32,
    pad: [u32; 3],
    _p3: u32,
}

/// A pooling window: kernel, stride and padding per axis (D, H, W); 2-D windows have 1, 1, 0
/// on D.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub kernel: [usize; 3],
    pub stride: [usize; 3],
    pub pad: [usize; 3],
}

impl Window {
    pub fn square(k: usize, stride: usize, pad: usize) -> Self {
        Window {
            kernel: [1, k, k],
            stride: [1, stride, stride],
            pad: [0, pad, pad],
        }
    }
    pub fn cube(k: usize, stride: usize, pad: usize) -> Self {
        Window {
            kernel: [k; 3],
            stride: [stride; 3],
            pad: [pad; 3],
        }
    }

    pub fn out_dims(&self, i: [usize; 3]) -> Result<[usize; 3]> {
        let mut o = [0; 3];
        for a in 0..3 {
            let (k, s, p) = (self.kernel[a], self.stride[a], self.pad[a]);
            if k == 0 || s == 0 || 2 * p > k || i[a] + 2 * p < k {
                bail!("pooling window {self:?} does not fit an input of extent {i:?}");
            }
            o[a] = (i[a] + 2 * p - k) / s + 1;
        }
        Ok(o)
    }
}

fn u3(v: [usize; 3]) -> [u32; 3] {
    v.map(|x| x as u32)
}

fn out_shape(x: &Tensor, e: [usize; 3]) -> Vec<usize> {
    let mut s = x.shape[..2].to_vec();
    s.extend_from_slice(&e[3 - (x.shape.len() - 2)..]);
    s
}

/// The row grid over an extent `e` (D, H, W) of `nc` planes: x along W, y the (D, H) rows,
/// z the planes (see `shaders/pool.wgsl`).
fn row_grid(e: [usize; 3], nc: usize) -> Result<Groups> {
    if e[0] * e[1] > 65535 || nc > 65535 {
        bail!("{nc} planes of extent {e:?} exceed one dispatch");
    }
    Ok(Groups::Grid([
        e[2].div_ceil(64) as u32,
        (e[0] * e[1]) as u32,
        nc as u32,
    ]))
}

/// Rows per workgroup of the up-sampling passes (`UP_ROWS` in the shader).
const UP_ROWS: usize = 8;

/// The up-sampling passes' grid over the input extent `e` of `nc` planes: x along W, y
/// blocks of [`UP_ROWS`] (D, H) rows, z the planes.
fn up_grid(e: [usize; 3], nc: usize) -> Result<Groups> {
    row_grid([1, (e[0] * e[1]).div_ceil(UP_ROWS), e[2]], nc)
}

fn params(x_shape: (usize, usize, [usize; 3]), o: [usize; 3], w: &Window, count: usize) -> Params {
    let (n, c, i) = x_shape;
    Params {
        count: count as u32,
        c: c as u32,
        n: n as u32,
        i: u3(i),
        o: u3(o),
        k: u3(w.kernel),
        s: u3(w.stride),
        pad: u3(w.pad),
        ..Default::default()
    }
}

/// Max pooling: (output, arg-max positions for the backward pass).
pub fn max_forward(ctx: &GpuContext, x: &Tensor, w: &Window) -> Result<(Tensor, Tensor)> {
    let (n, c, i) = x.ncdhw()?;
    let o = w.out_dims(i)?;
    let y = Tensor::empty(ctx, &out_shape(x, o))?;
    let arg = Tensor::empty(ctx, &y.shape)?;
    let p = params((n, c, i), o, w, y.numel());
    ctx.dispatch(
        kernels::pool::MAX_FORWARD,
        &p,
        &[at(1, x), at(3, &y), at(4, &arg)],
        row_grid(o, n * c)?,
    )?;
    Ok((y, arg))
}

/// Gradient of max pooling for an input of shape `x_shape`.
pub fn max_backward(
    ctx: &GpuContext,
    x_shape: &[usize],
    dy: &Tensor,
    arg: &Tensor,
    w: &Window,
) -> Result<Tensor> {
    let dx = Tensor::empty(ctx, x_shape)?;
    let (n, c, i) = dx.ncdhw()?;
    let o = w.out_dims(i)?;
    if dy.shape != out_shape(&dx, o) || arg.shape != dy.shape {
        bail!(
            "max-pool gradient of shape {:?} does not fit input {x_shape:?}",
            dy.shape
        );
    }
    let p = params((n, c, i), o, w, dx.numel());
    // windows that tile the input scatter from the outputs, others gather at the inputs
    let tiled =
        w.stride == w.kernel && w.pad == [0; 3] && (0..3).all(|a| o[a] * w.kernel[a] == i[a]);
    let (entry, grid) = if tiled {
        (kernels::pool::MAX_BACKWARD_TILED, row_grid(o, n * c)?)
    } else {
        (kernels::pool::MAX_BACKWARD_GATHER, groups(dx.numel()))
    };
    ctx.dispatch(entry, &p, &[at(1, dy), at(2, arg), at(3, &dx)], grid)?;
    Ok(dx)
}

/// Average pooling (padding counted in the divisor).
pub fn avg_forward(ctx: &GpuContext, x: &Tensor, w: &Window) -> Result<Tensor> {
    let (n, c, i) = x.ncdhw()?;
    let o = w.out_dims(i)?;
    let y = Tensor::empty(ctx, &out_shape(x, o))?;
    let p = params((n, c, i), o, w, y.numel());
    ctx.dispatch(
        kernels::pool::AVG_FORWARD,
        &p,
        &[at(1, x), at(3, &y)],
        row_grid(o, n * c)?,
    )?;
    Ok(y)
}

pub fn avg_backward(
    ctx: &GpuContext,
    x_shape: &[usize],
    dy: &Tensor,
    w: &Window,
) -> Result<Tensor> {
    let dx = Tensor::empty(ctx, x_shape)?;
    let (n, c, i) = dx.ncdhw()?;
    let o = w.out_dims(i)?;
    if dy.shape != out_shape(&dx, o) {
        bail!(
            "avg-pool gradient of shape {:?} does not fit input {x_shape:?}",
            dy.shape
        );
    }
    let p = params((n, c, i), o, w, dx.numel());
    // binding 2 (the arg-max of the max pool) is referenced by the shared gather but unread here
    ctx.dispatch(
        kernels::pool::AVG_BACKWARD,
        &p,
        &[at(1, dy), at(2, dy), at(3, &dx)],
        groups(dx.numel()),
    )?;
    Ok(dx)
}

/// Nearest up-sampling by integer `factor` per axis (D, H, W).
pub fn upsample_forward(ctx: &GpuContext, x: &Tensor, factor: [usize; 3]) -> Result<Tensor> {
    let (n, c, i) = x.ncdhw()?;
    if factor.contains(&0) {
        bail!("up-sampling factors must be positive");
    }
    let o = [i[0] * factor[0], i[1] * factor[1], i[2] * factor[2]];
    let y = Tensor::empty(ctx, &out_shape(x, o))?;
    let w = Window {
        kernel: factor,
        stride: [1; 3],
        pad: [0; 3],
    };
    let p = params((n, c, i), o, &w, y.numel());
    ctx.dispatch(
        kernels::pool::UP_FORWARD,
        &p,
        &[at(1, x), at(3, &y)],
        up_grid(i, n * c)?,
    )?;
    Ok(y)
}

pub fn upsample_backward(ctx: &GpuContext, dy: &Tensor, factor: [usize; 3]) -> Result<Tensor> {
    let (n, c, o) = dy.ncdhw()?;
    if (0..3).any(|a| factor[a] == 0 || o[a] % factor[a] != 0) {
        bail!(
            "gradient of shape {:?} is not a multiple of the factors {factor:?}",
            dy.shape
        );
    }
    let i = [o[0] / factor[0], o[1] / factor[1], o[2] / factor[2]];
    let dx = Tensor::empty(ctx, &out_shape(dy, i))?;
    let w = Window {
        kernel: factor,
        stride: [1; 3],
        pad: [0; 3],
    };
    let p = params((n, c, i), o, &w, dx.numel());
    ctx.dispatch(
        kernels::pool::UP_BACKWARD,
        &p,
        &[at(1, dy), at(3, &dx)],
        up_grid(i, n * c)?,
    )?;
    Ok(dx)
}

/// MVCNN view pooling: `x` holds `views` consecutive rows per item, (N*V, ...) -> (N, ...).
/// Returns (max, arg-max view).
pub fn view_max_forward(ctx: &GpuContext, x: &Tensor, views: usize) -> Result<(Tensor, Tensor)> {
    if views == 0 || x.shape.is_empty() || !x.shape[0].is_multiple_of(views) {
        bail!(
            "{views} views do not divide the leading dimension of {:?}",
            x.shape
        );
    }
    let mut shape = x.shape.clone();
    shape[0] /= views;
    let y = Tensor::empty(ctx, &shape)?;
    let arg = Tensor::empty(ctx, &shape)?;
    let p = Params {
        count: y.numel() as u32,
        views: views as u32,
        plane: (x.numel() / x.shape[0]) as u32,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::pool::VIEW_MAX_FORWARD,
        &p,
        &[at(1, x), at(3, &y), at(4, &arg)],
        groups(y.numel()),
    )?;
    Ok((y, arg))
}

pub fn view_max_backward(
    ctx: &GpuContext,
    dy: &Tensor,
    arg: &Tensor,
    views: usize,
) -> Result<Tensor> {
    if arg.shape != dy.shape || dy.shape.is_empty() {
        bail!(
            "view-pool gradient {:?} and arg-max {:?} differ",
            dy.shape,
            arg.shape
        );
    }
    let mut shape = dy.shape.clone();
    shape[0] *= views;
    let dx = Tensor::empty(ctx, &shape)?;
    let p = Params {
        count: dx.numel() as u32,
        views: views as u32,
        plane: (dy.numel() / dy.shape[0]) as u32,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::pool::VIEW_MAX_BACKWARD,
        &p,
        &[at(1, dy), at(2, arg), at(3, &dx)],
        groups(dx.numel()),
    )?;
    Ok(dx)
}

/// Max pooling on the tape.
pub fn max_pool(t: &Tape, x: &Var, w: &Window) -> Result<Var> {
    let (y, arg) = max_forward(t.ctx(), x, w)?;
    let (shape, w) = (x.shape.clone(), *w);
    Ok(t.record(&[x], y, move |ctx, dy| {
        Ok(vec![Some(max_backward(ctx, &shape, dy, &arg, &w)?)])
    }))
}

/// Average pooling (padding counted) on the tape.
pub fn avg_pool(t: &Tape, x: &Var, w: &Window) -> Result<Var> {
    let y = avg_forward(t.ctx(), x, w)?;
    let (shape, w) = (x.shape.clone(), *w);
    Ok(t.record(&[x], y, move |ctx, dy| {
        Ok(vec![Some(avg_backward(ctx, &shape, dy, &w)?)])
    }))
}

/// Nearest up-sampling by `factor` per axis (D, H, W) on the tape.
pub fn upsample(t: &Tape, x: &Var, factor: [usize; 3]) -> Result<Var> {
    let y = upsample_forward(t.ctx(), x, factor)?;
    Ok(t.record(&[x], y, move |ctx, dy| {
        Ok(vec![Some(upsample_backward(ctx, dy, factor)?)])
    }))
}

/// MVCNN view max-pooling of (N*V, ...) rows into (N, ...) on the tape.
pub fn view_max(t: &Tape, x: &Var, views: usize) -> Result<Var> {
    let (y, arg) = view_max_forward(t.ctx(), x, views)?;
    Ok(t.record(&[x], y, move |ctx, dy| {
        Ok(vec![Some(view_max_backward(ctx, dy, &arg, views)?)])
    }))
}
