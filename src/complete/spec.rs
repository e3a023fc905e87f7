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
    /// u5, u10, u20, greedy or random.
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

    /// The stages this run uses (`labels`: a given label image, else the segmentation net).
    pub fn stages(
        &self,
        ctx: &GpuContext,
        cfg: &Config,
        labels: Option<LabelImage>,
    ) -> Result<Stages> {
        let size = Size::by_name(cfg.name)?;
        let w = Weights::in_dir_or_shipped(self.weights.as_deref(), size);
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
        let mut plan = planner::by_name(&self.planner, self.seed)?;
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
