//! Float64 references of the activations ([`elementwise`](super::elementwise)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

use super::elementwise::Activation;

pub fn act_forward(f: Activation, x: &[f64]) -> Vec<f64> {
    x.iter().map(|&v| f.f64(v)).collect()
}

pub fn act_backward(f: Activation, x: &[f64], dy: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(dy)
        .map(|(&v, &g)| {
            g * match f {
                Activation::Relu => (v > 0.0) as u8 as f64,
                Activation::LeakyRelu(a) => {
                    if v > 0.0 {
                        1.0
                    } else {
                        a as f64
                    }
                }
                Activation::Sigmoid => {
                    let s = f.f64(v);
                    s * (1.0 - s)
                }
                Activation::Tanh => 1.0 - v.tanh().powi(2),
            }
        })
        .collect()
}
