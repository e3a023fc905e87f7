//! A3C (Mnih et al. 2016, as in the seed): `n` local workers, each a thread with its own
//! device, its own copy of the actor-critic and its own episodes, and a global net on the host
//! that they update with their gradients.
//!
//! How it works: a worker syncs its copy to the global parameters it was sent, plays up to
//! `t_max` steps of its episode (views sampled from the masked policy), and computes the
//! gradient of the seed's loss on them: n-step returns `R_t = r_t + 0.9 R_{t+1}` bootstrapped
//! from the state value, policy loss `-log pi(a_t|s_t) (R_t - V(s_t))`, value loss
//! `(R_t - V(s_t))^2` and an entropy bonus. The workers play in parallel; their gradients are
//! applied to the global net one after the other, each worker then continuing from the global
//! parameters as they were right after its own update. So every gradient is applied `n - 1`
//! updates after the parameters it was computed on, as in asynchronous A3C at a steady state,
//! but in a fixed order: a run is deterministic for its seed, and a checkpoint between two
//! rounds (global net, Adam moments, each worker's parameters, generator and episode so far,
//! which the worker replays) resumes bit for bit.

use super::env::{Environment, Episode, Obs};
use super::global::{Global, HostParams};
use super::log::{AgentState, Finished, Summary};
use super::planner::{self, forward};
use crate::complete::reward::DELTA;
use crate::formats::tensors::{self, Stored};
use crate::nets::planner_net::{PlannerConfig, PlannerNet};
use crate::nn::loss::{self, Pointwise};
use crate::nn::module::Module;
use crate::nn::tape::{Tape, Var};
use crate::nn::{broadcast, concat, elementwise, reduce, softmax, Tensor};
use crate::rng::Rng;
use crate::runloop;
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::time::Instant;

/// A3C's settings.
#[derive(Clone, Debug)]
pub struct Options {
    pub workers: usize,
    pub t_max: usize,
    pub lr: f32,
    pub entropy: f32,
    pub value_coef: f32,
    pub max_norm: f32,
    /// Stop after the round in which this many episodes have finished (all workers).
    pub episodes: u64,
    pub seed: u64,
    /// Checkpoint every this many finished episodes (and at the end, and on Ctrl-C).
    pub ckpt_every: u64,
    pub resume: bool,
    /// `OUT/train_agent_<variant>/`.
    pub dir: PathBuf,
    pub variant: String,
    pub size: String,
    pub progress: bool,
    /// The policy to start from (a fresh run only; `None`: the workers' seeded draw).
    pub init: Option<HostParams>,
}

impl Options {
    pub fn new(dir: PathBuf, variant: &str, size: &str, episodes: u64, seed: u64) -> Self {
        Options {
            workers: 3,
            t_max: 5,
            lr: 5e-4,
            entropy: 0.01,
            value_coef: 0.5,
            max_norm: 40.0,
            episodes,
            seed,
            ckpt_every: 30,
            resume: false,
            dir,
            variant: variant.into(),
            size: size.into(),
            progress: false,
            init: None,
        }
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::json!({"workers": self.workers, "t_max": self.t_max, "lr": self.lr,
            "entropy": self.entropy, "value_coef": self.value_coef, "max_norm": self.max_norm,
            "discount": DELTA, "target_episodes": self.episodes, "ckpt_every_episodes": self.ckpt_every})
    }
}

/// A worker's episode in progress: the scene draw and the views taken so far.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct EpisodeSoFar {
    pub pick: u64,
    pub actions: Vec<usize>,
    pub ret: f64,
}

/// What a worker carries from one round to the next.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct WorkerState {
    pub rng: u64,
    pub episode: Option<EpisodeSoFar>,
}

enum Cmd {
    Segment(Arc<HostParams>),
    Quit,
}

struct Segment {
    grads: Vec<Vec<f32>>,
    steps: usize,
    env_seconds: f64,
    finished: Option<Finished>,
    state: WorkerState,
    /// policy loss, value loss, entropy
    parts: [f64; 3],
}

