//! View planners: which action view to inpaint next. Uniform `U5`/`U10`/`U20` (every 4th, 2nd,
//! every view of c1..c20), greedy (the unused view with the most hole pixels in the current
//! splat of all 20 views) and seeded random; the learned agents (`a3c`, `dqn`, in
//! [`crate::agent`]) implement the same trait and are loaded by [`load`].

use crate::gpu::GpuContext;
use crate::render::splat::SplatResult;
use anyhow::{bail, Result};

/// What a planner sees before each step.
pub struct PlanState<'a> {
    /// Hole pixels of every action view in the splat of the current cloud.
    pub holes: &'a [u64],
    /// Views already used.
    pub used: &'a [usize],
    pub step: usize,
    /// The splat of the current cloud at the 20 action views on its device (the agents'
    /// input; `None` where only counts are known).
    pub area: Option<(&'a GpuContext, &'a SplatResult)>,
}

pub trait Planner {
    fn name(&self) -> String;
    /// The next view (0-based, c1 = 0), or `None` when the planner has nothing left.
    fn next(&mut self, s: &PlanState) -> Result<Option<usize>>;
    /// Whether `next` reads [`PlanState::area`]; where it does not, a run only counts the
    /// action views' holes and `area` is `None`.
    fn needs_maps(&self) -> bool {
        false
    }
    /// After a step: why the planner stops here, if it does.
    fn done(&mut self, _last: &super::StepRecord) -> Option<String> {
        None
    }
}

/// Views `0, stride, 2 stride, ...` in order.
pub struct Uniform {
    pub stride: usize,
}

impl Planner for Uniform {
    fn name(&self) -> String {
        format!("U{}", 20 / self.stride)
    }
    fn next(&mut self, s: &PlanState) -> Result<Option<usize>> {
        Ok((0..20).step_by(self.stride).find(|v| !s.used.contains(v)))
    }
}

/// The unused view with the largest hole area (lower index on ties).
pub struct Greedy;

impl Planner for Greedy {
    fn name(&self) -> String {
        "greedy".into()
    }
    fn next(&mut self, s: &PlanState) -> Result<Option<usize>> {
        Ok((0..s.holes.len())
            .filter(|v| !s.used.contains(v))
            .max_by(|&a, &b| s.holes[a].cmp(&s.holes[b]).then(b.cmp(&a))))
    }
    /// The greediest view adding nothing means no other view will (it has the most holes).
    fn done(&mut self, last: &super::StepRecord) -> Option<String> {
        (last.points_added == 0)
            .then(|| "the greediest view could not be filled (no guidance there)".to_string())
    }
}

/// A uniformly random unused view (seeded).
pub struct Random {
    pub rng: crate::rng::Rng,
}

impl Planner for Random {
    fn name(&self) -> String {
        "random".into()
    }
    fn next(&mut self, s: &PlanState) -> Result<Option<usize>> {
        let free: Vec<usize> = (0..s.holes.len()).filter(|v| !s.used.contains(v)).collect();
        if free.is_empty() {
            return Ok(None);
        }
        Ok(Some(*self.rng.pick(&free)))
    }
}

/// Whether `name` is a learned planner (`a3c`, `a3c-no-hole`, `a3c-no-3d`, `dqn`), and its
/// weights file's name.
pub fn agent_weights(name: &str) -> Option<&'static str> {
    crate::agent::Variant::by_planner(name).map(|v| v.weights_name())
}

/// A planner by name: the rules of [`by_name`], or a learned agent whose weights are read
/// from `weights` (built for `ctx`).
pub fn load<'c>(
    ctx: &'c GpuContext,
    name: &str,
    seed: u64,
    weights: &crate::complete::learned::Weights,
) -> Result<Box<dyn Planner + 'c>> {
    match crate::agent::Variant::by_planner(name) {
        Some(v) => Ok(Box::new(crate::agent::planner::AgentPlanner::load(
            ctx, v, weights,
        )?)),
        None => by_name(name, seed),
    }
}

/// A rule-based planner by name: `u5`, `u10`, `u20`, `greedy`, `random`.
pub fn by_name(name: &str, seed: u64) -> Result<Box<dyn Planner>> {
    Ok(match name.to_ascii_lowercase().as_str() {
        "u5" => Box::new(Uniform { stride: 4 }),
        "u10" => Box::new(Uniform { stride: 2 }),
        "u20" => Box::new(Uniform { stride: 1 }),
        "greedy" => Box::new(Greedy),
        "random" => Box::new(Random {
            rng: crate::rng::Rng::new(seed),
        }),
        _ => bail!(
            "unknown planner {name:?}: use a3c, a3c-no-hole, a3c-no-3d, dqn, u5, u10, u20, greedy or random"
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planners_pick_as_the_seed_says() {
        let holes: Vec<u64> = (0..20).map(|i| (i * 7 % 20) as u64).collect();
        let mut used = vec![];
        let mut u5 = by_name("u5", 0).unwrap();
        for _ in 0..5 {
            let v = u5
                .next(&PlanState {
                    holes: &holes,
                    used: &used,
                    step: used.len(),
                    area: None,
                })
                .unwrap()
                .unwrap();
            used.push(v);
        }
        assert_eq!(used, vec![0, 4, 8, 12, 16]);
        assert!(u5
            .next(&PlanState {
                holes: &holes,
                used: &used,
                step: 5,
                area: None,
            })
            .unwrap()
            .is_none());
        let g = Greedy
            .next(&PlanState {
                holes: &holes,
                used: &[],
                step: 0,
                area: None,
            })
            .unwrap()
            .unwrap();
        assert_eq!(holes[g], 19);
        let mut r = by_name("random", 3).unwrap();
        let mut seen = vec![];
        while let Some(v) = r
            .next(&PlanState {
                holes: &holes,
                used: &seen,
                step: 0,
                area: None,
            })
            .unwrap()
        {
            seen.push(v);
        }
        seen.sort();
        assert_eq!(seen, (0..20).collect::<Vec<_>>());
        assert!(by_name("dqn", 0).is_err());
    }
}
