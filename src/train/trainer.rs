//! The training loop shared by every stage: batches from the background loader, one tape per
//! step, Adam per net, a progress bar (loss, steps/s, ETA), validation every N steps, logs
//! (`train.csv`, `val.csv`, `log.json`) and loss curves (`curves.png`) in `OUT/train_<stage>/`,
//! checkpoints every N steps and on SIGINT / SIGTERM (Ctrl-C, `kill`, a Slurm preemption).
//!
//! How resume stays exact: a step's batch is a function of (seed, step) only, and a
//! checkpoint holds every parameter, batch-norm statistic and Adam moment (f32, bit for bit)
//! with the step count, so `--resume` continues exactly where the run stopped; the
//! `<net>.safetensors` beside `train_<stage>/` are the same weights without the optimiser
//! state, for inference.

use super::curves;
use super::StageKind;
use crate::gpu::GpuContext;
use crate::nets::Size;
use crate::nn::checkpoint;
use crate::nn::module::Module;
use crate::nn::optim::Adam;
use crate::nn::tape::{Tape, Var};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Options of one training run.
#[derive(Clone, Debug)]
pub struct Options {
    pub data: PathBuf,
    pub out: PathBuf,
    pub size: Size,
    /// Total steps (a resumed run continues to this count).
    pub steps: u64,
    pub resume: bool,
    pub seed: u64,
    pub lr: f32,
    pub val_every: u64,
    pub ckpt_every: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// The command line, for the manifest.
    pub command: String,
}

/// One stage's part of the loop.
pub trait Stage {
    type Batch: Send + 'static;
    fn kind(&self) -> StageKind;
    /// The nets this stage trains, by weights file name.
    fn nets(&self) -> Vec<(&'static str, &dyn Module)>;
    /// What the loader thread runs: the batch of a step.
    fn batches(&self, seed: u64) -> Box<dyn Fn(u64) -> Result<Self::Batch> + Send>;
    /// The loss of a batch on the tape and its named parts.
    fn loss(&self, t: &Tape, b: &Self::Batch) -> Result<(Var, Vec<(&'static str, Var)>)>;
    /// Validation figures by name (nets in eval mode).
    fn validate(&self, ctx: &GpuContext) -> Result<Vec<(String, f64)>>;
}

/// What a run leaves in `state.json`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct State {
    pub stage: String,
    pub size: String,
    pub seed: u64,
    pub step: u64,
    pub seconds: f64,
    /// (step, smoothed train loss)
    pub train: Vec<(u64, f64)>,
    /// (step, figures)
    pub val: Vec<(u64, Vec<(String, f64)>)>,
    pub parts: Vec<String>,
}

/// What a finished (or interrupted) run reports.
pub struct Summary {
    pub state: State,
    pub interrupted: bool,
    pub last_loss: f64,
}

/// Set by SIGINT / SIGTERM (one handler for the process; every training loop polls it).
pub(crate) fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let f = Arc::new(AtomicBool::new(false));
        let g = f.clone();
        // a second handler cannot be installed (tests run several trainings): then Ctrl-C
        // keeps its default meaning
        let _ = ctrlc::set_handler(move || g.store(true, Ordering::SeqCst));
        f
    })
    .clone()
}

fn adam(lr: f32) -> Adam {
    Adam {
        lr,
        max_norm: 5.0,
        ..Default::default()
    }
}

