//! Element-wise add, subtract and multiply with NumPy broadcasting (`shaders/broadcast.wgsl`),
//! the sum that takes a gradient back to a broadcast operand's shape, and their tape ops.
//!
//! Shapes align on the right; a dimension broadcasts where one operand has 1 (or lacks it).
//! Up to 8 dimensions.

use super::reduce::{channel_sum, sum};
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::gpu::kernels;
use crate::gpu::{at, groups, GpuContext};
use anyhow::{bail, Result};

const MAX_RANK: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
}

impl BinOp {
    fn code(self) -> u32 {
        match self {
            BinOp::Add => 0,
            BinOp::Sub => 1,
            BinOp::Mul => 2,
        }
    }

    pub fn f64(self, a: f64, b: f64) -> f64 {
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    count: u32,
    rank: u32,
    op: u32,
    inner: u32,
    dims: [u32; MAX_RANK],
    sa: [u32; MAX_RANK],
    sb: [u32; MAX_RANK],
}

/// The broadcast shape of `a` and `b`.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let r = a.len().max(b.len());
    if r > MAX_RANK {
        bail!("broadcasting supports {MAX_RANK} dimensions, got {a:?} and {b:?}");
    }
    let dim = |s: &[usize], k: usize| {
        if k + s.len() < r {
            1
        } else {
            s[k + s.len() - r]
        }
    };
    (0..r)
        .map(|k| match (dim(a, k), dim(b, k)) {
            (x, y) if x == y => Ok(x),
            (1, y) => Ok(y),
            (x, 1) => Ok(x),
            _ => bail!("shapes {a:?} and {b:?} do not broadcast"),
        })
        .collect()
}

/// Strides of an operand of `shape` over the dimensions of `out` (0 where it broadcasts).
pub fn strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let off = out.len() - shape.len();
    let mut st = vec![0; out.len()];
    let mut acc = 1;
    for k in (0..shape.len()).rev() {
        st[off + k] = if shape[k] == 1 { 0 } else { acc };
        acc *= shape[k];
    }
    st
}

fn pack(v: &[usize]) -> [u32; MAX_RANK] {
    let mut o = [0u32; MAX_RANK];
    for (k, x) in v.iter().enumerate() {
        o[k] = *x as u32;
    }
    o
}

/// The output dimensions and both operands' strides with dimensions of size 1 dropped and
/// neighbours merged where both operands step through them as one (same shapes: one
/// dimension). The kernel finds an element's operands by a division per dimension, which
/// lavapipe runs lane by lane, so fewer dimensions is most of its time.
pub fn collapse(out: &[usize], sa: &[usize], sb: &[usize]) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let (mut d, mut a, mut b): (Vec<usize>, Vec<usize>, Vec<usize>) = (vec![], vec![], vec![]);
    for k in (0..out.len()).filter(|&k| out[k] > 1) {
        if let Some(l) = d.len().checked_sub(1) {
            if a[l] == sa[k] * out[k] && b[l] == sb[k] * out[k] {
                d[l] *= out[k];
                a[l] = sa[k];
                b[l] = sb[k];
                continue;
            }
        }
        d.push(out[k]);
        a.push(sa[k]);
        b.push(sb[k]);
    }
    if d.is_empty() {
        (vec![1], vec![0], vec![0])
    } else {
        (d, a, b)
    }
}

/// `a op b` with broadcasting.
pub fn binary(ctx: &GpuContext, op: BinOp, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let out = broadcast_shape(&a.shape, &b.shape)?;
    let y = Tensor::empty(ctx, &out)?;
    let (dims, sa, sb) = collapse(&out, &strides(&a.shape, &out), &strides(&b.shape, &out));
    let p = Params {
        count: y.numel() as u32,
        rank: dims.len() as u32,
        op: op.code(),
        inner: 0,
        dims: pack(&dims),
        sa: pack(&sa),
        sb: pack(&sb),
    };
    ctx.dispatch(
        kernels::broadcast::BINARY,
        &p,
        &[at(1, a), at(2, b), at(3, &y)],
        super::elementwise::per_invocation(y.numel()),
    )?;
    Ok(y)
}

