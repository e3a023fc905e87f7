//! `cssc complete` (the method on an RGB-D input) and `cssc demo` (the embedded scene end to
//! end: render the input, complete, evaluate against ground truth).

use super::rgbd::{Frame, RgbdArgs};
use anyhow::{Context, Result};
use cssc::complete::planner::PlannerKind;
use cssc::complete::stages::{StageChoice, Stages};
use cssc::complete::{
    self, config::Config, report, report_page, GroundTruth, Input, SceneCase, StepRecord,
};
use cssc::eval::{self, Backend};
use cssc::formats::{ply, png};
use cssc::gpu::GpuContext;
use cssc::method::Spec;
use cssc::nets::Size;
use cssc::scene::analytic::{self, BoxScene};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct CompleteArgs {
    #[command(flatten)]
    input: RgbdArgs,
    /// Output folder (must not exist or be empty).
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    run: RunArgs,
    /// Ground truth for the rewards: DIR/gt.ply and DIR/views/cNN_{rgb,depth,label}.png for the
    /// 20 action views at the step resolution.
    #[arg(long)]
    gt_dir: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct RunArgs {
    /// The sizes (default: tiny on a CPU adapter, else paper).
    #[arg(long, value_enum)]
    config: Option<Size>,
    /// The view planner (default: a3c where its weights are in the weights folder, else
    /// greedy).
    #[arg(long, value_enum)]
    planner: Option<PlannerKind>,
    /// View budget (default: the config's).
    #[arg(long)]
    max_views: Option<usize>,
    /// Seed of the random planner.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The stages (default: learned where every weights file is present).
    #[arg(long, value_enum)]
    stages: Option<StageChoice>,
    /// Weights folder of the learned stages (default: the shipped weights/<config>).
    #[arg(long)]
    weights: Option<PathBuf>,
}

impl RunArgs {
    /// These options as `cssc complete` arguments (what `cssc batch` hands its workers).
    pub(super) fn to_args(&self) -> Vec<String> {
        let mut v = vec!["--seed".to_string(), self.seed.to_string()];
        let mut opt = |flag: &str, x: Option<String>| {
            if let Some(x) = x {
                v.extend([flag.to_string(), x]);
            }
        };
        opt("--planner", self.planner.map(|p| p.name().into()));
        opt("--config", self.config.map(|c| c.name().into()));
        opt("--max-views", self.max_views.map(|m| m.to_string()));
        opt("--stages", self.stages.map(|s| s.name().into()));
        opt(
            "--weights",
            self.weights.as_ref().map(|w| w.display().to_string()),
        );
        v
    }

    /// These options as the library's run description.
    pub(super) fn spec(&self) -> Spec {
        Spec {
            config: self.config,
            planner: self.planner,
            seed: self.seed,
            max_views: self.max_views,
            stages: self.stages,
            weights: self.weights.clone(),
        }
    }

    fn config(&self, ctx: &GpuContext) -> Config {
        self.spec().config(ctx)
    }
}

/// The stages of a run, before its first step.
fn print_stages(stages: &Stages) {
    eprintln!(
        "stages: {} | {} | {}",
        stages.segmenter.name(),
        stages.volume.name(),
        stages.inpainter.name()
    )
}

fn print_step(r: &StepRecord) {
    let rw = r
        .rewards
        .map_or(String::new(), |w| format!(", R_total {:.3}", w.total));
    let rec = r
        .recoverable_in_view
        .map_or(String::new(), |n| format!(" ({n} recoverable)"));
    eprintln!(
        "step {:>2}: view c{:02}, {} hole pixels{rec}, +{} points, Area {:.1}% of Area(P0){rw} ({:.0} ms)",
        r.step,
        r.view + 1,
        r.holes_in_view,
        r.points_added,
        100.0 * r.area_ratio,
        r.ms.splat + r.ms.project + r.ms.inpaint + r.ms.backproject + r.ms.merge + r.ms.area
    );
}

fn print_times(c: &complete::Completion) {
    eprintln!("time per stage (ms):");
    for (k, v) in &c.setup_ms {
        eprintln!("  {k:<18} {v:>9.1}");
    }
    let t = &c.totals;
    for (k, v) in [
        ("splat", t.splat),
        ("project", t.project),
        ("inpaint", t.inpaint),
        ("backproject", t.backproject),
        ("merge", t.merge),
        ("area (20 views)", t.area),
    ] {
        eprintln!("  {k:<18} {v:>9.1}");
    }
}

pub fn run(a: CompleteArgs) -> Result<()> {
    let ctx = GpuContext::shared()?;
    let cfg = a.run.config(ctx);
    let Frame {
        rgb,
        depth,
        label,
        camera,
        info,
    } = a.input.load()?;
    let gt = a
        .gt_dir
        .as_deref()
        .map(|d| GroundTruth::load(d, &cfg))
        .transpose()?;
    let staging = report::Staging::new(&a.out)?;
    let input = Input { rgb, depth, camera };
    let c = a.run.spec().run(
        ctx,
        &cfg,
        &input,
        label,
        gt.as_ref(),
        print_stages,
        print_step,
    )?;
    report::write(&staging.dir, &c, Some(info.to_json(&camera)))?;
    // the page: with ground truth, its cloud and the metrics of the input and the completion
    let evals = match &gt {
        Some(g) => {
            let observed = c.cloud.slice(0..c.input_points);
            let before = eval::evaluate(&observed, &g.cloud, None, Backend::fastest(ctx))?;
            let after = eval::evaluate(&c.cloud, &g.cloud, None, Backend::fastest(ctx))?;
            Some((before, after))
        }
        None => None,
    };
    let truth = match (&gt, &evals) {
        (Some(g), Some((before, after))) => Some(report_page::Truth {
            cloud: &g.cloud,
            input: before,
            completed: after,
        }),
        _ => None,
    };
    let name = a
        .out
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().to_string());
    report_page::write(
        &staging.dir.join("report.html"),
        &format!("cssc complete: {name}"),
        &c,
        &input.camera,
        truth,
    )?;
    let out = staging.finish()?;
    eprintln!("stopped: {}", c.stop_reason);
    print_times(&c);
    println!(
        "{} input points -> {} points in {}",
        c.input_points,
        c.cloud.len(),
        out.join("completed.ply").display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(short, long, default_value = "demo_out")]
    out: PathBuf,
    #[command(flatten)]
    run: RunArgs,
    /// Ground-truth surface samples before the frustum cut.
    #[arg(long, default_value_t = 400_000)]
    gt_points: usize,
}