enum Msg {
    Ready(usize, HostParams),
    Done(usize, Box<Segment>),
    Failed(usize, String),
}

/// Train an actor-critic with `o.workers` workers, worker `w` on `make_env(w)`; `save` gets
/// the global parameters at every checkpoint (the weights file).
pub fn train<E, F>(
    make_env: F,
    net_cfg: &PlannerConfig,
    o: &Options,
    mut save: impl FnMut(&HostParams, &AgentState) -> Result<()>,
) -> Result<Summary>
where
    E: Environment,
    F: Fn(usize) -> Result<E> + Sync,
{
    if o.workers == 0 || o.t_max == 0 {
        bail!("A3C needs at least one worker and one step per update");
    }
    crate::atomic::ensure_dir(&o.dir)?;
    let resumed = if o.resume {
        Some(load_checkpoint(o)?)
    } else {
        let _ = std::fs::remove_file(o.dir.join("episodes.csv"));
        None
    };
    let n = o.workers;
    let (mtx, mrx) = channel::<Msg>();
    std::thread::scope(|s| {
        let mut txs: Vec<Sender<Cmd>> = Vec::new();
        for w in 0..n {
            let (tx, rx) = channel::<Cmd>();
            txs.push(tx);
            let mtx = mtx.clone();
            let make_env = &make_env;
            let start = match &resumed {
                Some(r) => r.workers[w].clone(),
                None => WorkerState {
                    rng: Rng::new(o.seed ^ (0x5A3C_0000 + w as u64)).state(),
                    episode: None,
                },
            };
            s.spawn(move || {
                let r = make_env(w).and_then(|env| worker(w, env, net_cfg, o, start, rx, &mtx));
                if let Err(e) = r {
                    let _ = mtx.send(Msg::Failed(w, format!("{e:#}")));
                }
            });
        }
        drop(mtx);
        let r = lead(o, resumed, &txs, &mrx, &mut save);
        for tx in &txs {
            let _ = tx.send(Cmd::Quit);
        }
        r
    })
}

/// The global side: rounds of segments, updates in worker order, checkpoints.
fn lead(
    o: &Options,
    resumed: Option<Checkpoint>,
    txs: &[Sender<Cmd>],
    mrx: &Receiver<Msg>,
    save: &mut dyn FnMut(&HostParams, &AgentState) -> Result<()>,
) -> Result<Summary> {
    let n = txs.len();
    let mut init = None;
    for _ in 0..n {
        if let Msg::Ready(w, p) = recv(mrx)? {
            if w == 0 {
                init = Some(p);
            }
        }
    }
    let init = init.expect("worker 0 reported its parameters");
    let (global, snaps, mut workers, state) = match resumed {
        Some(c) => {
            let (g, snaps) = c.restore(&init, o)?;
            (g, snaps, c.workers, c.state)
        }
        None => {
            let start = match &o.init {
                Some(p) if p.names == init.names && p.shapes == init.shapes => p.clone(),
                Some(_) => bail!("the --init policy's parameters do not fit the planner net"),
                None => init,
            };
            let g = Global::new(start, o.lr, o.max_norm);
            let first = Arc::new(g.params.clone());
            let snaps = (0..n).map(|_| first.clone()).collect();
            let state = AgentState {
                algo: "a3c".into(),
                variant: o.variant.clone(),
                size: o.size.clone(),
                seed: o.seed,
                ..Default::default()
            };
            (g, snaps, Vec::new(), state)
        }
    };
    workers.resize(
        n,
        WorkerState {
            rng: 0,
            episode: None,
        },
    );
    let mut lead = Lead {
        o,
        txs,
        mrx,
        save,
        global,
        snaps,
        workers,
        started: Instant::now(),
        base: state.seconds,
        state,
        parts: [0.0; 3],
    };
    let interrupted = runloop::drive(
        &mut lead,
        &runloop::Cadence {
            what: "a3c".into(),
            target: o.episodes,
            ckpt_every: o.ckpt_every,
            progress: o.progress,
        },
    )?;
    Ok(Summary {
        params: lead.global.params,
        state: lead.state,
        interrupted,
    })
}

