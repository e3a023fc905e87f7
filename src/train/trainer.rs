//! The training loop shared by every stage: batches from the background loader, one tape per
//! step, Adam per net, a progress bar (loss, steps/s and samples/s, ETA), validation every N steps, logs
//! (`train.csv`, `val.csv`, `log.json`) and loss curves (`curves.png`) in `OUT/train_<stage>/`,
//! checkpoints every N steps and on SIGINT / SIGTERM (Ctrl-C, `kill`, a Slurm preemption).
//!
//! How resume stays exact: a step's batch is a function of (seed, step) only, and a
//! checkpoint holds every parameter, batch-norm statistic and Adam moment (f32, bit for bit)
//! with the step count, so `--resume` continues exactly where the run stopped; the
//! `<net>.safetensors` beside `train_<stage>/` are the same weights without the optimiser
//! state, for inference.

use super::StageKind;
use crate::gpu::GpuContext;
use crate::nets::{NetId, Size};
use crate::nn::checkpoint;
use crate::nn::module::Module;
use crate::nn::optim::Adam;
use crate::nn::tape::{Tape, Var};
use crate::runloop;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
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
    /// Samples (crops, views or volumes) in one step's batch, for the samples/s figures.
    pub batch: usize,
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
    fn nets(&self) -> Vec<(NetId, &dyn Module)>;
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
    /// Samples per second of this run's steps (validation and checkpoints included); NaN when
    /// it ran none.
    pub samples_per_s: f64,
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
    let identity =
        |seed: u64, size: &str| [("--seed", seed.to_string()), ("--config", size.into())];
    let state = if o.resume {
        let s: State = serde_json::from_slice(
            &std::fs::read(&state_path)
                .with_context(|| format!("{}: nothing to resume", state_path.display()))?,
        )?;
        runloop::same_run(
            &state_path,
            &identity(s.seed, &s.size),
            &identity(o.seed, o.size.name()),
        )?;
        for (&(name, net), a) in nets.iter().zip(&mut adams) {
            checkpoint::load(
                ctx,
                &resume_path(&dir, name),
                net,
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
            samples_per_s: f64::NAN,
        });
    }
    for (_, n) in &nets {
        n.set_training(true);
    }
    let csv = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("train.csv"))?;
    let mut run = StageRun {
        ctx,
        stage,
        o,
        loader: super::data::Loader::spawn(state.step..o.steps, 3, stage.batches(o.seed)),
        started: Instant::now(),
        first_step: state.step,
        base_seconds: state.seconds,
        ema: state.train.last().map(|t| t.1),
        last: f64::NAN,
        dir,
        nets,
        adams,
        state,
        csv,
    };
    let interrupted = runloop::drive(
        &mut run,
        &runloop::Cadence {
            what: kind.name().into(),
            target: o.steps,
            ckpt_every: o.ckpt_every,
            progress: o.progress,
        },
    )?;
    let done = run.state.step - run.first_step;
    Ok(Summary {
        samples_per_s: if done == 0 {
            f64::NAN
        } else {
            (done as usize * o.batch) as f64 / run.started.elapsed().as_secs_f64()
        },
        state: run.state,
        interrupted,
        last_loss: run.last,
    })
}

/// A stage's run in progress: what [`runloop::drive`] steps.
struct StageRun<'a, S: Stage> {
    ctx: &'a GpuContext,
    stage: &'a S,
    o: &'a Options,
    dir: PathBuf,
    nets: Vec<(NetId, &'a dyn Module)>,
    adams: Vec<Adam>,
    state: State,
    loader: super::data::Loader<S::Batch>,
    csv: std::fs::File,
    started: Instant,
    first_step: u64,
    base_seconds: f64,
    /// The smoothed training loss.
    ema: Option<f64>,
    last: f64,
}

impl<S: Stage> runloop::Work for StageRun<'_, S> {
    fn position(&self) -> u64 {
        self.state.step
    }

    /// One optimiser step on the next batch; validation every `--val-every` steps.
    fn unit(&mut self, out: &runloop::Progress) -> Result<String> {
        let (ctx, o, kind) = (self.ctx, self.o, self.stage.kind());
        let state = &mut self.state;
        let batch = self.loader.next()?;
        let t = Tape::new(ctx);
        let (loss, parts) = self.stage.loss(&t, &batch)?;
        let grads = t.backward(&loss)?;
        for ((_, net), a) in self.nets.iter().zip(&mut self.adams) {
            a.step(ctx, &net.params(), &grads)?;
        }
        let last = loss.read(ctx)?[0] as f64;
        self.last = last;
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
                writeln!(self.csv, "step,loss,{},seconds", state.parts.join(","))?;
            }
        }
        state.step += 1;
        let elapsed = self.started.elapsed().as_secs_f64();
        state.seconds = self.base_seconds + elapsed;
        let e = self.ema.map_or(last, |e| 0.95 * e + 0.05 * last);
        self.ema = Some(e);
        let row: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
        writeln!(
            self.csv,
            "{},{last:.6},{},{:.2}",
            state.step,
            row.join(","),
            state.seconds
        )?;
        if state.step.is_multiple_of(10) || state.step == o.steps {
            state.train.push((state.step, e));
        }
        if state.step.is_multiple_of(o.val_every) || state.step == o.steps {
            for (_, n) in &self.nets {
                n.set_training(false);
            }
            let v = self.stage.validate(ctx)?;
            for (_, n) in &self.nets {
                n.set_training(true);
            }
            log_val(&self.dir, state, &v)?;
            out.println(format!(
                "step {}: val {}",
                state.step,
                v.iter()
                    .map(|(k, x)| format!("{k} {x:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            state.val.push((state.step, v));
        }
        let rate = (state.step - self.first_step) as f64 / elapsed.max(1e-9);
        Ok(format!(
            "loss {e:.4} | {rate:.2} steps/s, {:.2} samples/s",
            rate * o.batch as f64
        ))
    }

    fn checkpoint(&mut self) -> Result<()> {
        checkpoint_all(
            self.ctx,
            self.o,
            &self.dir,
            &self.nets,
            &self.adams,
            &self.state,
        )
    }
}

fn resume_path(dir: &Path, net: NetId) -> PathBuf {
    dir.join(format!("{net}.resume.safetensors"))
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
    nets: &[(NetId, &dyn Module)],
    adams: &[Adam],
    state: &State,
) -> Result<()> {
    let step = state.step.to_string();
    let seed = o.seed.to_string();
    for (&(name, net), a) in nets.iter().zip(adams) {
        let mut meta = o.size.meta(name).to_vec();
        meta.extend([
            ("stage", state.stage.as_str()),
            ("step", step.as_str()),
            ("seed", seed.as_str()),
        ]);
        checkpoint::save(ctx, &resume_path(dir, name), net, &meta, Some(a))?;
        checkpoint::save(ctx, &o.out.join(name.file_name()), net, &meta, None)?;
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
    crate::plot::curves::plot(&dir.join("curves.png"), &state.train, &state.val)
}
