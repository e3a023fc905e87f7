//! A trained agent as a planner of `cssc complete`, and the net evaluations the trainers share.
//!
//! At completion time the agent is greedy: the unused view with the highest policy logit
//! (A3C) or Q-value (DQN); used views are masked out in the net itself.

use super::env::Obs;
use super::{Algo, Variant};
use crate::complete::planner::{PlanState, Planner};
use crate::gpu::GpuContext;
use crate::nets::planner_net::{PlanOut, PlannerConfig, PlannerNet};
use crate::nets::weights::Weights;
use crate::nn::tape::{Tape, Var};
use crate::nn::Tensor;
use anyhow::{anyhow, bail, Result};

/// The planner net's input tensors of `states`: views (N x 20, C, A, A) and used (N, 20).
pub fn inputs(ctx: &GpuContext, states: &[&Obs]) -> Result<(Var, Tensor)> {
    let n = states.len();
    let (views, res) = (states[0].used.len(), states[0].resolution());
    let mut planes = Vec::with_capacity(n * views * Obs::CHANNELS * res * res);
    let mut used = Vec::with_capacity(n * views);
    for s in states {
        planes.extend(s.planes());
        used.extend(s.used_mask());
    }
    Ok((
        Var::constant(Tensor::from_slice(
            ctx,
            &[n * views, Obs::CHANNELS, res, res],
            &planes,
        )?),
        Tensor::from_slice(ctx, &[n, views], &used)?,
    ))
}

/// The net on `states` on tape `t`.
pub fn forward(t: &Tape, net: &PlannerNet, states: &[&Obs]) -> Result<PlanOut> {
    let (v, u) = inputs(t.ctx(), states)?;
    net.forward(t, &v, &u)
}

/// Scores (policy logits or Q-values, used views at -1e9) and value of one state, without a
/// tape.
pub fn scores(ctx: &GpuContext, net: &PlannerNet, s: &Obs) -> Result<(Vec<f32>, Option<f32>)> {
    let t = Tape::inference(ctx);
    let out = forward(&t, net, &[s])?;
    let v = match &out.value {
        Some(v) => Some(v.read(ctx)?[0]),
        None => None,
    };
    Ok((out.scores.read(ctx)?, v))
}

/// The unused view with the highest score (lower index on ties), `None` when all are used.
pub fn best(scores: &[f32], used: &[bool]) -> Option<usize> {
    (0..scores.len())
        .filter(|&v| !used[v])
        .fold(None, |b: Option<usize>, v| match b {
            Some(b) if scores[b] >= scores[v] => Some(b),
            _ => Some(v),
        })
}

/// The policy's probabilities (softmax of the logits over unused views; used views 0).
pub fn policy(scores: &[f32], used: &[bool]) -> Vec<f64> {
    let max = (0..scores.len())
        .filter(|&v| !used[v])
        .map(|v| scores[v] as f64)
        .fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = (0..scores.len())
        .map(|v| {
            if used[v] {
                0.0
            } else {
                (scores[v] as f64 - max).exp()
            }
        })
        .collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|x| x / s).collect()
}

/// A view drawn from `p` with a uniform draw `u` in [0, 1).
pub fn sample(p: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    let mut last = 0;
    for (v, &q) in p.iter().enumerate() {
        if q > 0.0 {
            acc += q;
            last = v;
            if u < acc {
                return v;
            }
        }
    }
    last
}

/// A trained agent planning `cssc complete`'s views.
pub struct AgentPlanner<'c> {
    ctx: &'c GpuContext,
    net: PlannerNet,
    variant: Variant,
}

impl<'c> AgentPlanner<'c> {
    /// The agent `variant` from its file in `weights`.
    pub fn load(ctx: &'c GpuContext, variant: Variant, weights: &Weights) -> Result<Self> {
        let name = variant.net();
        let path = weights.path(name);
        if !path.is_file() {
            bail!(
                "{}: no weights for the {} planner (train them with `cssc train agent --algo {}`)",
                path.display(),
                variant.kind(),
                match variant.algo {
                    Algo::A3c => "a3c",
                    Algo::Dqn => "dqn",
                }
            );
        }
        let net = PlannerNet::new(
            ctx,
            PlannerConfig::new(weights.size),
            variant.algo == Algo::Dqn,
            0,
        )?;
        weights.load(ctx, name, &net)?;
        Ok(AgentPlanner { ctx, net, variant })
    }
}

impl Planner for AgentPlanner<'_> {
    fn name(&self) -> String {
        self.variant.kind().name().into()
    }

    fn needs_maps(&self) -> bool {
        true
    }

    fn next(&mut self, s: &PlanState) -> Result<Option<usize>> {
        let (ctx, area) = s
            .area
            .ok_or_else(|| anyhow!("the agent needs the splat of the action views"))?;
        if !std::ptr::eq(ctx, self.ctx) {
            bail!("the agent's net and the run are on different devices");
        }
        let maps = area.read_maps(ctx)?;
        let res = self.net.config.resolution;
        if maps.first().map(|m| m.width as usize) != Some(res) {
            bail!(
                "the agent takes {res}x{res} action views, the run renders {}x{} (another --config?)",
                maps[0].width,
                maps[0].height
            );
        }
        let mut used = vec![false; maps.len()];
        for &v in s.used {
            used[v] = true;
        }
        let obs = Obs {
            maps: std::sync::Arc::new(maps),
            used,
        };
        let (sc, _) = scores(ctx, &self.net, &obs)?;
        Ok(best(&sc, &obs.used))
    }
}