/// The global side between rounds: what [`runloop::drive`] steps, a round at a time.
struct Lead<'a> {
    o: &'a Options,
    txs: &'a [Sender<Cmd>],
    mrx: &'a Receiver<Msg>,
    save: &'a mut dyn FnMut(&HostParams, &AgentState) -> Result<()>,
    global: Global,
    /// The parameters each worker continues from.
    snaps: Vec<Arc<HostParams>>,
    workers: Vec<WorkerState>,
    state: AgentState,
    started: Instant,
    base: f64,
    /// The last segment's loss parts.
    parts: [f64; 3],
}

fn recv(mrx: &Receiver<Msg>) -> Result<Msg> {
    match mrx.recv() {
        Ok(Msg::Failed(w, e)) => Err(anyhow!("A3C worker {w}: {e}")),
        Ok(m) => Ok(m),
        Err(_) => Err(anyhow!("the A3C workers stopped")),
    }
}

impl runloop::Work for Lead<'_> {
    fn position(&self) -> u64 {
        self.state.episodes
    }

    /// One round: a segment from every worker, their gradients applied in worker order.
    fn unit(&mut self, _: &runloop::Progress) -> Result<String> {
        let n = self.txs.len();
        for (tx, p) in self.txs.iter().zip(&self.snaps) {
            tx.send(Cmd::Segment(p.clone()))
                .map_err(|_| anyhow!("an A3C worker stopped"))?;
        }
        let mut segs: Vec<Option<Box<Segment>>> = (0..n).map(|_| None).collect();
        for _ in 0..n {
            if let Msg::Done(w, seg) = recv(self.mrx)? {
                segs[w] = Some(seg);
            }
        }
        let state = &mut self.state;
        for (w, seg) in segs.into_iter().enumerate() {
            let seg = seg.expect("every worker answered");
            self.global.apply(&seg.grads)?;
            self.snaps[w] = Arc::new(self.global.params.clone());
            state.updates += 1;
            state.env_steps += seg.steps as u64;
            state.env_seconds += seg.env_seconds;
            state.seconds = self.base + self.started.elapsed().as_secs_f64();
            if let Some(f) = &seg.finished {
                state.record(&self.o.dir, f)?;
                self.parts = seg.parts;
            }
            self.workers[w] = seg.state;
        }
        Ok(super::bar_message(state, self.parts))
    }

    fn checkpoint(&mut self) -> Result<()> {
        write_checkpoint(
            self.o,
            &self.global,
            &self.snaps,
            &self.workers,
            &self.state,
        )?;
        (self.save)(&self.global.params, &self.state)
    }
}

