//! Deterministic parameter initialisation from the crate's seeded generator ([`crate::rng`]):
//! PyTorch's default schemes (Kaiming-uniform weights with a = sqrt(5), uniform bias in +-1/sqrt(fan_in)).

use crate::rng::Rng;

/// Kaiming-uniform weights for a layer with `fan_in` inputs per output (PyTorch's default
/// for convolution and linear layers: bound = 1 / sqrt(fan_in)).
pub fn kaiming_uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
    rng.fill(n, -bound, bound)
}

/// Bias in +-1/sqrt(fan_in) (PyTorch's default).
pub fn bias_uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    kaiming_uniform(rng, n, fan_in)
}
