//! `cssc bench`: shader-level microbenchmarks (see `cssc::bench`).

use anyhow::{bail, Result};
use cssc::gpu::GpuContext;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    json: bool,
    /// Only kernels whose name contains this text.
    #[arg(long, default_value = "")]
    filter: String,
    /// Timed runs per row (the median is reported).
    #[arg(long, default_value_t = 5)]
    runs: usize,
}

pub fn run(a: BenchArgs) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let ctx = GpuContext::shared()?;
    if !a.json {
        println!("adapter: {} ({:?})", ctx.info.name, ctx.info.backend);
        println!("| kernel | pass | ms | device ms | GFLOP/s | rel_err | work |");
        println!("|---|---|---|---|---|---|---|");
    }
    let mut count = 0;
    for suite in cssc::bench::SUITES {
        suite(ctx, &a.filter, a.runs, &mut |r| {
            count += 1;
            if a.json {
                println!("{}", r.to_json());
            } else {
                let gf = r.gflops.map_or("-".to_string(), |g| format!("{g:.2}"));
                let err = r.rel_err.map_or("-".to_string(), |e| format!("{e:.2e}"));
                let dev = r.device_ms.map_or("-".to_string(), |d| format!("{d:.2}"));
                println!(
                    "| {} | {} | {:.2} | {dev} | {gf} | {err} | {} |",
                    r.kernel, r.pass, r.ms, r.work
                );
            }
        })?;
    }
    if count == 0 {
        bail!("no benchmark matches --filter {:?}", a.filter);
    }
    Ok(())
}
