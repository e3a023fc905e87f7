//! Float64 references of the losses ([`loss`](super::loss)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

/// Weighted cross-entropy (PyTorch's mean over weights) of logits (N, C, P): (loss, dL/dz).
pub fn cross_entropy(
    z: &[f64],
    labels: &[usize],
    weights: &[f64],
    ignore: usize,
    n: usize,
    c: usize,
    p: usize,
) -> (f64, Vec<f64>) {
    let mut total = 0.0;
    let mut wsum = 0.0;
    let mut grad = vec![0.0; z.len()];
    for b in 0..n {
        for q in 0..p {
            let t = labels[b * p + q];
            if t == ignore || t >= c {
                continue;
            }
            let zs: Vec<f64> = (0..c).map(|k| z[(b * c + k) * p + q]).collect();
            let mx = zs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let s: f64 = zs.iter().map(|v| (v - mx).exp()).sum();
            total += weights[t] * (s.ln() + mx - zs[t]);
            wsum += weights[t];
            for k in 0..c {
                grad[(b * c + k) * p + q] =
                    weights[t] * ((zs[k] - mx).exp() / s - (k == t) as u8 as f64);
            }
        }
    }
    if wsum > 0.0 {
        grad.iter_mut().for_each(|g| *g /= wsum);
        (total / wsum, grad)
    } else {
        (0.0, grad)
    }
}

/// Masked L1 with a mask of `mc` channels broadcast over `c`: (loss, dL/da).
pub fn l1_masked(
    a: &[f64],
    b: &[f64],
    m: &[f64],
    c: usize,
    p: usize,
    mc: usize,
) -> (f64, Vec<f64>) {
    let mask = |i: usize| m[((i / (p * c)) * mc + ((i / p) % c) % mc) * p + i % p];
    let msum: f64 = (0..a.len()).map(mask).sum();
    let loss: f64 = (0..a.len()).map(|i| (a[i] - b[i]).abs() * mask(i)).sum();
    if msum <= 0.0 {
        return (0.0, vec![0.0; a.len()]);
    }
    let grad = (0..a.len())
        .map(|i| (a[i] - b[i]).signum() * ((a[i] - b[i]) != 0.0) as u8 as f64 * mask(i) / msum)
        .collect();
    (loss / msum, grad)
}
