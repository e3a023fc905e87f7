//! View planners: which action view to inpaint next. Uniform `U5`/`U10`/`U20` (every 4th, 2nd,
//! every view of c1..c20), greedy (the unused view with the most hole pixels in the current
//! splat of all 20 views) and seeded random; the learned agents (`a3c`, `dqn`, in
//! [`crate::agent`]) implement the same trait. [`PlannerKind`] names every planner; the rules
//! are built here ([`PlannerKind::rule`]), the agents above this module (`crate::method`), so
//! that the scheduler knows nothing of how an agent was trained.

use super::StopReason;
use crate::gpu::GpuContext;
use crate::nets::NetId;
use crate::render::splat::SplatResult;
use anyhow::Result;

/// Every planner (`--planner`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum PlannerKind {
    /// The A3C agent (the seed's planner).
    #[value(name = "a3c")]
    A3c,
    /// A3C trained without `R_hole`.
    #[value(name = "a3c-no-hole")]
    A3cNoHole,
    /// A3C trained without `R_pcacc`.
    #[value(name = "a3c-no-3d")]
    A3cNo3d,
    /// The DQN baseline.
    #[value(name = "dqn")]
    Dqn,
    /// Every 4th view of c1..c20.
    #[value(name = "u5")]
    U5,
    /// Every 2nd view.
    #[value(name = "u10")]
    U10,
    /// Every view in order.
    #[value(name = "u20")]
    U20,
    /// The unused view with the most hole pixels.
    #[value(name = "greedy")]
    Greedy,
    /// A seeded random unused view.
    #[value(name = "random")]
    Random,
}

impl PlannerKind {
    pub const ALL: [PlannerKind; 9] = [
        PlannerKind::A3c,
        PlannerKind::A3cNoHole,
        PlannerKind::A3cNo3d,
        PlannerKind::Dqn,
        PlannerKind::U5,
        PlannerKind::U10,
        PlannerKind::U20,
        PlannerKind::Greedy,
        PlannerKind::Random,
    ];

    /// The name `--planner` takes (and the benchmark's row of it).
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::A3c => "a3c",
            PlannerKind::A3cNoHole => "a3c-no-hole",
            PlannerKind::A3cNo3d => "a3c-no-3d",
            PlannerKind::Dqn => "dqn",
            PlannerKind::U5 => "u5",
            PlannerKind::U10 => "u10",
            PlannerKind::U20 => "u20",
            PlannerKind::Greedy => "greedy",
            PlannerKind::Random => "random",
        }
    }

    /// The weights file of a learned planner (`None` for the rules).
    pub fn net(self) -> Option<NetId> {
        match self {
            PlannerKind::A3c => Some(NetId::AgentA3c),
            PlannerKind::A3cNoHole => Some(NetId::AgentA3cNoHole),
            PlannerKind::A3cNo3d => Some(NetId::AgentA3cNo3d),
            PlannerKind::Dqn => Some(NetId::AgentDqn),
            _ => None,
        }
    }

    /// The rule-based planner of this kind (`None` for the learned ones); `seed` seeds
    /// `random`.
    pub fn rule(self, seed: u64) -> Option<Box<dyn Planner>> {
        Some(match self {
            PlannerKind::U5 => Box::new(Uniform { stride: 4 }),
            PlannerKind::U10 => Box::new(Uniform { stride: 2 }),
            PlannerKind::U20 => Box::new(Uniform { stride: 1 }),
            PlannerKind::Greedy => Box::new(Greedy),
            PlannerKind::Random => Box::new(Random {
                rng: crate::rng::Rng::new(seed),
            }),
            _ => return None,
        })
    }
}

impl std::fmt::Display for PlannerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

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
    fn done(&mut self, _last: &super::StepRecord) -> Option<StopReason> {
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
    fn done(&mut self, last: &super::StepRecord) -> Option<StopReason> {
        (last.points_added == 0).then_some(StopReason::NothingFilled)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planners_pick_as_the_seed_says() {
        let holes: Vec<u64> = (0..20).map(|i| (i * 7 % 20) as u64).collect();
        let mut used = vec![];
        let mut u5 = PlannerKind::U5.rule(0).unwrap();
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
        let mut r = PlannerKind::Random.rule(3).unwrap();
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
        assert!(PlannerKind::Dqn.rule(0).is_none());
        // every kind is exactly one of the two, and `--planner` takes its name
        for k in PlannerKind::ALL {
            assert_ne!(k.rule(0).is_some(), k.net().is_some(), "{k}");
            let parsed = <PlannerKind as clap::ValueEnum>::from_str(k.name(), false);
            assert_eq!(parsed, Ok(k));
        }
    }
}
