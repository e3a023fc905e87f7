//! Work counters for the benchmarks: floating-point operations of the arithmetic kernels
//! (convolutions, products, linear layers) as they are recorded, process-wide.

use std::sync::atomic::{AtomicU64, Ordering};

static FLOPS: AtomicU64 = AtomicU64::new(0);

/// Count `flops` operations of a kernel just recorded.
pub fn count(flops: f64) {
    FLOPS.fetch_add(flops as u64, Ordering::Relaxed);
}

/// Operations counted since the last call.
pub fn take() -> f64 {
    FLOPS.swap(0, Ordering::Relaxed) as f64
}
