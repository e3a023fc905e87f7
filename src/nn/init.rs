//! Deterministic parameter initialisation: a seeded generator (SplitMix64) and PyTorch's default
//! schemes (Kaiming-uniform weights with a = sqrt(5), uniform bias in +-1/sqrt(fan_in)).

/// SplitMix64: the same stream for the same seed on every machine.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = (self.uniform() as f64).max(1e-12);
        let u2 = self.uniform() as f64;
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    /// `n` values uniform in [lo, hi).
    pub fn fill(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.range(lo, hi)).collect()
    }
}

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
