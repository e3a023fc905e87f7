//! Element-wise layers (ReLU, LeakyReLU, sigmoid, tanh) forward and backward, masks, and the
//! tensor arithmetic the layers and the optimiser need (`shaders/elementwise.wgsl`).

use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels::elementwise::Params;
use crate::gpu::kernels::{self, Kernel};
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Groups};
use anyhow::{bail, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    Relu,
    LeakyRelu(f32),
    Sigmoid,
    Tanh,
}

impl Activation {
    fn code(self) -> (u32, f32) {
        match self {
            Activation::Relu => (0, 0.0),
            Activation::LeakyRelu(a) => (1, a),
            Activation::Sigmoid => (2, 0.0),
            Activation::Tanh => (3, 0.0),
        }
    }

    /// Whether the backward pass reads the output (else the input).
    pub fn backward_from_output(self) -> bool {
        matches!(self, Activation::Sigmoid | Activation::Tanh)
    }

    /// f(x) in float64 (the reference).
    pub fn f64(self, x: f64) -> f64 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::LeakyRelu(a) => {
                if x > 0.0 {
                    x
                } else {
                    a as f64 * x
                }
            }
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Activation::Tanh => x.tanh(),
        }
    }
}

fn run(
    ctx: &GpuContext,
    entry: Kernel,
    p: Params,
    a: &Tensor,
    b: &Tensor,
    y: &Tensor,
) -> Result<()> {
    ctx.dispatch(
        entry,
        &p,
        &[at(1, a), at(2, b), at(3, y)],
        per_invocation(p.count as usize),
    )
}

/// Elements per invocation of the element-wise kernels (`EPI` in the shader).
pub const EPI: usize = 16;

/// Workgroups for `n` elements at [`EPI`] per invocation.
pub fn per_invocation(n: usize) -> Groups {
    groups(n.div_ceil(EPI))
}

fn same(a: &Tensor, b: &Tensor, what: &str) -> Result<()> {
    if a.shape != b.shape {
        bail!("{what}: shapes {:?} and {:?} differ", a.shape, b.shape);
    }
    Ok(())
}

fn act_params(f: Activation, x: &Tensor) -> Params {
    let (op, alpha) = f.code();
    Params {
        count: x.numel() as u32,
        op,
        alpha,
        ..Default::default()
    }
}

/// `f(x)`.
pub fn act_forward(ctx: &GpuContext, f: Activation, x: &Tensor) -> Result<Tensor> {
    let y = Tensor::empty(ctx, &x.shape)?;
    let p = act_params(f, x);
    run(ctx, kernels::elementwise::ACT_FORWARD, p, x, x, &y)?;
    Ok(y)
}

/// `dy * f'(x)`, given the layer's input `x` and output `y`.
pub fn act_backward(
    ctx: &GpuContext,
    f: Activation,
    x: &Tensor,
    y: &Tensor,
    dy: &Tensor,
) -> Result<Tensor> {
    same(x, dy, "activation backward")?;
    let dx = Tensor::empty(ctx, &x.shape)?;
    let p = act_params(f, x);
    let s = if f.backward_from_output() { y } else { x };
    run(ctx, kernels::elementwise::ACT_BACKWARD, p, s, dy, &dx)?;
    Ok(dx)
}

/// `x * m`, with a mask of 1 or C channels broadcast over the channels of `x`.
pub fn mul_mask(ctx: &GpuContext, x: &Tensor, m: &Tensor) -> Result<Tensor> {
    let p = mask_params(x, m, 0.0)?;
    let y = Tensor::empty(ctx, &x.shape)?;
    run_masked(ctx, 0, p, x, m, &y)?;
    Ok(y)
}

/// One of the mask passes (`masked` in the shader, `op` 0 multiply, 1 fill, 2 keep).
fn run_masked(
    ctx: &GpuContext,
    op: u32,
    p: Params,
    x: &Tensor,
    m: &Tensor,
    y: &Tensor,
) -> Result<()> {
    if p.channels > 65535 || p.batch > 65535 {
        bail!("mask pass over {:?} exceeds one dispatch", x.shape);
    }
    let p = Params { op, ..p };
    // vec4 passes where the planes allow (a quarter of the loads and stores, each about twice
    // a scalar one on llvmpipe)
    let (kernel, per) = if p.plane.is_multiple_of(4) {
        (kernels::elementwise::MASKED4, p.plane as usize / 4)
    } else {
        (kernels::elementwise::MASKED, p.plane as usize)
    };
    ctx.dispatch(
        kernel,
        &p,
        &[at(1, x), at(2, m), at(3, y)],
        crate::gpu::plane_groups(per, p.channels, p.batch),
    )
}

/// `max(a, b)` elementwise (masks: either valid).
pub fn maximum(ctx: &GpuContext, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    same(a, b, "maximum")?;
    let y = Tensor::empty(ctx, &a.shape)?;
    let p = Params {
        count: a.numel() as u32,
        ..Default::default()
    };
    run(ctx, kernels::elementwise::MAXIMUM, p, a, b, &y)?;
    Ok(y)
}

