//! Float64 reference of the fully connected layer ([`linear`](super::linear)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

pub fn forward(x: &[f64], w: &[f64], b: Option<&[f64]>, n: usize, i: usize, o: usize) -> Vec<f64> {
    (0..n * o)
        .map(|e| {
            (0..i)
                .map(|k| x[(e / o) * i + k] * w[(e % o) * i + k])
                .sum::<f64>()
                + b.map_or(0.0, |b| b[e % o])
        })
        .collect()
}

/// (dx, dW, db).
pub fn backward(
    x: &[f64],
    w: &[f64],
    dy: &[f64],
    n: usize,
    i: usize,
    o: usize,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let dx = (0..n * i)
        .map(|e| (0..o).map(|k| dy[(e / i) * o + k] * w[k * i + e % i]).sum())
        .collect();
    let dw = (0..o * i)
        .map(|e| (0..n).map(|b| dy[b * o + e / i] * x[b * i + e % i]).sum())
        .collect();
    let db = (0..o)
        .map(|k| (0..n).map(|b| dy[b * o + k]).sum())
        .collect();
    (dx, dw, db)
}
