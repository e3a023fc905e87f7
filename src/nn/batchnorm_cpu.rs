//! Float64 reference of batch normalisation in training mode ([`batchnorm`](super::batchnorm)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

/// Batch norm in training mode: (y, mean, invstd) with the biased variance.
pub fn forward(
    x: &[f64],
    n: usize,
    c: usize,
    p: usize,
    gamma: &[f64],
    beta: &[f64],
    eps: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let m = (n * p) as f64;
    let at = |b: usize, ch: usize, q: usize| (b * c + ch) * p + q;
    let mut mean = vec![0.0; c];
    let mut inv = vec![0.0; c];
    for ch in 0..c {
        let vals: Vec<f64> = (0..n)
            .flat_map(|b| (0..p).map(move |q| (b, q)))
            .map(|(b, q)| x[at(b, ch, q)])
            .collect();
        let mu = vals.iter().sum::<f64>() / m;
        let var = vals.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / m;
        mean[ch] = mu;
        inv[ch] = 1.0 / (var + eps).sqrt();
    }
    let y = (0..x.len())
        .map(|i| {
            let ch = (i / p) % c;
            gamma[ch] * (x[i] - mean[ch]) * inv[ch] + beta[ch]
        })
        .collect();
    (y, mean, inv)
}

/// Batch norm backward in training mode: (dx, dgamma, dbeta).
pub fn backward(
    x: &[f64],
    dy: &[f64],
    n: usize,
    c: usize,
    p: usize,
    gamma: &[f64],
    eps: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (_, mean, inv) = forward(x, n, c, p, gamma, &vec![0.0; c], eps);
    let m = (n * p) as f64;
    let mut sdy = vec![0.0; c];
    let mut sdyx = vec![0.0; c];
    for i in 0..x.len() {
        let ch = (i / p) % c;
        sdy[ch] += dy[i];
        sdyx[ch] += dy[i] * (x[i] - mean[ch]) * inv[ch];
    }
    let dx = (0..x.len())
        .map(|i| {
            let ch = (i / p) % c;
            let xh = (x[i] - mean[ch]) * inv[ch];
            gamma[ch] * inv[ch] * (dy[i] - sdy[ch] / m - xh * sdyx[ch] / m)
        })
        .collect();
    (dx, sdyx, sdy)
}