pub fn demo(a: DemoArgs) -> Result<()> {
    let t0 = Instant::now();
    let ctx = GpuContext::shared()?;
    let cfg = a.run.config(ctx);
    let (scene, camera) = BoxScene::from_json(analytic::DEMO_ROOM, "scenes/demo_room.json")?;
    let staging = report::Staging::replacing_previous(&a.out)?;
    eprintln!(
        "adapter: {} | config {} | planner {} | scene scenes/demo_room.json",
        ctx.info.name,
        cfg.size,
        a.run.spec().planner_kind(&cfg)
    );
    let SceneCase {
        input,
        labels,
        p0,
        gt,
    } = SceneCase::new(ctx, &scene, camera, &cfg, a.gt_points, 7)?;
    let d = &staging.dir;
    png::write_rgb(&d.join("input_rgb.png"), &input.rgb)?;
    png::write_depth(&d.join("input_depth.png"), &input.depth)?;
    png::write_label_preview(&d.join("input_label_preview.png"), &labels)?;
    camera.save(&d.join("camera.json"))?;
    ply::write(&d.join("gt.ply"), &gt.cloud)?;
    ply::write(&d.join("input.ply"), &p0)?;
    let c = a.run.spec().run(
        ctx,
        &cfg,
        &input,
        Some(labels),
        Some(&gt),
        print_stages,
        print_step,
    )?;
    // The report's files and the two evaluations side by side (host work on both cores).
    let (written, evaluated) = rayon::join(
        || report::write(d, &c, None),
        || -> Result<_> {
            let before = eval::evaluate(&p0, &gt.cloud, None, Backend::fastest(ctx))
                .context("evaluating the input")?;
            let after = eval::evaluate(&c.cloud, &gt.cloud, None, Backend::fastest(ctx))
                .context("evaluating the completion")?;
            Ok((before, after))
        },
    );
    written?;
    let (before, after) = evaluated?;
    report_page::write(
        &d.join("report.html"),
        "cssc demo: scenes/demo_room.json",
        &c,
        &camera,
        Some(report_page::Truth {
            cloud: &gt.cloud,
            input: &before,
            completed: &after,
        }),
    )?;
    let table = format!(
        "input (back-projected, {} points):\n{}\ncompleted ({} points, {} views, {}):\n{}",
        before.pred_points,
        before.to_table(),
        after.pred_points,
        c.steps.len(),
        c.stop_reason,
        after.to_table()
    );
    cssc::atomic::write(&d.join("eval.md"), table.as_bytes())?;
    cssc::atomic::write(
        &d.join("eval.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({"input": before.to_json(), "completed": after.to_json()}),
        )?
        .as_bytes(),
    )?;
    let out = staging.finish()?;
    print_times(&c);
    println!("{table}");
    println!("{}", after.change_from(&before));
    println!(
        "results in {} ({:.1} s)",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