/// `g` summed down to `shape` (which broadcasts to `g`'s shape): the gradient of an operand
/// of that shape.
pub fn reduce_to(ctx: &GpuContext, g: &Tensor, shape: &[usize]) -> Result<Tensor> {
    if broadcast_shape(shape, &g.shape)? != g.shape {
        bail!("{shape:?} does not broadcast to {:?}", g.shape);
    }
    let n: usize = shape.iter().product();
    let out = Tensor::empty(ctx, shape)?;
    if n == g.numel() {
        ctx.copy(g.buffer(), 0, out.buffer(), 0, (n * 4) as u64);
        return Ok(out);
    }
    if n == 1 {
        sum(ctx, g, None, &out, 1.0, false)?;
        return Ok(out);
    }
    let st = strides(shape, &g.shape);
    let off = g.shape.len() - shape.len();
    // a channel of an (N, C, ...) tensor: the channel sums
    if g.shape.len() >= 2 && (0..g.shape.len()).all(|k| (st[k] != 0) == (k == 1 && g.shape[1] > 1))
    {
        channel_sum(ctx, g, None, &out, 1.0, false)?;
        return Ok(out);
    }
    let gs = strides(&g.shape, &g.shape);
    let (mut dims, mut sa, mut inner, mut sb) = (vec![], vec![], vec![], vec![]);
    for k in 0..g.shape.len() {
        let kept = k >= off && shape[k - off] == g.shape[k] && g.shape[k] > 1;
        if kept {
            dims.push(g.shape[k]);
            sa.push(gs[k]);
        } else if g.shape[k] > 1 {
            inner.push(g.shape[k]);
            sb.push(gs[k]);
        }
    }
    let rank = dims.len();
    dims.extend_from_slice(&inner);
    let p = Params {
        count: n as u32,
        rank: rank as u32,
        op: 0,
        inner: inner.len() as u32,
        dims: pack(&dims),
        sa: pack(&sa),
        sb: pack(&sb),
    };
    ctx.dispatch(
        kernels::broadcast::REDUCE_TO,
        &p,
        &[at(1, g), at(3, &out)],
        groups(n),
    )?;
    Ok(out)
}

fn op(t: &Tape, o: BinOp, a: &Var, b: &Var) -> Result<Var> {
    let y = binary(t.ctx(), o, a, b)?;
    let (av, bv) = (a.arc(), b.arc());
    let want = (a.is_tracked(), b.is_tracked());
    Ok(t.record(&[a, b], y, move |ctx, dy| {
        let ga = if !want.0 {
            None
        } else if o == BinOp::Mul {
            Some(reduce_to(
                ctx,
                &binary(ctx, BinOp::Mul, dy, &bv)?,
                &av.shape,
            )?)
        } else {
            Some(reduce_to(ctx, dy, &av.shape)?)
        };
        let gb = match (want.1, o) {
            (false, _) => None,
            (true, BinOp::Add) => Some(reduce_to(ctx, dy, &bv.shape)?),
            (true, BinOp::Sub) => {
                let g = reduce_to(ctx, dy, &bv.shape)?;
                super::elementwise::scale(ctx, &g, -1.0)?;
                Some(g)
            }
            (true, BinOp::Mul) => Some(reduce_to(
                ctx,
                &binary(ctx, BinOp::Mul, dy, &av)?,
                &bv.shape,
            )?),
        };
        Ok(vec![ga, gb])
    }))
}

/// `a + b` with broadcasting, on the tape.
pub fn add(t: &Tape, a: &Var, b: &Var) -> Result<Var> {
    op(t, BinOp::Add, a, b)
}

/// `a - b` with broadcasting, on the tape.
pub fn sub(t: &Tape, a: &Var, b: &Var) -> Result<Var> {
    op(t, BinOp::Sub, a, b)
}

/// `a * b` with broadcasting, on the tape.
pub fn mul(t: &Tape, a: &Var, b: &Var) -> Result<Var> {
    op(t, BinOp::Mul, a, b)
}
