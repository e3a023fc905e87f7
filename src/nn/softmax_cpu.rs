//! Float64 references of [`softmax`](super::softmax) along one axis, forward and backward.

fn rows(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    let inner: usize = shape[axis + 1..].iter().product();
    let outer: usize = shape[..axis].iter().product();
    (outer, shape[axis], inner)
}

/// Softmax (or log-softmax) of `x` (shape `shape`) along `axis`.
pub fn forward(x: &[f64], shape: &[usize], axis: usize, log: bool) -> Vec<f64> {
    let (outer, n, inner) = rows(shape, axis);
    let mut y = vec![0.0; x.len()];
    for o in 0..outer {
        for i in 0..inner {
            let at = |k: usize| (o * n + k) * inner + i;
            let m = (0..n).map(|k| x[at(k)]).fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = (0..n).map(|k| (x[at(k)] - m).exp()).sum();
            for k in 0..n {
                y[at(k)] = if log {
                    x[at(k)] - m - z.ln()
                } else {
                    (x[at(k)] - m).exp() / z
                };
            }
        }
    }
    y
}

/// dx for output `y` and its gradient `dy`.
pub fn backward(y: &[f64], dy: &[f64], shape: &[usize], axis: usize, log: bool) -> Vec<f64> {
    let (outer, n, inner) = rows(shape, axis);
    let mut dx = vec![0.0; y.len()];
    for o in 0..outer {
        for i in 0..inner {
            let at = |k: usize| (o * n + k) * inner + i;
            if log {
                let g: f64 = (0..n).map(|k| dy[at(k)]).sum();
                for k in 0..n {
                    dx[at(k)] = dy[at(k)] - y[at(k)].exp() * g;
                }
            } else {
                let d: f64 = (0..n).map(|k| dy[at(k)] * y[at(k)]).sum();
                for k in 0..n {
                    dx[at(k)] = y[at(k)] * (dy[at(k)] - d);
                }
            }
        }
    }
    dx
}
