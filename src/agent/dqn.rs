//! The DQN baseline (the seed's GSC / CSSC rows): the planner trunk with one Q-value per view,
//! experience replay, a target network and epsilon-greedy exploration, on `R_acc + R_hole`.
//!
//! How it works: one environment, one device. Each step takes the greedy view of the online
//! net (or, with probability epsilon, a random unused one; epsilon falls linearly from 1 to
//! 0.1 over the first `eps_episodes` episodes), stores the transition, and once the replay holds
//! `warmup` of them, updates the online net on a random batch: smooth-L1 between `Q(s, a)` and
//! `r + 0.9 max_a' Q_target(s', a')` over the views still unused in `s'` (just `r` at the end).
//! The target net copies the online net every `target_every` updates. Checkpoints fall between
//! episodes and hold both nets, Adam's moments, the replay and the generator, so a resumed run
//! continues bit for bit.

use super::env::{Environment, Episode, Obs};
use super::global::HostParams;
use super::log::{AgentState, Finished, Summary};
use super::planner::{self, forward};
use crate::complete::reward::DELTA;
use crate::complete::StopReason;
use crate::formats::tensors::{self, Array, Stored};
use crate::gpu::GpuContext;
use crate::nets::planner_net::{PlannerConfig, PlannerNet};
use crate::nn::checkpoint;
use crate::nn::loss::{self, Pointwise};
use crate::nn::module::Module;
use crate::nn::optim::Adam;
use crate::nn::tape::Tape;
use crate::nn::{concat, Tensor};
use crate::render::ViewMaps;
use crate::rng::Rng;
use crate::runloop;
use anyhow::{anyhow, bail, Context, Result};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// DQN's settings.
#[derive(Clone, Debug)]
pub struct Options {
    pub lr: f32,
    pub batch: usize,
    pub replay: usize,
    pub warmup: usize,
    pub target_every: u64,
    pub eps_start: f64,
    pub eps_end: f64,
    /// Episodes over which epsilon falls (fixed, so that a run's course does not depend on its
    /// target length and a resumed run with a new `--episodes` continues the same schedule).
    pub eps_episodes: u64,
    pub max_norm: f32,
    pub episodes: u64,
    pub seed: u64,
    /// Checkpoint every this many episodes (and at the end, and on Ctrl-C).
    pub ckpt_every: u64,
    pub resume: bool,
    pub dir: PathBuf,
    pub size: String,
    pub progress: bool,
    /// The policy to start from (a fresh run only; `None`: the seeded draw).
    pub init: Option<HostParams>,
}

impl Options {
    pub fn new(dir: PathBuf, size: &str, episodes: u64, seed: u64) -> Self {
        Options {
            lr: 3e-4,
            batch: 8,
            replay: 300,
            warmup: 32,
            target_every: 50,
            eps_start: 1.0,
            eps_end: 0.1,
            eps_episodes: 100,
            max_norm: 10.0,
            episodes,
            seed,
            ckpt_every: 25,
            resume: false,
            dir,
            size: size.into(),
            progress: false,
            init: None,
        }
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::json!({"lr": self.lr, "batch": self.batch, "replay": self.replay,
            "warmup": self.warmup, "target_every": self.target_every, "eps_start": self.eps_start,
            "eps_end": self.eps_end, "eps_episodes": self.eps_episodes, "max_norm": self.max_norm,
            "discount": DELTA, "target_episodes": self.episodes, "ckpt_every_episodes": self.ckpt_every})
    }

    /// Epsilon at episode `e`.
    pub fn epsilon(&self, e: u64) -> f64 {
        let span = self.eps_episodes.max(1) as f64;
        let f = (e as f64 / span).min(1.0);
        self.eps_start + (self.eps_end - self.eps_start) * f
    }
}

#[derive(Clone, Debug)]
struct Transition {
    s: Obs,
    a: usize,
    r: f32,
    next: Obs,
    done: bool,
}

