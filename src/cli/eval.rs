//! `cssc eval`: the seed's metrics for one prediction, or averaged over a folder of scenes.

use anyhow::{bail, Result};
use cssc::eval::{self, batch, Backend, Region};
use cssc::formats::ply;
use cssc::gpu::GpuContext;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Predicted point cloud (PLY).
    pred: Option<PathBuf>,
    /// Ground-truth point cloud (PLY).
    gt: Option<PathBuf>,
    /// Print one JSON object (SPEC.md) instead of tables.
    #[arg(long)]
    json: bool,
    /// Evaluate only inside x0,y0,z0,x1,y1,z1 (meters); its minimum corner is the IoU grid origin.
    #[arg(long)]
    region: Option<String>,
    /// Evaluate every sub-folder of DIR (each with --pred-name and --gt-name) and average.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["pred", "gt", "region"])]
    batch: Option<PathBuf>,
    /// File name of the prediction inside each scene folder (--batch).
    #[arg(long, default_value = "completed.ply")]
    pred_name: String,
    /// File name of the ground truth inside each scene folder (--batch).
    #[arg(long, default_value = "gt.ply")]
    gt_name: String,
    /// Nearest neighbours by the CPU kd-tree (the default on a CPU adapter such as lavapipe)
    #[arg(long, conflicts_with = "gpu")]
    cpu: bool,
    /// Nearest neighbours by the GPU grid (the default on a GPU)
    #[arg(long)]
    gpu: bool,
}

pub fn run(a: EvalArgs) -> Result<()> {
    let backend = if a.cpu {
        Backend::Cpu
    } else if a.gpu {
        Backend::Gpu(GpuContext::shared()?)
    } else {
        Backend::fastest(GpuContext::shared()?)
    };
    if let Some(dir) = &a.batch {
        let b = batch::evaluate_dir(dir, &a.pred_name, &a.gt_name, backend, |k, n, name| {
            eprintln!("[{k}/{n}] {name}");
        })?;
        if a.json {
            let mean: serde_json::Map<String, serde_json::Value> = b
                .mean_columns()
                .into_iter()
                .map(|(k, v)| (k, serde_json::json!(v)))
                .collect();
            println!(
                "{}",
                serde_json::json!({"scenes": b.scenes.len(), "skipped": b.skipped.len(), "mean": mean})
            );
        } else {
            println!("{}", b.to_markdown());
            println!(
                "\nwrote {} and {}",
                dir.join("eval.csv").display(),
                dir.join("eval.md").display()
            );
        }
        return Ok(());
    }
    let (Some(pred), Some(gt)) = (&a.pred, &a.gt) else {
        bail!("give PRED.ply and GT.ply, or --batch DIR");
    };
    let region = a.region.as_deref().map(Region::parse).transpose()?;
    let p = ply::read(pred)?;
    let g = ply::read(gt)?;
    let t = Instant::now();
    let m = eval::evaluate(&p, &g, region, backend)
        .map_err(|e| anyhow::anyhow!("{} vs {}: {e:#}", pred.display(), gt.display()))?;
    if a.json {
        println!("{}", m.to_json());
    } else {
        println!(
            "{}: {} points, {}: {} points ({:.2} s)\n",
            pred.display(),
            m.pred_points,
            gt.display(),
            m.gt_points,
            t.elapsed().as_secs_f64()
        );
        print!("{}", m.to_table());
    }
    Ok(())
}
