//! The options of one run of the method (config, planner, view budget, stages, weights) and the
//! run they describe: what `cssc complete`, `cssc batch`'s workers and the Python binding share,
//! so that the same options give the same run everywhere.

use super::config::Config;
use super::learned::{self, Choice, Weights};
use super::stages::Stages;
use super::{planner, Completion, GroundTruth, Input, RunOptions, StepRecord};
use crate::formats::png::LabelImage;
use crate::gpu::GpuContext;
use crate::nets::Size;
use anyhow::{bail, Result};
use std::path::PathBuf;

/// How to run the method (the options of `cssc complete`).
#[derive(Clone, Debug)]
pub struct Spec {
    /// `tiny` or `paper`; `None`: tiny on a CPU adapter, else paper.
    pub config: Option<String>,
    /// a3c, a3c-no-hole, a3c-no-3d, dqn, u5, u10, u20, greedy, random, or `auto`: `a3c` where
    /// its weights are in the weights folder, else `greedy`.
    pub planner: String,
    /// Seed of the random planner.
    pub seed: u64,
    /// View budget; `None`: the config's.
    pub max_views: Option<usize>,
    /// `learned` or `classical`; `None`: learned where every weights file is present.
    pub stages: Option<String>,
    /// Weights folder of the learned stages; `None`: the shipped `weights/<config>`.
    pub weights: Option<PathBuf>,
}

impl Default for Spec {
    fn default() -> Self {
        Spec {
            config: None,
            planner: "greedy".into(),
            seed: 0,
            max_views: None,
            stages: None,
            weights: None,
        }
    }
}

impl Spec {
    /// The sizes this run uses on `ctx`.
    pub fn config(&self, ctx: &GpuContext) -> Result<Config> {
        Config::named_or_for(self.config.as_deref(), ctx.is_cpu())
    }

    /// The weights folder this run reads.
    pub fn weights(&self, cfg: &Config) -> Result<Weights> {
        let size = Size::by_name(cfg.name)?;
        Ok(Weights::in_dir_or_shipped(self.weights.as_deref(), size))
    }

    /// The planner this run uses (`auto` resolved).
    pub fn planner_name(&self, cfg: &Config) -> Result<String> {
        if self.planner != "auto" {
            return Ok(self.planner.clone());
        }
        let a3c = planner::agent_weights("a3c").expect("a3c is an agent");
        Ok(if self.weights(cfg)?.path(a3c).is_file() {
            "a3c".into()
        } else {
            "greedy".into()
        })
    }

    /// The stages this run uses (`labels`: a given label image, else the segmentation net).
    pub fn stages(
        &self,
        ctx: &GpuContext,
        cfg: &Config,
        labels: Option<LabelImage>,
    ) -> Result<Stages> {
        let w = self.weights(cfg)?;
        let choice = self.stages.as_deref().map(Choice::by_name).transpose()?;
        learned::stages(ctx, choice, &w, labels)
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
        let mut plan = planner::load(
            ctx,
            &self.planner_name(cfg)?,
            self.seed,
            &self.weights(cfg)?,
        )?;
        let stages = self.stages(ctx, cfg, labels)?;
        announce(&stages);
        super::complete(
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
