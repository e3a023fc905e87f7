//! `cssc batch`: `cssc complete` over a manifest's scenes (one shard of them), `--jobs` worker
//! processes side by side, resumable, failures recorded per scene (see [`cssc::batch`]).
//!
//! Every scene runs as a child `cssc complete` of this same binary: a scene that fails, aborts in
//! a driver or loses its device takes only itself down, and each child opens its own device (with
//! `--jobs J` on a multi-GPU allocation worker `w` gets the `w`-th GPU of `CUDA_VISIBLE_DEVICES`).

use super::complete::RunArgs;
use anyhow::{bail, Context, Result};
use cssc::atomic;
use cssc::batch::{self, Entry, Manifest, SceneState, Shard, Status};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

#[derive(clap::Args)]
pub struct BatchArgs {
    /// JSON-lines manifest, one scene a line: {"id","rgb","depth","camera"} + optional "label",
    /// "gt" (a folder holding gt.ply); relative paths are relative to the manifest's folder.
    #[arg(long)]
    manifest: PathBuf,
    /// Output folder: OUT/<id>/ per scene (a finished scene is never redone).
    #[arg(short, long)]
    out: PathBuf,
    /// This run's shard I/N, 0-based (default: SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT in
    /// a Slurm array task, else every scene).
    #[arg(long, conflicts_with = "shards")]
    shard: Option<String>,
    /// The number of shards N, the index taken from SLURM_ARRAY_TASK_ID (a resubmitted single
    /// task then stays in its shard).
    #[arg(long)]
    shards: Option<usize>,
    /// Scenes completed side by side, each in its own process.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Depth units per meter of every depth image.
    #[arg(long, default_value_t = 1000.0)]
    depth_scale: f32,
    /// Leave out the manifest's label images (the segmentation net labels every input).
    #[arg(long)]
    no_labels: bool,
    /// Hand each scene's "gt" folder to `cssc complete --gt-dir` (R_total per step in
    /// report.json; the folder needs views/cNN_*.png at the step resolution).
    #[arg(long)]
    rewards: bool,
    /// Stop a scene that runs longer than this many seconds and record it as failed.
    #[arg(long, value_name = "SECONDS")]
    scene_timeout: Option<f64>,
    /// Run nothing: merge every scene's state and the shard summaries into OUT/summary.json.
    #[arg(long)]
    status: bool,
    #[command(flatten)]
    run: RunArgs,
}

/// What became of one scene.
enum Outcome {
    Done(f64),
    Failed(String),
}

