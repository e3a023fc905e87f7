//! Float64 references of [`broadcast`](super::broadcast): binary ops with broadcasting and the
//! sum back to an operand's shape, as direct index arithmetic.

use super::broadcast::{broadcast_shape, strides, BinOp};

/// The element of an operand with strides `st` that output position `i` (row-major over
/// `out`) reads.
pub fn offset(i: usize, out: &[usize], st: &[usize]) -> usize {
    let (mut rest, mut o) = (i, 0);
    for k in (0..out.len()).rev() {
        o += (rest % out[k]) * st[k];
        rest /= out[k];
    }
    o
}

/// (`a op b`, its shape).
pub fn binary(
    op: BinOp,
    a: &[f64],
    ash: &[usize],
    b: &[f64],
    bsh: &[usize],
) -> (Vec<f64>, Vec<usize>) {
    let out = broadcast_shape(ash, bsh).expect("shapes broadcast");
    let (sa, sb) = (strides(ash, &out), strides(bsh, &out));
    let n: usize = out.iter().product();
    let y = (0..n)
        .map(|i| op.f64(a[offset(i, &out, &sa)], b[offset(i, &out, &sb)]))
        .collect();
    (y, out)
}

/// `g` (of shape `gsh`) summed to `shape`.
pub fn reduce_to(g: &[f64], gsh: &[usize], shape: &[usize]) -> Vec<f64> {
    let st = strides(shape, gsh);
    let mut out = vec![0.0; shape.iter().product()];
    for (i, v) in g.iter().enumerate() {
        out[offset(i, gsh, &st)] += v;
    }
    out
}
