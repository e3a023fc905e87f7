//! `cssc info`: the adapter, its features and limits.

use cssc::gpu::GpuContext;

#[derive(clap::Args)]
pub struct InfoArgs {
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
    let ctx = GpuContext::shared()?;
    if a.json {
        println!("{}", ctx.describe_json());
    } else {
        print!("{}", ctx.describe());
    }
    Ok(())
}