/// Train the Q-network on `env`; `save` gets the online net's parameters at every checkpoint.
pub fn train<E: Environment>(
    mut env: E,
    cfg: &PlannerConfig,
    o: &Options,
    mut save: impl FnMut(&HostParams, &AgentState) -> Result<()>,
) -> Result<Summary> {
    if o.batch == 0 || o.replay < o.batch {
        bail!("DQN needs a batch of at least 1 and a replay at least that large");
    }
    crate::atomic::ensure_dir(&o.dir)?;
    let online = PlannerNet::new(env.ctx(), cfg.clone(), true, o.seed)?;
    let target = PlannerNet::new(env.ctx(), cfg.clone(), true, o.seed)?;
    online.set_training(true);
    target.set_training(false);
    let mut adam = Adam {
        lr: o.lr,
        max_norm: o.max_norm,
        ..Default::default()
    };
    let (state, rng, replay) = if o.resume {
        load_checkpoint(env.ctx(), o, &online, &target, &mut adam)?
    } else {
        let _ = std::fs::remove_file(o.dir.join("episodes.csv"));
        if let Some(p) = &o.init {
            p.write(env.ctx(), &online)?;
        }
        HostParams::read(env.ctx(), &online)?.write(env.ctx(), &target)?;
        (
            AgentState {
                algo: "dqn".into(),
                variant: "dqn".into(),
                size: o.size.clone(),
                seed: o.seed,
                ..Default::default()
            },
            Rng::new(o.seed ^ 0xD0_0000),
            VecDeque::new(),
        )
    };
    let mut run = DqnRun {
        env: &mut env,
        o,
        online: &online,
        target: &target,
        adam,
        rng,
        replay,
        started: Instant::now(),
        base: state.seconds,
        state,
        parts: [0.0; 3],
        save: &mut save,
    };
    let interrupted = runloop::drive(
        &mut run,
        &runloop::Cadence {
            what: "dqn".into(),
            target: o.episodes,
            ckpt_every: o.ckpt_every,
            progress: o.progress,
        },
    )?;
    let state = run.state;
    Ok(Summary {
        params: HostParams::read(env.ctx(), &online)?,
        state,
        interrupted,
    })
}

/// A DQN run between episodes: what [`runloop::drive`] steps, an episode at a time.
struct DqnRun<'a, E: Environment> {
    env: &'a mut E,
    o: &'a Options,
    online: &'a PlannerNet,
    target: &'a PlannerNet,
    adam: Adam,
    rng: Rng,
    replay: VecDeque<Transition>,
    state: AgentState,
    started: Instant,
    base: f64,
    /// The last update's loss (then two unused parts, as A3C's bar shows three).
    parts: [f64; 3],
    save: &'a mut dyn FnMut(&HostParams, &AgentState) -> Result<()>,
}

impl<E: Environment> runloop::Work for DqnRun<'_, E> {
    fn position(&self) -> u64 {
        self.state.episodes
    }

    /// One episode, updating the online net after every step once the replay is warm.
    fn unit(&mut self, _: &runloop::Progress) -> Result<String> {
        let (o, online, target) = (self.o, self.online, self.target);
        let (state, rng, replay) = (&mut self.state, &mut self.rng, &mut self.replay);
        let pick = rng.next_u64();
        let eps = o.epsilon(state.episodes);
        let mut ep = self.env.begin(pick)?;
        let ctx = ep.ctx();
        let mut obs = ep.obs()?;
        let (mut ret, mut views) = (0.0, 0);
        let reason = loop {
            let free = obs.free();
            if free.is_empty() {
                break StopReason::NoViewLeft;
            }
            let a = if rng.uniform_f64() < eps {
                *rng.pick(&free)
            } else {
                let (sc, _) = planner::scores(ctx, online, &obs)?;
                planner::best(&sc, &obs.used).expect("a free view")
            };
            let t = Instant::now();
            let out = ep.step(a)?;
            let next = ep.obs()?;
            state.env_seconds += t.elapsed().as_secs_f64();
            state.env_steps += 1;
            ret += out.reward;
            views += 1;
            replay.push_back(Transition {
                s: obs,
                a,
                r: out.reward as f32,
                next: next.clone(),
                done: out.done(),
            });
            while replay.len() > o.replay {
                replay.pop_front();
            }
            if replay.len() >= o.warmup.max(o.batch) {
                self.parts[0] = update(ctx, online, target, &mut self.adam, replay, o.batch, rng)?;
                state.updates += 1;
                if state.updates.is_multiple_of(o.target_every.max(1)) {
                    HostParams::read(ctx, online)?.write(ctx, target)?;
                }
            }
            obs = next;
            if let Some(stop) = out.stop {
                break stop;
            }
        };
        let scene = ep.scene();
        drop(ep);
        state.seconds = self.base + self.started.elapsed().as_secs_f64();
        state.record(
            &o.dir,
            &Finished {
                worker: 0,
                scene,
                views,
                ret,
                reason,
            },
        )?;
        Ok(super::bar_message(state, self.parts))
    }

    fn checkpoint(&mut self) -> Result<()> {
        let ctx = self.env.ctx();
        write_checkpoint(
            ctx,
            self.o,
            self.online,
            self.target,
            &self.adam,
            &self.replay,
            &self.rng,
            &self.state,
        )?;
        (self.save)(&HostParams::read(ctx, self.online)?, &self.state)
    }
}