/// Run `stage` as `o` says.
pub fn train<S: Stage>(ctx: &GpuContext, stage: &S, o: &Options) -> Result<Summary> {
    let kind = stage.kind();
    let dir = o.out.join(format!("train_{}", kind.name()));
    crate::atomic::ensure_dir(&dir)?;
    let nets = stage.nets();
    let mut adams: Vec<Adam> = nets.iter().map(|_| adam(o.lr)).collect();
    let state_path = dir.join("state.json");
    let mut state = if o.resume {
        let s: State = serde_json::from_slice(
            &std::fs::read(&state_path)
                .with_context(|| format!("{}: nothing to resume", state_path.display()))?,
        )?;
        if s.seed != o.seed || s.size != o.size.name() {
            bail!(
                "{}: that run used seed {} at size {}; resume it with the same --seed and --config",
                state_path.display(),
                s.seed,
                s.size
            );
        }
        for ((name, net), a) in nets.iter().zip(&mut adams) {
            checkpoint::load(
                ctx,
                &resume_path(&dir, name),
                *net,
                &o.size.meta(name),
                Some(a),
            )?;
        }
        s
    } else {
        for f in ["train.csv", "val.csv"] {
            let _ = std::fs::remove_file(dir.join(f));
        }
        State {
            stage: kind.name().into(),
            size: o.size.name().into(),
            seed: o.seed,
            ..Default::default()
        }
    };
    if state.step >= o.steps {
        eprintln!(
            "{}: already at step {} of {}",
            kind.name(),
            state.step,
            o.steps
        );
        return Ok(Summary {
            last_loss: state.train.last().map_or(f64::NAN, |t| t.1),
            state,
            interrupted: false,
        });
    }
    for (_, n) in &nets {
        n.set_training(true);
    }
    let loader = super::data::Loader::spawn(state.step..o.steps, 3, stage.batches(o.seed));
    let stop = interrupt_flag();
    let bar = progress_bar(o, state.step, kind);
    let mut csv = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("train.csv"))?;
    let started = Instant::now();
    let base_seconds = state.seconds;
    let mut ema = state.train.last().map(|t| t.1);
    let mut last = f64::NAN;
    let mut interrupted = false;
    while state.step < o.steps {
        let batch = loader.next()?;
        let t = Tape::new(ctx);
        let (loss, parts) = stage.loss(&t, &batch)?;
        let grads = t.backward(&loss)?;
        for ((_, net), a) in nets.iter().zip(&mut adams) {
            a.step(ctx, &net.params(), &grads)?;
        }
        last = loss.read(ctx)?[0] as f64;
        if !last.is_finite() {
            bail!(
                "{}: the loss became {last} at step {}",
                kind.name(),
                state.step
            );
        }
        let values: Vec<f64> = parts
            .iter()
            .map(|(_, v)| Ok(v.read(ctx)?[0] as f64))
            .collect::<Result<_>>()?;
        if state.parts.is_empty() {
            state.parts = parts.iter().map(|p| p.0.to_string()).collect();
            if state.step == 0 {
                writeln!(csv, "step,loss,{},seconds", state.parts.join(","))?;
            }
        }
        state.step += 1;
        state.seconds = base_seconds + started.elapsed().as_secs_f64();
        let e = ema.map_or(last, |e| 0.95 * e + 0.05 * last);
        ema = Some(e);
        let row: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
        writeln!(
            csv,
            "{},{last:.6},{},{:.2}",
            state.step,
            row.join(","),
            state.seconds
        )?;
        if state.step % 10 == 0 || state.step == o.steps {
            state.train.push((state.step, e));
        }
        if let Some(b) = &bar {
            b.set_position(state.step);
            b.set_message(format!("loss {e:.4}"));
        }
        interrupted = stop.swap(false, Ordering::SeqCst);
        let end = state.step == o.steps;
        if state.step % o.val_every == 0 || end {
            for (_, n) in &nets {
                n.set_training(false);
            }
            let v = stage.validate(ctx)?;
            for (_, n) in &nets {
                n.set_training(true);
            }
            log_val(&dir, &state, &v)?;
            if let Some(b) = &bar {
                b.println(format!(
                    "step {}: val {}",
                    state.step,
                    v.iter()
                        .map(|(k, x)| format!("{k} {x:.4}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            state.val.push((state.step, v));
        }
        if state.step % o.ckpt_every == 0 || end || interrupted {
            checkpoint_all(ctx, o, &dir, &nets, &adams, &state)?;
        }
        if interrupted {
            break;
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok(Summary {
        state,
        interrupted,
        last_loss: last,
    })
}

fn resume_path(dir: &Path, net: &str) -> PathBuf {
    dir.join(format!("{net}.resume.safetensors"))
}

fn progress_bar(o: &Options, at: u64, kind: StageKind) -> Option<indicatif::ProgressBar> {
    if !o.progress {
        return None;
    }
    let b = indicatif::ProgressBar::new(o.steps);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} {per_sec} ETA {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    b.set_prefix(kind.name());
    b.set_position(at);
    b.reset_eta();
    Some(b)
}

fn log_val(dir: &Path, state: &State, v: &[(String, f64)]) -> Result<()> {
    let path = dir.join("val.csv");
    let new = !path.is_file();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    if new {
        let names: Vec<&str> = v.iter().map(|x| x.0.as_str()).collect();
        writeln!(f, "step,{}", names.join(","))?;
    }
    let vals: Vec<String> = v.iter().map(|x| format!("{:.6}", x.1)).collect();
    writeln!(f, "{},{}", state.step, vals.join(","))?;
    Ok(())
}

fn checkpoint_all(
    ctx: &GpuContext,
    o: &Options,
    dir: &Path,
    nets: &[(&'static str, &dyn Module)],
    adams: &[Adam],
    state: &State,
) -> Result<()> {
    let step = state.step.to_string();
    let seed = o.seed.to_string();
    for ((name, net), a) in nets.iter().zip(adams) {
        let mut meta = o.size.meta(name).to_vec();
        meta.extend([
            ("stage", state.stage.as_str()),
            ("step", step.as_str()),
            ("seed", seed.as_str()),
        ]);
        checkpoint::save(ctx, &resume_path(dir, name), *net, &meta, Some(a))?;
        checkpoint::save(
            ctx,
            &o.out.join(format!("{name}.safetensors")),
            *net,
            &meta,
            None,
        )?;
    }
    crate::atomic::write(
        &dir.join("state.json"),
        serde_json::to_string_pretty(state)?.as_bytes(),
    )?;
    let log = serde_json::json!({
        "stage": state.stage, "size": state.size, "seed": o.seed, "steps": state.step,
        "target_steps": o.steps, "seconds": state.seconds, "lr": o.lr,
        "data": o.data.display().to_string(), "command": o.command,
        "train_loss": state.train.last().map(|t| t.1),
        "val": state.val.last().map(|v| v.1.iter().map(|(k, x)| (k.clone(), *x)).collect::<std::collections::BTreeMap<_, _>>()),
        "history": {"train": state.train, "val": state.val},
    });
    crate::atomic::write(
        &dir.join("log.json"),
        serde_json::to_string_pretty(&log)?.as_bytes(),
    )?;
    curves::plot(&dir.join("curves.png"), state)
}
