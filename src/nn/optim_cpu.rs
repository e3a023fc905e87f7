//! Float64 reference of one Adam / AdamW step ([`optim`](super::optim)).
//! Written as direct loops from the definitions, for the tests to compare the GPU kernels with
//! and to check each backward pass against finite differences. Shapes follow the GPU side.

use super::optim::Adam;

/// One Adam / AdamW step on (param, m, v) in place.
pub fn adam_step(
    a: &Adam,
    t: u32,
    clip: f64,
    p: &mut [f64],
    g: &[f64],
    m: &mut [f64],
    v: &mut [f64],
) {
    let (b1, b2) = (a.beta1 as f64, a.beta2 as f64);
    let (lr, wd) = (a.lr as f64, a.weight_decay as f64);
    for i in 0..p.len() {
        let mut gi = g[i] * clip;
        if a.decoupled {
            p[i] *= 1.0 - lr * wd;
        } else {
            gi += wd * p[i];
        }
        m[i] = b1 * m[i] + (1.0 - b1) * gi;
        v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
        let mh = m[i] / (1.0 - b1.powi(t as i32));
        let vh = v[i] / (1.0 - b2.powi(t as i32));
        p[i] -= lr * mh / (vh.sqrt() + a.eps as f64);
    }
}