/// One worker: episodes in segments of `t_max` steps, a gradient per segment.
fn worker<E: Environment>(
    w: usize,
    mut env: E,
    cfg: &PlannerConfig,
    o: &Options,
    start: WorkerState,
    rx: Receiver<Cmd>,
    tx: &Sender<Msg>,
) -> Result<()> {
    let net = PlannerNet::new(env.ctx(), cfg.clone(), false, o.seed)?;
    net.set_training(true);
    tx.send(Msg::Ready(w, HostParams::read(env.ctx(), &net)?))
        .map_err(|_| anyhow!("the A3C leader stopped"))?;
    let mut rng = Rng::from_state(start.rng);
    let mut carried = start.episode;
    loop {
        let so_far = match carried.take() {
            Some(e) => e,
            None => EpisodeSoFar {
                pick: rng.next_u64(),
                actions: vec![],
                ret: 0.0,
            },
        };
        let EpisodeSoFar {
            pick,
            mut actions,
            mut ret,
        } = so_far;
        let mut ep = env.begin(pick)?;
        for &a in &actions {
            ep.step(a).context("replaying the checkpoint's episode")?;
        }
        // the current state; after a segment it is the next segment's first
        let mut obs = ep.obs()?;
        loop {
            let params = match rx.recv() {
                Ok(Cmd::Segment(p)) => p,
                Ok(Cmd::Quit) | Err(_) => return Ok(()),
            };
            let ctx = ep.ctx();
            params.write(ctx, &net)?;
            let mut states: Vec<Obs> = Vec::new();
            let (mut acts, mut rewards) = (Vec::new(), Vec::new());
            let mut reason = None;
            let mut env_seconds = 0.0;
            for _ in 0..o.t_max {
                let (sc, _) = planner::scores(ctx, &net, &obs)?;
                let a = planner::sample(&planner::policy(&sc, &obs.used), rng.uniform_f64());
                let t = Instant::now();
                let out = ep.step(a)?;
                env_seconds += t.elapsed().as_secs_f64();
                states.push(obs.clone());
                acts.push(a);
                rewards.push(out.reward);
                actions.push(a);
                ret += out.reward;
                if let Some(stop) = out.stop {
                    reason = Some(stop);
                    break;
                }
                let t = Instant::now();
                obs = ep.obs()?;
                env_seconds += t.elapsed().as_secs_f64();
            }
            let bootstrap = match reason {
                Some(_) => 0.0,
                None => planner::scores(ctx, &net, &obs)?.1.unwrap_or(0.0) as f64,
            };
            let (grads, parts) = gradients(ctx, &net, o, &states, &acts, &rewards, bootstrap)?;
            let done = reason.is_some();
            let seg = Segment {
                grads,
                steps: acts.len(),
                env_seconds,
                finished: reason.map(|r| Finished {
                    worker: w,
                    scene: ep.scene(),
                    views: actions.len(),
                    ret,
                    reason: r,
                }),
                state: WorkerState {
                    rng: rng.state(),
                    episode: (!done).then(|| EpisodeSoFar {
                        pick,
                        actions: actions.clone(),
                        ret,
                    }),
                },
                parts,
            };
            tx.send(Msg::Done(w, Box::new(seg)))
                .map_err(|_| anyhow!("the A3C leader stopped"))?;
            if done {
                break;
            }
        }
    }
}

/// The seed's A3C loss on one segment and its gradient per parameter (the net's order).
pub fn gradients(
    ctx: &crate::gpu::GpuContext,
    net: &PlannerNet,
    o: &Options,
    states: &[Obs],
    acts: &[usize],
    rewards: &[f64],
    bootstrap: f64,
) -> Result<(Vec<Vec<f32>>, [f64; 3])> {
    let n = states.len();
    let views = states[0].used.len();
    let t = Tape::new(ctx);
    let refs: Vec<&Obs> = states.iter().collect();
    let out = forward(&t, net, &refs)?;
    let value = out
        .value
        .as_ref()
        .expect("the actor-critic has a value head");
    let v = value.read(ctx)?;
    let mut rets = vec![0f64; n];
    let mut r = bootstrap;
    for k in (0..n).rev() {
        r = rewards[k] + DELTA * r;
        rets[k] = r;
    }
    // policy loss: sum_k -(R_k - V_k) log pi(a_k | s_k) / n, the advantage held constant
    let mut wgt = vec![0f32; n * views];
    for k in 0..n {
        wgt[k * views + acts[k]] = (-(rets[k] - v[k] as f64) / n as f64) as f32;
    }
    let lp = softmax::log_softmax(&t, &out.scores, 1)?;
    let wt = Var::constant(Tensor::from_slice(ctx, &[n, views], &wgt)?);
    let pl = reduce::sum_scaled(&t, &broadcast::mul(&t, &lp, &wt)?, 1.0)?;
    let target: Vec<f32> = rets.iter().map(|&x| x as f32).collect();
    // the pointwise losses take image-shaped tensors
    let vl = loss::pointwise(
        &t,
        Pointwise::Mse,
        &concat::reshape(&t, value, &[n, 1, 1, 1])?,
        &Tensor::from_slice(ctx, &[n, 1, 1, 1], &target)?,
        &Tensor::full(ctx, &[n, 1, 1, 1], 1.0)?,
    )?;
    let ent = loss::entropy(&t, &out.scores, 1)?;
    let total = broadcast::add(
        &t,
        &broadcast::add(&t, &pl, &elementwise::scaled(&t, &vl, o.value_coef)?)?,
        &elementwise::scaled(&t, &ent, -o.entropy)?,
    )?;
    let parts = [
        pl.read(ctx)?[0] as f64,
        vl.read(ctx)?[0] as f64,
        ent.read(ctx)?[0] as f64,
    ];
    let grads = t.backward(&total)?;
    let gs = net
        .params()
        .iter()
        .map(|p| match grads.param(p) {
            Some(g) => g.read(ctx),
            None => Ok(vec![0.0; p.numel()]),
        })
        .collect::<Result<_>>()?;
    Ok((gs, parts))
}