/// One update on a random batch of the replay; the loss.
fn update(
    ctx: &GpuContext,
    online: &PlannerNet,
    target: &PlannerNet,
    adam: &mut Adam,
    replay: &VecDeque<Transition>,
    batch: usize,
    rng: &mut Rng,
) -> Result<f64> {
    let picks: Vec<&Transition> = (0..batch)
        .map(|_| &replay[rng.below(replay.len() as u64) as usize])
        .collect();
    let nexts: Vec<&Obs> = picks.iter().map(|t| &t.next).collect();
    let q_next = {
        let t = Tape::inference(ctx);
        forward(&t, target, &nexts)?.scores.read(ctx)?
    };
    let views = picks[0].s.used.len();
    let mut y = vec![0f32; batch * views];
    let mut m = vec![0f32; batch * views];
    for (k, tr) in picks.iter().enumerate() {
        let row = &q_next[k * views..(k + 1) * views];
        let best = planner::best(row, &tr.next.used);
        let future = match (tr.done, best) {
            (false, Some(b)) => DELTA as f32 * row[b],
            _ => 0.0,
        };
        y[k * views + tr.a] = tr.r + future;
        m[k * views + tr.a] = 1.0;
    }
    let t = Tape::new(ctx);
    let states: Vec<&Obs> = picks.iter().map(|t| &t.s).collect();
    let q = forward(&t, online, &states)?.scores;
    // the pointwise losses take image-shaped tensors
    let shape = [batch, views, 1, 1];
    let l = loss::pointwise(
        &t,
        Pointwise::SmoothL1(1.0),
        &concat::reshape(&t, &q, &shape)?,
        &Tensor::from_slice(ctx, &shape, &y)?,
        &Tensor::from_slice(ctx, &shape, &m)?,
    )?;
    let grads = t.backward(&l)?;
    adam.step(ctx, &online.params(), &grads)?;
    Ok(l.read(ctx)?[0] as f64)
}

/// The metadata of both nets' checkpoint files: which net, its size, and the episode that
/// ties them to the replay file.
fn net_meta<'a>(o: &'a Options, episode: &'a str) -> [(&'static str, &'a str); 3] {
    [
        ("net", "agent_dqn"),
        ("size", o.size.as_str()),
        ("episode", episode),
    ]
}

fn paths(dir: &Path) -> [PathBuf; 3] {
    [
        dir.join("dqn.resume.safetensors"),
        dir.join("dqn_target.resume.safetensors"),
        dir.join("dqn_replay.resume.safetensors"),
    ]
}