/// `y += alpha * x`.
pub fn axpy(ctx: &GpuContext, alpha: f32, x: &Tensor, y: &Tensor) -> Result<()> {
    if x.numel() != y.numel() {
        bail!("axpy: {:?} and {:?} differ in size", x.shape, y.shape);
    }
    let p = Params {
        count: x.numel() as u32,
        alpha,
        ..Default::default()
    };
    run(ctx, kernels::elementwise::AXPY, p, x, x, y)
}

/// `y *= alpha`.
pub fn scale(ctx: &GpuContext, y: &Tensor, alpha: f32) -> Result<()> {
    let p = Params {
        count: y.numel() as u32,
        alpha,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::elementwise::SCALE,
        &p,
        &[at(3, y)],
        per_invocation(y.numel()),
    )
}

/// `y = value` everywhere.
pub fn fill(ctx: &GpuContext, y: &Tensor, value: f32) -> Result<()> {
    let p = Params {
        count: y.numel() as u32,
        alpha: value,
        ..Default::default()
    };
    ctx.dispatch(
        kernels::elementwise::FILL,
        &p,
        &[at(3, y)],
        per_invocation(y.numel()),
    )
}

/// `y = alpha * s[0]` everywhere, for a one-element `s` (a loss's gradient spread out).
pub fn fill_scaled(ctx: &GpuContext, y: &Tensor, s: &Tensor, alpha: f32) -> Result<()> {
    let p = Params {
        count: y.numel() as u32,
        alpha,
        ..Default::default()
    };
    run(ctx, kernels::elementwise::FILL_SCALED, p, s, s, y)
}

/// Mask parameters of `x` against a mask of 1 or C channels (N, 1 | C, ...).
fn mask_params(x: &Tensor, m: &Tensor, value: f32) -> Result<Params> {
    let lead = |t: &Tensor| -> Result<(usize, usize, usize)> {
        match t.shape.len() {
            2 => Ok((t.shape[0], t.shape[1], 1)),
            _ => t.ncdhw().map(|(n, c, e)| (n, c, e.iter().product())),
        }
    };
    let ((n, c, e), (mn, mc, me)) = (lead(x)?, lead(m)?);
    if mn != n || me != e || (mc != 1 && mc != c) {
        bail!(
            "mask of shape {:?} does not fit a tensor of shape {:?}",
            m.shape,
            x.shape
        );
    }
    Ok(Params {
        count: x.numel() as u32,
        alpha: value,
        plane: e as u32,
        channels: c as u32,
        mask_channels: mc as u32,
        batch: n as u32,
        ..Default::default()
    })
}

/// `x` with `value` where the mask is non-zero (e.g. used views' logits at -1e9), on the tape;
/// no gradient reaches the filled entries.
pub fn masked_fill(t: &Tape, x: &Var, mask: &Tensor, value: f32) -> Result<Var> {
    let ctx = t.ctx();
    let p = mask_params(x, mask, value)?;
    let y = Tensor::empty(ctx, &x.shape)?;
    run_masked(ctx, 1, p, x, mask, &y)?;
    let m = mask.duplicate(ctx)?;
    Ok(t.record(&[x], y, move |ctx, dy| {
        let dx = Tensor::empty(ctx, &dy.shape)?;
        run_masked(ctx, 2, p, dy, &m, &dx)?;
        Ok(vec![Some(dx)])
    }))
}

/// `f(x)` on the tape.
pub fn activation(t: &Tape, f: Activation, x: &Var) -> Result<Var> {
    let y = std::sync::Arc::new(act_forward(t.ctx(), f, x)?);
    let (xs, ys) = (x.arc(), y.clone());
    Ok(t.record(&[x], y.view(&y.shape)?, move |ctx, dy| {
        Ok(vec![Some(act_backward(ctx, f, &xs, &ys, dy)?)])
    }))
}

/// `alpha * x` on the tape.
pub fn scaled(t: &Tape, x: &Var, alpha: f32) -> Result<Var> {
    let ctx = t.ctx();
    let y = x.duplicate(ctx)?;
    scale(ctx, &y, alpha)?;
    Ok(t.record(&[x], y, move |ctx, dy| {
        let dx = dy.duplicate(ctx)?;
        scale(ctx, &dx, alpha)?;
        Ok(vec![Some(dx)])
    }))
}

/// `x * m` with a constant mask of 1 or C channels, on the tape.
pub fn masked(t: &Tape, x: &Var, m: &Tensor) -> Result<Var> {
    let y = mul_mask(t.ctx(), x, m)?;
    let m = m.duplicate(t.ctx())?;
    Ok(t.record(&[x], y, move |ctx, dy| {
        Ok(vec![Some(mul_mask(ctx, dy, &m)?)])
    }))
}
