//! The completion loop as the agent's MDP, and a small fixture MDP for the tests.
//!
//! How it works: [`CompletionEnv`] owns a device and a list of scenes (`cssc dataset` folders).
//! The first episode on a scene runs the per-scene work once (segment, back-project `P0`, the
//! volume `Vc`, the ground truth) and caches it ([`crate::complete::Prepared`]); every episode
//! after that costs only `P0`'s upload, its splat at the 20 action views and its steps. An
//! episode is a [`Run`] of `complete` stepped view by view: the state is the run's splat of
//! `P_{i-1}` at the action views, the reward the step's rewards against the ground truth as the
//! [`Variant`] weighs them, and it ends where `cssc complete` stops (the area test, the budget).

use super::Variant;
use crate::camera::NUM_ACTIONS;
use crate::complete::config::Config;
use crate::complete::learned;
use crate::complete::stages::{StageChoice, Stages};
use crate::complete::{self, GroundTruth, Input, Prepared, Run, RunOptions, StopReason};
use crate::gpu::GpuContext;
use crate::labels::CHANNELS;
use crate::nets::inputs::DEPTH_SCALE;
use crate::nets::weights::Weights;
use crate::render::ViewMaps;
use crate::scene::dataset::SceneInput;
use anyhow::{bail, Result};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// What the agent sees: the current cloud splatted at the 20 action views, and which views
/// are used.
#[derive(Clone, Debug)]
pub struct Obs {
    pub maps: Arc<Vec<ViewMaps>>,
    pub used: Vec<bool>,
}

impl Obs {
    /// Input channels per view: color (3), depth (1), one-hot labels.
    pub const CHANNELS: usize = 4 + CHANNELS;

    /// The planner net's input of this state: (20, 16, A, A) planes, color in [0, 1], depth
    /// in net units ([`DEPTH_SCALE`] per meter), labels one-hot, all zero in holes.
    pub fn planes(&self) -> Vec<f32> {
        let px: usize = self.maps.first().map_or(0, |m| m.depth.len());
        let mut out = vec![0f32; self.maps.len() * Self::CHANNELS * px];
        for (v, m) in self.maps.iter().enumerate() {
            let base = v * Self::CHANNELS * px;
            for i in (0..px).filter(|&i| !m.is_hole(i)) {
                for c in 0..3 {
                    out[base + c * px + i] = m.rgb[i][c] as f32 / 255.0;
                }
                out[base + 3 * px + i] = m.depth[i] * DEPTH_SCALE;
                let l = (m.label[i] as usize).min(CHANNELS - 1);
                out[base + (4 + l) * px + i] = 1.0;
            }
        }
        out
    }

    /// The used-view mask (1 = used) as the net takes it.
    pub fn used_mask(&self) -> Vec<f32> {
        self.used.iter().map(|&u| u as u8 as f32).collect()
    }

    /// The views still free.
    pub fn free(&self) -> Vec<usize> {
        (0..self.used.len()).filter(|&v| !self.used[v]).collect()
    }

    /// Side of the (square) views.
    pub fn resolution(&self) -> usize {
        self.maps.first().map_or(0, |m| m.width as usize)
    }
}

/// What a step gave.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub reward: f64,
    /// Why the episode is over (area test, budget, no view left), if it is.
    pub stop: Option<StopReason>,
}

impl Outcome {
    pub fn done(&self) -> bool {
        self.stop.is_some()
    }
}

/// One episode in progress.
pub trait Episode<'e> {
    /// The device the episode runs on.
    fn ctx(&self) -> &'e GpuContext;
    fn obs(&self) -> Result<Obs>;
    fn step(&mut self, view: usize) -> Result<Outcome>;
    /// A short name of the episode's scene (logs).
    fn scene(&self) -> String;
}

/// An MDP the agents learn on.
pub trait Environment {
    type Ep<'e>: Episode<'e>
    where
        Self: 'e;
    /// The device the agent's net runs on (the environment's).
    fn ctx(&self) -> &GpuContext;
    /// A new episode; `pick` chooses its scene (the same `pick` gives the same episode).
    fn begin(&mut self, pick: u64) -> Result<Self::Ep<'_>>;
}

/// One scene's work, done once.
struct Cached {
    stages: Stages,
    prep: Prepared,
    gt: GroundTruth,
}

/// Completion of dataset scenes as the MDP.
pub struct CompletionEnv {
    ctx: GpuContext,
    cfg: Config,
    choice: StageChoice,
    weights: Weights,
    variant: Variant,
    scenes: Vec<PathBuf>,
    max_views: usize,
    cache: HashMap<usize, Cached>,
}

impl CompletionEnv {
    /// An environment on a device of its own over `scenes` (folders of `cssc dataset`).
    pub fn new(
        cfg: Config,
        choice: StageChoice,
        weights: Weights,
        variant: Variant,
        scenes: Vec<PathBuf>,
        max_views: usize,
    ) -> Result<Self> {
        if scenes.is_empty() {
            bail!("the agent's environment has no scene");
        }
        Ok(CompletionEnv {
            ctx: GpuContext::new()?,
            cfg,
            choice,
            weights,
            variant,
            scenes,
            max_views: max_views.min(NUM_ACTIONS),
            cache: HashMap::new(),
        })
    }