#[allow(clippy::too_many_arguments)]
fn write_checkpoint(
    ctx: &GpuContext,
    o: &Options,
    online: &PlannerNet,
    target: &PlannerNet,
    adam: &Adam,
    replay: &VecDeque<Transition>,
    rng: &Rng,
    state: &AgentState,
) -> Result<()> {
    let [p_on, p_tg, p_rp] = paths(&o.dir);
    let ep = state.episodes.to_string();
    let meta = net_meta(o, &ep);
    checkpoint::save(ctx, &p_on, online, &meta, Some(adam))?;
    checkpoint::save(ctx, &p_tg, target, &meta, None)?;
    // the replay: each distinct state's maps once, transitions by index
    let mut index: HashMap<usize, usize> = HashMap::new();
    let mut maps: Vec<&Arc<Vec<ViewMaps>>> = Vec::new();
    let mut rows = Vec::new();
    let mut used = Vec::new();
    for t in replay {
        let mut ids = [0f32; 2];
        for (k, o) in [&t.s, &t.next].into_iter().enumerate() {
            let key = Arc::as_ptr(&o.maps) as usize;
            let i = *index.entry(key).or_insert_with(|| {
                maps.push(&o.maps);
                maps.len() - 1
            });
            ids[k] = i as f32;
        }
        rows.extend([ids[0], ids[1], t.a as f32, t.r, t.done as u8 as f32]);
        used.extend(t.s.used.iter().chain(&t.next.used).map(|&u| u as u8));
    }
    let (mut depth, mut rgb, mut label) = (Vec::new(), Vec::new(), Vec::new());
    let (mut views, mut w) = (0usize, 0u32);
    for set in &maps {
        views = set.len();
        for m in set.iter() {
            w = m.width;
            depth.extend_from_slice(&m.depth);
            rgb.extend(m.rgb.iter().flatten());
            label.extend_from_slice(&m.label);
        }
    }
    let px = (w * w) as usize;
    let nm = maps.len();
    tensors::write(
        &p_rp,
        &[
            ("transitions", vec![replay.len(), 5], Array::F32(&rows)),
            ("used", vec![replay.len(), 2, views], Array::U8(&used)),
            ("depth", vec![nm, views, px], Array::F32(&depth)),
            ("rgb", vec![nm, views, px, 3], Array::U8(&rgb)),
            ("label", vec![nm, views, px], Array::U8(&label)),
        ],
        &[
            ("episode", ep.clone()),
            ("width", w.to_string()),
            ("rng", rng.state().to_string()),
            ("state", serde_json::to_string(state)?),
        ],
    )?;
    state.write(&o.dir, o.settings())
}

fn load_checkpoint(
    ctx: &GpuContext,
    o: &Options,
    online: &PlannerNet,
    target: &PlannerNet,
    adam: &mut Adam,
) -> Result<(AgentState, Rng, VecDeque<Transition>)> {
    let [p_on, p_tg, p_rp] = paths(&o.dir);
    let st =
        Stored::read(&p_rp).with_context(|| format!("{}: nothing to resume", p_rp.display()))?;
    let meta = st.meta()?;
    let get = |k: &str| {
        meta.get(k)
            .cloned()
            .ok_or_else(|| anyhow!("{}: no {k}", p_rp.display()))
    };
    let state: AgentState = serde_json::from_str(&get("state")?)?;
    let identity =
        |size: &str, seed: u64| [("--config", size.to_string()), ("--seed", seed.to_string())];
    runloop::same_run(
        &p_rp,
        &identity(&state.size, state.seed),
        &identity(&o.size, o.seed),
    )?;
    let ep = get("episode")?;
    let expect = net_meta(o, &ep);
    checkpoint::load(ctx, &p_on, online, &expect, Some(adam))?;
    checkpoint::load(ctx, &p_tg, target, &expect, None)?;
    let w: u32 = get("width")?.parse()?;
    let px = (w * w) as usize;
    let (tshape, rows) = st.f32("transitions")?;
    let (ushape, used) = st.u8("used")?;
    let (dshape, depth) = st.f32("depth")?;
    let rgb = st.u8("rgb")?.1;
    let label = st.u8("label")?.1;
    let (nm, views) = (dshape[0], dshape[1]);
    let maps: Vec<Arc<Vec<ViewMaps>>> = (0..nm)
        .map(|k| {
            Arc::new(
                (0..views)
                    .map(|v| {
                        let at = (k * views + v) * px;
                        ViewMaps {
                            width: w,
                            height: w,
                            depth: depth[at..at + px].to_vec(),
                            rgb: rgb[at * 3..(at + px) * 3]
                                .chunks(3)
                                .map(|c| [c[0], c[1], c[2]])
                                .collect(),
                            label: label[at..at + px].to_vec(),
                        }
                    })
                    .collect(),
            )
        })
        .collect();
    let nv = ushape[2];
    let mut replay = VecDeque::new();
    for k in 0..tshape[0] {
        let r = &rows[k * 5..k * 5 + 5];
        let u = &used[k * 2 * nv..(k + 1) * 2 * nv];
        let obs = |i: f32, u: &[u8]| Obs {
            maps: maps[i as usize].clone(),
            used: u.iter().map(|&x| x != 0).collect(),
        };
        replay.push_back(Transition {
            s: obs(r[0], &u[..nv]),
            a: r[2] as usize,
            r: r[3],
            next: obs(r[1], &u[nv..]),
            done: r[4] != 0.0,
        });
    }
    state.truncate_csv(&o.dir)?;
    Ok((state, Rng::from_state(get("rng")?.parse()?), replay))
}
