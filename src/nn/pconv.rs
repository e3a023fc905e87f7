//! Partial convolution 2-D (NVIDIA's formula) on top of [`conv`](super::conv): the convolution
//! sees `X * M`, its output is rescaled by `sum(1) / sum(M)` over each window and zeroed where
//! the window has no valid pixel; the mask (one channel, broadcast) updates to "any valid".
//! `shaders/pconv.wgsl` holds the mask update and the rescaling.

use super::conv::{self, ConvSpec};
use super::elementwise::mul_mask;
use super::reduce::channel_sum;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::kernels::pconv::Params;
use crate::gpu::GpuContext;
use crate::gpu::{at, Groups};
use anyhow::{bail, Result};
use std::sync::Arc;

/// What the backward pass needs from the forward pass.
pub struct PconvCache {
    pub masked: Tensor,
    pub ratio: Tensor,
    /// The updated mask (N, 1, Ho, Wo): the next layer's mask.
    pub new_mask: Arc<Tensor>,
}

fn params(s: &ConvSpec, x: &Tensor, m: &Tensor) -> Result<Params> {
    if s.dims != 2 {
        bail!("partial convolution is 2-D");
    }
    let (n, _, [_, ih, iw]) = x.ncdhw()?;
    if m.shape != [n, 1, ih, iw] {
        bail!(
            "partial-conv mask should have shape {:?}, got {:?}",
            [n, 1, ih, iw],
            m.shape
        );
    }
    let [_, oh, ow] = s.out_dims([1, ih, iw])?;
    let u = |v: usize| v as u32;
    Ok(Params {
        n: u(n),
        c: u(s.out_ch),
        ih: u(ih),
        iw: u(iw),
        oh: u(oh),
        ow: u(ow),
        kh: u(s.kernel[1]),
        kw: u(s.kernel[2]),
        sh: u(s.stride[1]),
        sw: u(s.stride[2]),
        ph: u(s.pad[1]),
        pw: u(s.pad[2]),
        dh: u(s.dilation[1]),
        dw: u(s.dilation[2]),
        has_bias: 0,
        _p: 0,
    })
}

/// The grid of the per-channel passes: output positions along x (each invocation striding),
/// channel along y, batch item along z.
fn plane_grid(p: &Params) -> Groups {
    crate::gpu::plane_groups((p.oh * p.ow) as usize, p.c, p.n)
}

/// (output, cache with the new mask).
pub fn forward(
    ctx: &GpuContext,
    s: &ConvSpec,
    x: &Tensor,
    m: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
) -> Result<(Tensor, PconvCache)> {
    let mut p = params(s, x, m)?;
    let masked = mul_mask(ctx, x, m)?;
    let raw = conv::forward(ctx, s, &masked, w, None)?;
    let n = x.shape[0];
    let (oh, ow) = (p.oh as usize, p.ow as usize);
    let ratio = Tensor::empty(ctx, &[n, 1, oh, ow])?;
    let new_mask = Tensor::empty(ctx, &[n, 1, oh, ow])?;
    ctx.dispatch(
        kernels::pconv::MASK_UPDATE,
        &p,
        &[at(1, m), at(5, &ratio), at(6, &new_mask)],
        Groups::Grid([ow.div_ceil(64) as u32, oh as u32, n as u32]),
    )?;
    p.has_bias = b.is_some() as u32;
    let y = Tensor::empty(ctx, &raw.shape)?;
    ctx.dispatch(
        kernels::pconv::FINISH,
        &p,
        &[
            at(1, &raw),
            at(2, &ratio),
            at(3, &new_mask),
            at(4, b.unwrap_or(w)),
            at(5, &y),
        ],
        plane_grid(&p),
    )?;
    Ok((
        y,
        PconvCache {
            masked,
            ratio,
            new_mask: Arc::new(new_mask),
        },
    ))
}

/// dx (when `want_dx`), with dW and db accumulated. The mask gets no gradient.
pub fn backward(
    ctx: &GpuContext,
    s: &ConvSpec,
    x: &Tensor,
    m: &Tensor,
    cache: &PconvCache,
    w: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
    want_dx: bool,
) -> Result<Option<Tensor>> {
    let p = params(s, x, m)?;
    let draw = Tensor::empty(ctx, &dy.shape)?;
    ctx.dispatch(
        kernels::pconv::GRAD_RAW,
        &p,
        &[
            at(1, dy),
            at(2, &cache.ratio),
            at(3, &cache.new_mask),
            at(5, &draw),
        ],
        plane_grid(&p),
    )?;
    if let Some(db) = db {
        channel_sum(ctx, dy, Some(&cache.new_mask), db, 1.0, true)?;
    }
    conv::backward_weight(ctx, s, &cache.masked, &draw, dw, None, true)?;
    if !want_dx {
        return Ok(None);
    }
    let dx = Tensor::empty(ctx, &x.shape)?;
    conv::backward_data_masked(ctx, s, &draw, w, &dx, false, Some(m))?;
    Ok(Some(dx))
}

/// Partial convolution on the tape: (output, updated mask). The mask is a constant (no
/// gradient flows into it), as in Liu et al.
pub fn pconv(
    t: &Tape,
    s: &ConvSpec,
    x: &Var,
    m: &Var,
    w: &Var,
    b: Option<&Var>,
) -> Result<(Var, Var)> {
    let (y, cache) = forward(t.ctx(), s, x, m, w, b.map(|b| &**b))?;
    let new_mask = Var::shared(cache.new_mask.clone());
    let (s, xs, ms, ws) = (*s, x.arc(), m.arc(), w.arc());
    let want_dx = x.is_tracked();
    let has_bias = b.is_some();
    let mut inputs = vec![x, w];
    inputs.extend(b);
    let y = t.record(&inputs, y, move |ctx, dy| {
        let dw = Tensor::zeros(ctx, &ws.shape)?;
        let db = has_bias
            .then(|| Tensor::zeros(ctx, &[s.out_ch]))
            .transpose()?;
        let dx = backward(
            ctx,
            &s,
            &xs,
            &ms,
            &cache,
            &ws,
            dy,
            &dw,
            db.as_ref(),
            want_dx,
        )?;
        let mut g = vec![dx, Some(dw)];
        if has_bias {
            g.push(db);
        }
        Ok(g)
    });
    Ok((y, new_mask))
}
