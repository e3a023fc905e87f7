//! The method as its users run it: the options of one run (config, planner, view budget,
//! stages, weights) and the run they describe, what `cssc complete`, `cssc batch`'s workers,
//! `cssc benchmark` and the Python binding share, so that the same options give the same run
//! everywhere. It sits above both the scheduler ([`crate::complete`]) and the agents
//! ([`crate::agent`]): a planner is built here from its kind, a rule or a trained agent, so the
//! scheduler never imports the agents that are trained on it.

use crate::agent::planner::AgentPlanner;
use crate::agent::Variant;
use crate::complete::config::Config;
use crate::complete::learned;
use crate::complete::planner::{Planner, PlannerKind};
use crate::complete::stages::{StageChoice, Stages};
use crate::complete::{self, Completion, GroundTruth, Input, RunOptions, StepRecord};
use crate::formats::png::LabelImage;
use crate::gpu::GpuContext;
use crate::nets::weights::Weights;
use crate::nets::Size;
use anyhow::{bail, Result};
use std::path::PathBuf;

/// The planner `kind`: a rule, or a trained agent whose weights are read from `weights` (its
/// net built for `ctx`).
pub fn planner<'c>(
    ctx: &'c GpuContext,
    kind: PlannerKind,
    seed: u64,
    weights: &Weights,
) -> Result<Box<dyn Planner + 'c>> {
    match (kind.rule(seed), Variant::of(kind)) {
        (Some(rule), _) => Ok(rule),
        (None, Some(v)) => Ok(Box::new(AgentPlanner::load(ctx, v, weights)?)),
        (None, None) => bail!("the {kind} planner is neither a rule nor an agent"),
    }
}

/// How to run the method (the options of `cssc complete`).
#[derive(Clone, Debug)]
pub struct Spec {
    /// `tiny` or `paper`; `None`: tiny on a CPU adapter, else paper.
    pub config: Option<Size>,
    /// The planner; `None`: `a3c` where its weights are in the weights folder, else `greedy`.
    pub planner: Option<PlannerKind>,
    /// Seed of the random planner.
    pub seed: u64,
    /// View budget; `None`: the config's.
    pub max_views: Option<usize>,
    /// `None`: learned where every weights file is present, else classical.
    pub stages: Option<StageChoice>,
    /// Weights folder of the learned stages; `None`: the shipped `weights/<config>`.
    pub weights: Option<PathBuf>,
}

impl Default for Spec {
    fn default() -> Self {
        Spec {
            config: None,
            planner: Some(PlannerKind::Greedy),
            seed: 0,
            max_views: None,
            stages: None,
            weights: None,
        }
    }
}

impl Spec {
    /// The sizes this run uses on `ctx`.
    pub fn config(&self, ctx: &GpuContext) -> Config {
        Config::given_or_for(self.config, ctx.is_cpu())
    }

    /// The weights folder this run reads.
    pub fn weights(&self, cfg: &Config) -> Weights {
        Weights::in_dir_or_shipped(self.weights.as_deref(), cfg.size)
    }

    /// The planner this run uses: the one given, else `a3c` where its weights are there, else
    /// `greedy`.
    pub fn planner_kind(&self, cfg: &Config) -> PlannerKind {
        self.planner.unwrap_or_else(|| {
            if self.weights(cfg).has(crate::nets::NetId::AgentA3c) {
                PlannerKind::A3c
            } else {
                PlannerKind::Greedy
            }
        })
    }

    /// The stages this run uses (`labels`: a given label image, else the segmentation net).
    pub fn stages(
        &self,
        ctx: &GpuContext,
        cfg: &Config,
        labels: Option<LabelImage>,
    ) -> Result<Stages> {
        learned::stages(ctx, self.stages, &self.weights(cfg), labels)
    }

    /// Run the method on `input`: `announce` sees the stages before the first step, `progress`
    /// every step.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        ctx: &GpuContext,
        cfg: &Config,
        input: &Input,
        labels: Option<LabelImage>,
        ground_truth: Option<&GroundTruth>,
        announce: impl FnOnce(&Stages),
        progress: impl FnMut(&StepRecord),
    ) -> Result<Completion> {
        let max_views = self.max_views.unwrap_or(cfg.max_views);
        if max_views == 0 {
            bail!("--max-views must be at least 1");
        }
        let mut plan = planner(ctx, self.planner_kind(cfg), self.seed, &self.weights(cfg))?;
        let stages = self.stages(ctx, cfg, labels)?;
        announce(&stages);
        complete::complete(
            ctx,
            input,
            &stages,
            plan.as_mut(),
            &RunOptions {
                config: cfg,
                max_views,
                ground_truth,
                keep_images: true,
            },
            progress,
        )
    }
}