/// What a checkpoint restores: the workers' states at once, the parameters once the net's
/// order is known.
struct Checkpoint {
    stored: Stored,
    adam_t: u32,
    workers: Vec<WorkerState>,
    state: AgentState,
}

impl Checkpoint {
    /// The global net and the workers' parameters, in the order of `template`'s net.
    fn restore(
        &self,
        template: &HostParams,
        o: &Options,
    ) -> Result<(Global, Vec<Arc<HostParams>>)> {
        let st = &self.stored;
        let mut global = Global::new(template.from_stored(st, "global")?, o.lr, o.max_norm);
        global.m = template.from_stored(st, "m")?;
        global.v = template.from_stored(st, "v")?;
        global.adam.t = self.adam_t;
        let snaps = (0..self.workers.len())
            .map(|w| {
                template
                    .from_stored(st, &format!("worker{w}"))
                    .map(Arc::new)
            })
            .collect::<Result<_>>()?;
        Ok((global, snaps))
    }
}

fn ckpt_path(dir: &Path) -> PathBuf {
    dir.join("a3c.resume.safetensors")
}

fn write_checkpoint(
    o: &Options,
    g: &Global,
    snaps: &[Arc<HostParams>],
    workers: &[WorkerState],
    state: &AgentState,
) -> Result<()> {
    let mut sets = g.params.arrays("global");
    sets.extend(g.m.arrays("m"));
    sets.extend(g.v.arrays("v"));
    for (w, s) in snaps.iter().enumerate() {
        sets.extend(s.arrays(&format!("worker{w}")));
    }
    tensors::write(
        &ckpt_path(&o.dir),
        &sets,
        &[
            ("adam_t", g.adam.t.to_string()),
            ("workers", serde_json::to_string(workers)?),
            ("state", serde_json::to_string(state)?),
        ],
    )?;
    state.write(&o.dir, o.settings())
}

fn load_checkpoint(o: &Options) -> Result<Checkpoint> {
    let p = ckpt_path(&o.dir);
    let stored = Stored::read(&p).with_context(|| format!("{}: nothing to resume", p.display()))?;
    let meta = stored.meta()?;
    let get = |k: &str| {
        meta.get(k)
            .cloned()
            .ok_or_else(|| anyhow!("{}: no {k} in the checkpoint", p.display()))
    };
    let state: AgentState = serde_json::from_str(&get("state")?)?;
    let identity = |variant: &str, size: &str, seed: u64| {
        [
            ("--algo/--reward", variant.to_string()),
            ("--config", size.to_string()),
            ("--seed", seed.to_string()),
        ]
    };
    runloop::same_run(
        &p,
        &identity(&state.variant, &state.size, state.seed),
        &identity(&o.variant, &o.size, o.seed),
    )?;
    let workers: Vec<WorkerState> = serde_json::from_str(&get("workers")?)?;
    if workers.len() != o.workers {
        bail!(
            "{}: that run had {} workers, this one {}",
            p.display(),
            workers.len(),
            o.workers
        );
    }
    state.truncate_csv(&o.dir)?;
    Ok(Checkpoint {
        adam_t: get("adam_t")?.parse()?,
        stored,
        workers,
        state,
    })
}
