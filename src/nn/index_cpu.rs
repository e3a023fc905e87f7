//! Float64 references of [`index`](super::index) over (R, C) rows.

/// The first index of the largest value per row.
pub fn argmax(x: &[f64], cols: usize) -> Vec<usize> {
    x.chunks(cols)
        .map(|r| {
            r.iter()
                .enumerate()
                .fold(
                    (0, f64::NEG_INFINITY),
                    |b, (k, &v)| if v > b.1 { (k, v) } else { b },
                )
                .0
        })
        .collect()
}

/// `x[r, idx[r]]` per row.
pub fn gather(x: &[f64], cols: usize, idx: &[usize]) -> Vec<f64> {
    idx.iter()
        .enumerate()
        .map(|(r, &k)| x[r * cols + k])
        .collect()
}

/// The gradient of [`gather`]: `g[r]` at `(r, idx[r])`, zeros elsewhere.
pub fn scatter(g: &[f64], cols: usize, idx: &[usize]) -> Vec<f64> {
    let mut dx = vec![0.0; g.len() * cols];
    for (r, &k) in idx.iter().enumerate() {
        dx[r * cols + k] = g[r];
    }
    dx
}