pub fn run(a: BatchArgs) -> Result<()> {
    let manifest = Manifest::load(&a.manifest)?;
    if a.status {
        return status(&manifest, &a.out);
    }
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env(|k| std::env::var(k).ok(), a.shards)?.unwrap_or(Shard::ALL),
    };
    if !(1..=256).contains(&a.jobs) {
        bail!("--jobs must be in 1..=256");
    }
    if a.scene_timeout.is_some_and(|t| t.is_nan() || t <= 0.0) {
        bail!("--scene-timeout must be a positive number of seconds");
    }
    atomic::ensure_dir(&a.out)?;
    let t0 = Instant::now();
    let mine = manifest.shard(shard);
    let (todo, skipped): (Vec<&Entry>, Vec<&Entry>) = mine
        .iter()
        .partition(|e| batch::state(&a.out, &e.id) != SceneState::Done);
    eprintln!(
        "shard {shard}: {} of {} scenes, {} already complete, {} to run with {} job(s)",
        mine.len(),
        manifest.scenes.len(),
        skipped.len(),
        todo.len(),
        a.jobs
    );
    let exe = std::env::current_exe().context("cannot find the cssc executable")?;
    let gpus: Vec<String> = std::env::var("CUDA_VISIBLE_DEVICES")
        .map(|v| {
            cssc::gpu::cuda_entries(&v)
                .into_iter()
                .map(String::from)
                .collect()
        })
        .unwrap_or_default();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(String, Outcome)>> = Mutex::new(Vec::new());
    let bar = cssc::runloop::bar(todo.len() as u64, &format!("shard {shard}"), true);
    let say = |line: String| match &bar {
        Some(b) => b.suspend(|| eprintln!("{line}")),
        None => eprintln!("{line}"),
    };
    std::thread::scope(|s| {
        for w in 0..a.jobs.min(todo.len()) {
            let gpu = (a.jobs > 1 && gpus.len() > 1).then(|| gpus[w % gpus.len()].clone());
            let (next, results, todo, exe, a, bar, say) =
                (&next, &results, &todo, &exe, &a, &bar, &say);
            s.spawn(move || loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(e) = todo.get(k) else { break };
                let outcome = run_scene(exe, a, shard, e, gpu.as_deref());
                let line = match &outcome {
                    Outcome::Done(sec) => format!("{}: done ({sec:.1} s)", e.id),
                    Outcome::Failed(why) => format!("{}: FAILED: {why}", e.id),
                };
                let mut r = results.lock().expect("no worker panics");
                r.push((e.id.clone(), outcome));
                say(format!("[{}/{}] {line}", r.len(), todo.len()));
                if let Some(b) = bar {
                    b.inc(1);
                }
            });
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let results = results.into_inner().expect("no worker panics");
    let wall = t0.elapsed().as_secs_f64();
    let done: Vec<&String> = results
        .iter()
        .filter(|(_, o)| matches!(o, Outcome::Done(_)))
        .map(|(id, _)| id)
        .collect();
    let failed: Vec<(&String, &String)> = results
        .iter()
        .filter_map(|(id, o)| match o {
            Outcome::Failed(why) => Some((id, why)),
            _ => None,
        })
        .collect();
    let per_minute = if wall > 0.0 {
        60.0 * done.len() as f64 / wall
    } else {
        0.0
    };
    let summary = json!({
        "shard": shard.to_string(),
        "manifest": a.manifest.display().to_string(),
        "scenes": mine.len(),
        "done": done,
        "failed": failed.iter().map(|(id, why)| json!({"id": id, "error": why})).collect::<Vec<_>>(),
        "skipped": skipped.iter().map(|e| &e.id).collect::<Vec<_>>(),
        "jobs": a.jobs,
        "seconds": wall,
        "scenes_per_minute": per_minute,
        "host": hostname(),
        "slurm_job": slurm_job(),
        "finished_unix": unix_now(),
    });
    atomic::write(
        &a.out.join(shard.summary_name()),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    println!(
        "shard {shard}: {} done, {} failed, {} skipped (already complete) in {wall:.1} s ({per_minute:.2} scenes/min, {} job(s)); summary in {}",
        done.len(),
        failed.len(),
        skipped.len(),
        a.jobs,
        a.out.join(shard.summary_name()).display()
    );
    if let Some((id, why)) = failed.first() {
        bail!(
            "{} of {} scenes failed (first: {id}: {why}); causes in {}/<id>/error.txt, a rerun retries them",
            failed.len(),
            todo.len(),
            a.out.display()
        );
    }
    Ok(())
}

/// `--status`: every manifest scene's state, merged into OUT/summary.json.
fn status(manifest: &Manifest, out: &Path) -> Result<()> {
    if !out.is_dir() {
        bail!("{}: no such output folder", out.display());
    }
    let s = Status::scan(manifest, out);
    let v = s.to_json(manifest, out);
    atomic::write(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&v)?.as_bytes(),
    )?;
    println!(
        "{} scenes: {} done, {} failed, {} not run ({:.1} scene-seconds); {} shard summaries merged into {}",
        manifest.scenes.len(),
        s.done.len(),
        s.failed.len(),
        s.todo.len(),
        s.seconds,
        batch::summaries(out).len(),
        out.join("summary.json").display()
    );
    for (id, why) in &s.failed {
        println!("failed {id}: {why}");
    }
    Ok(())
}

/// Complete one scene in a child process and move its results into place.
fn run_scene(exe: &Path, a: &BatchArgs, shard: Shard, e: &Entry, gpu: Option<&str>) -> Outcome {
    let work = batch::work_dir(&a.out, &e.id);
    let t = Instant::now();
    let attempt = || -> Result<std::result::Result<(), String>> {
        let _ = std::fs::remove_dir_all(&work);
        atomic::ensure_dir(&work)?;
        let gt_ply = match &e.gt {
            Some(g) => {
                let p = g.join("gt.ply");
                if !p.is_file() {
                    return Ok(Err(format!(
                        "{}: no gt.ply in the \"gt\" folder",
                        g.display()
                    )));
                }
                Some(std::path::absolute(&p)?)
            }
            None => None,
        };
        let result = work.join("result");
        let mut args: Vec<String> = vec!["complete".into()];
        let mut path = |flag: &str, p: &Path| {
            args.push(flag.into());
            args.push(p.display().to_string());
        };
        path("--rgb", &e.rgb);
        path("--depth", &e.depth);
        path("--camera", &e.camera);
        path("-o", &result);
        if let (Some(l), false) = (&e.label, a.no_labels) {
            path("--label", l);
        }
        if let (Some(g), true) = (&e.gt, a.rewards) {
            path("--gt-dir", g);
        }
        args.extend(["--depth-scale".into(), a.depth_scale.to_string()]);
        args.extend(a.run.to_args());
        let log_path = work.join("log.txt");
        let log = std::fs::File::create(&log_path)
            .with_context(|| format!("{}: cannot create", log_path.display()))?;
        let mut cmd = Command::new(exe);
        cmd.args(&args)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log);
        if let Some(g) = gpu {
            cmd.env("CUDA_VISIBLE_DEVICES", g);
        }
        let mut child = cmd.spawn().context("cannot start cssc complete")?;
        let status = loop {
            if let Some(st) = child.try_wait()? {
                break st;
            }
            if a.scene_timeout
                .is_some_and(|limit| t.elapsed().as_secs_f64() > limit)
            {
                let _ = child.kill();
                let _ = child.wait();
                let limit = a.scene_timeout.unwrap_or_default();
                let text = std::fs::read_to_string(&log_path).unwrap_or_default();
                let cause = format!("stopped after the --scene-timeout of {limit} s");
                batch::record_failure(&a.out, &e.id, &cause, &text)?;
                return Ok(Err(cause));
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        if !status.success() {
            let cause = text
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(|l| l.trim_start_matches("error: ").to_string())
                .unwrap_or_else(|| format!("cssc complete exited with {status}"));
            batch::record_failure(&a.out, &e.id, &cause, &text)?;
            return Ok(Err(cause));
        }
        std::fs::rename(&log_path, result.join("log.txt"))?;
        let record = json!({
            "id": e.id,
            "manifest_line": e.line,
            "shard": shard.to_string(),
            "seconds": t.elapsed().as_secs_f64(),
            "gt": gt_ply.map(|p| p.display().to_string()),
            "command": std::iter::once("cssc".to_string()).chain(args.iter().cloned()).collect::<Vec<_>>(),
            "host": hostname(),
            "slurm_job": slurm_job(),
            "finished_unix": unix_now(),
        });
        atomic::write(
            &result.join("batch.json"),
            serde_json::to_string_pretty(&record)?.as_bytes(),
        )?;
        batch::publish(&a.out, &e.id, &result)?;
        Ok(Ok(()))
    };
    let outcome = match attempt() {
        Ok(Ok(())) => Outcome::Done(t.elapsed().as_secs_f64()),
        Ok(Err(why)) => Outcome::Failed(why),
        Err(err) => {
            let why = format!("{err:#}").replace('\n', " ");
            let _ = batch::record_failure(&a.out, &e.id, &why, "");
            Outcome::Failed(why)
        }
    };
    let _ = std::fs::remove_dir_all(&work);
    outcome
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_default()
}

/// `JOBID_TASK` of a Slurm array task (or the job id), if any.
fn slurm_job() -> Option<String> {
    let v = |k: &str| std::env::var(k).ok();
    match (v("SLURM_ARRAY_JOB_ID"), v("SLURM_ARRAY_TASK_ID")) {
        (Some(j), Some(t)) => Some(format!("{j}_{t}")),
        _ => v("SLURM_JOB_ID"),
    }
}

fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