    fn load(&self, k: usize) -> Result<Cached> {
        let dir = &self.scenes[k];
        let ctx = &self.ctx;
        let inp = SceneInput::read(ctx, dir, self.cfg.far)?;
        let stages = learned::stages(ctx, Some(self.choice), &self.weights, Some(inp.label))?;
        let input = Input {
            rgb: inp.rgb,
            depth: inp.depth,
            camera: inp.camera,
        };
        let prep = complete::prepare(ctx, &input, &stages, &self.cfg)?;
        let gt = GroundTruth::load(dir, &self.cfg)?;
        Ok(Cached { stages, prep, gt })
    }
}

/// An episode of [`CompletionEnv`].
pub struct CompletionEpisode<'e> {
    run: Run<'e>,
    variant: Variant,
    scene: String,
}

impl Environment for CompletionEnv {
    type Ep<'e> = CompletionEpisode<'e>;

    fn ctx(&self) -> &GpuContext {
        &self.ctx
    }

    fn begin(&mut self, pick: u64) -> Result<CompletionEpisode<'_>> {
        let k = (pick % self.scenes.len() as u64) as usize;
        if !self.cache.contains_key(&k) {
            let c = self.load(k)?;
            self.cache.insert(k, c);
        }
        let this = &*self;
        let c = &this.cache[&k];
        let run = Run::begin(
            &this.ctx,
            &c.stages,
            &c.prep,
            RunOptions {
                config: &this.cfg,
                max_views: this.max_views,
                ground_truth: Some(&c.gt),
                keep_images: false,
            },
            true,
        )?;
        Ok(CompletionEpisode {
            run,
            variant: this.variant,
            scene: this.scenes[k]
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        })
    }
}

impl<'e> Episode<'e> for CompletionEpisode<'e> {
    fn ctx(&self) -> &'e GpuContext {
        self.run.ctx()
    }

    fn obs(&self) -> Result<Obs> {
        let s = self.run.state();
        let (ctx, area) = s.area.expect("a run's state carries its splat");
        let mut used = vec![false; NUM_ACTIONS];
        for &v in s.used {
            used[v] = true;
        }
        Ok(Obs {
            maps: Arc::new(area.read_maps(ctx)?),
            used,
        })
    }

    fn step(&mut self, view: usize) -> Result<Outcome> {
        let rec = self.run.step(view)?;
        let r = rec
            .rewards
            .expect("the environment's runs have ground truth");
        let stop = self.run.stop_test().or_else(|| {
            (self.run.state().used.len() == NUM_ACTIONS).then_some(StopReason::NoViewLeft)
        });
        Ok(Outcome {
            reward: self.variant.reward(&r),
            stop,
        })
    }

    fn scene(&self) -> String {
        self.scene.clone()
    }
}

/// A small MDP for the tests: every state shows the same maps (each view filled with its own
/// color), a step at view `good` earns 1 and every other view 0, and an episode lasts
/// `length` steps.
pub struct Fixture {
    pub ctx: GpuContext,
    pub resolution: u32,
    pub good: usize,
    pub length: usize,
}

pub struct FixtureEpisode<'e> {
    env: &'e Fixture,
    maps: Arc<Vec<ViewMaps>>,
    used: Vec<bool>,
    pick: u64,
}

impl Environment for Fixture {
    type Ep<'e> = FixtureEpisode<'e>;

    fn ctx(&self) -> &GpuContext {
        &self.ctx
    }

    fn begin(&mut self, pick: u64) -> Result<FixtureEpisode<'_>> {
        let r = self.resolution;
        let maps = (0..NUM_ACTIONS)
            .map(|v| {
                let mut m = ViewMaps::empty(r, r);
                for i in 0..(r * r) as usize {
                    if (i + v) % 3 != 0 {
                        m.depth[i] = 1.0 + 0.1 * v as f32;
                        m.rgb[i] = [(v * 12) as u8, 100, (255 - v * 12) as u8];
                        m.label[i] = (v % 11 + 1) as u8;
                    }
                }
                m
            })
            .collect();
        Ok(FixtureEpisode {
            env: self,
            maps: Arc::new(maps),
            used: vec![false; NUM_ACTIONS],
            pick,
        })
    }
}

impl<'e> Episode<'e> for FixtureEpisode<'e> {
    fn ctx(&self) -> &'e GpuContext {
        &self.env.ctx
    }

    fn obs(&self) -> Result<Obs> {
        Ok(Obs {
            maps: self.maps.clone(),
            used: self.used.clone(),
        })
    }

    fn step(&mut self, view: usize) -> Result<Outcome> {
        if self.used[view] {
            bail!("view c{} is used already", view + 1);
        }
        self.used[view] = true;
        let n = self.used.iter().filter(|&&u| u).count();
        Ok(Outcome {
            reward: (view == self.env.good) as u8 as f64,
            stop: (n >= self.env.length).then_some(StopReason::Budget(n)),
        })
    }

    fn scene(&self) -> String {
        format!("fixture {}", self.pick % 7)
    }
}
