//! Measuring kernels: one benchmark row (SPEC.md's `cssc bench --json` object), the median of
//! timed runs after a warm-up that also compiles the pipelines, the device time of one more
//! run (timestamp queries around each dispatch), and the relative L2 error against a CPU
//! reference. Kernel families below `gpu`'s users (`nn`, `nets`, the pipeline's kernels) build
//! their rows with these; `cssc bench`'s list of suites is made at the top
//! ([`crate::bench`]).

use anyhow::Result;
use serde_json::json;
use std::time::Instant;

/// One benchmark row (SPEC.md's `cssc bench --json` object).
#[derive(Clone, Debug)]
pub struct Row {
    pub kernel: String,
    pub pass: String,
    pub ms: f64,
    /// Device time of the row's kernels in one run (timestamp queries), where measured: the
    /// host time `ms` less recording, submission, transfers and waits.
    pub device_ms: Option<f64>,
    /// Floating-point rate where the kernel is arithmetic.
    pub gflops: Option<f64>,
    /// Relative L2 error against the CPU reference on the same inputs; `None` for whole
    /// networks (every op of them has its own reference, checked by the tests).
    pub rel_err: Option<f64>,
    /// What one run processes, for people (e.g. "300000 points").
    pub work: String,
}

impl Row {
    /// A row of a kernel that is not arithmetic (no GFLOP/s), checked against its reference.
    pub fn checked(kernel: &str, pass: &str, t: Timing, rel_err: f64, work: String) -> Row {
        Row {
            kernel: kernel.into(),
            pass: pass.into(),
            ms: t.ms,
            device_ms: t.device_ms,
            gflops: None,
            rel_err: Some(rel_err),
            work,
        }
    }

    pub fn to_json(&self) -> serde_json::Value {
        json!({"kernel": self.kernel, "pass": self.pass, "ms": self.ms, "device_ms": self.device_ms, "gflops": self.gflops, "rel_err": self.rel_err, "work": self.work})
    }
}

/// Relative L2 error of `a` against the reference `b`.
pub fn rel_l2(a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (x, y) in a.zip(b) {
        num += (x - y) * (x - y);
        den += y * y;
    }
    if den == 0.0 {
        num.sqrt()
    } else {
        (num / den).sqrt()
    }
}

pub fn median_ms<T>(runs: usize, mut f: impl FnMut() -> Result<T>) -> Result<f64> {
    f()?; // warm-up (pipeline compilation)
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let s = Instant::now();
        std::hint::black_box(f()?);
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[runs / 2])
}

/// Host and device time of one benchmark case.
#[derive(Clone, Copy, Debug)]
pub struct Timing {
    /// Median host milliseconds ([`median_ms`]).
    pub ms: f64,
    /// Device milliseconds of the kernels of one more run, each dispatch timed alone by
    /// timestamp queries ([`super::launch::device_ms_of`]); `None` without them.
    pub device_ms: Option<f64>,
}

/// [`median_ms`] of `f`, then its kernels' device time in one more run.
pub fn timing<T>(runs: usize, mut f: impl FnMut() -> Result<T>) -> Result<Timing> {
    let ms = median_ms(runs, &mut f)?;
    let device_ms = super::launch::device_ms_of(|| f().map(drop))?;
    Ok(Timing { ms, device_ms })
}

/// A module's rows: `(ctx, filter, runs, emit)` gives every row whose kernel name contains
/// `filter` to `emit` as it finishes.
pub type Suite = fn(&super::GpuContext, &str, usize, &mut dyn FnMut(Row)) -> Result<()>;
