//! The view-planning agent: the seed's MVCNN actor-critic ([`crate::nets::planner_net`])
//! trained by A3C, and the DQN baseline on the same trunk.
//!
//! - [`env`]: the completion loop as an MDP. A state is `P_{i-1}` splatted at the 20 action
//!   views ([`Obs`](env::Obs)); an action is one unused view; the reward is the seed's `R_total`
//!   (or an ablation of it, [`Variant::reward`]) against the scene's ground truth; an episode
//!   ends when `Area(P_i)/Area(P_0)` falls below 7%, at the view budget or with no view left.
//! - [`global`]: parameters and Adam moments on the host, shared by the A3C workers.
//! - [`a3c`]: n local workers (threads, each its own device, net copy and episodes) and the
//!   global net they update with their n-step gradients.
//! - [`dqn`]: Q-values on the same trunk, experience replay, a target network, epsilon-greedy.
//! - [`planner`]: a trained agent as a [`Planner`](crate::complete::planner::Planner) of
//!   `cssc complete`.
//! - [`log`]: episode logs, curves and the training state both algorithms write.

pub mod a3c;
pub mod dqn;
pub mod env;
pub mod global;
pub mod log;
pub mod planner;

use crate::complete::planner::PlannerKind;
use crate::complete::reward::{Rewards, ALPHA, BETA, GAMMA};
use crate::nets::NetId;
use anyhow::{bail, Result};

/// The learning algorithm (`--algo`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Algo {
    /// The seed's actor-critic with n local workers.
    A3c,
    /// The DQN baseline.
    Dqn,
}

/// Which reward the agent learns from: the seed's `R_total` or its ablations (`--reward`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RewardKind {
    /// `R_total = a R_acc + b (R_pcacc - 1) + g R_hole`.
    Full,
    /// Without `R_hole`.
    NoHole,
    /// Without `R_pcacc` (the 3-D term).
    #[value(name = "no-3d")]
    No3d,
    /// `a R_acc + g R_hole` only: the seed's DQN baseline (not a `--reward`).
    #[value(skip)]
    AccHole,
}

/// One trained agent: algorithm and reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Variant {
    pub algo: Algo,
    pub reward: RewardKind,
}

impl Variant {
    pub const ALL: [Variant; 4] = [
        Variant {
            algo: Algo::A3c,
            reward: RewardKind::Full,
        },
        Variant {
            algo: Algo::A3c,
            reward: RewardKind::NoHole,
        },
        Variant {
            algo: Algo::A3c,
            reward: RewardKind::No3d,
        },
        Variant {
            algo: Algo::Dqn,
            reward: RewardKind::AccHole,
        },
    ];

    /// The variant `--algo` and `--reward` name (DQN takes only its own reward).
    pub fn new(algo: Algo, reward: RewardKind) -> Result<Variant> {
        match (algo, reward) {
            (Algo::A3c, RewardKind::AccHole) => bail!("--reward is full, no-hole or no-3d"),
            (Algo::A3c, reward) => Ok(Variant { algo, reward }),
            (Algo::Dqn, RewardKind::Full) => Ok(Variant {
                algo,
                reward: RewardKind::AccHole,
            }),
            (Algo::Dqn, _) => bail!(
                "the DQN baseline learns from R_acc and R_hole only (the seed's); --reward is for a3c"
            ),
        }
    }

    /// The planner this variant is (`cssc complete --planner`, the benchmark's rows).
    pub fn kind(self) -> PlannerKind {
        match (self.algo, self.reward) {
            (Algo::Dqn, _) => PlannerKind::Dqn,
            (Algo::A3c, RewardKind::NoHole) => PlannerKind::A3cNoHole,
            (Algo::A3c, RewardKind::No3d) => PlannerKind::A3cNo3d,
            (Algo::A3c, _) => PlannerKind::A3c,
        }
    }

    /// The variant a learned planner is (`None` for the rules).
    pub fn of(kind: PlannerKind) -> Option<Variant> {
        Variant::ALL.into_iter().find(|v| v.kind() == kind)
    }

    /// The weights file (`weights/<config>/<net>.safetensors`).
    pub fn net(self) -> NetId {
        self.kind()
            .net()
            .expect("every variant is a learned planner")
    }

    /// The reward of a step.
    pub fn reward(self, r: &Rewards) -> f64 {
        let (acc, pc, hole) = (ALPHA * r.acc, BETA * (r.pcacc - 1.0), GAMMA * r.hole);
        match self.reward {
            RewardKind::Full => acc + pc + hole,
            RewardKind::NoHole => acc + pc,
            RewardKind::No3d => acc + hole,
            RewardKind::AccHole => acc + hole,
        }
    }
}

/// The bar's message: smoothed return and views, episodes/s and env steps/s, loss parts.
pub(crate) fn bar_message(s: &log::AgentState, parts: [f64; 3]) -> String {
    let secs = s.seconds.max(1e-9);
    format!(
        "return {:.3} views {:.1} | {:.2} ep/s {:.2} steps/s | loss {:.3} {:.3} {:.3}",
        s.returns.last().map_or(0.0, |r| r.1),
        s.views.last().map_or(0.0, |r| r.1),
        s.episodes as f64 / secs,
        s.env_steps as f64 / secs,
        parts[0],
        parts[1],
        parts[2]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_by_name_and_reward() {
        for v in Variant::ALL {
            assert_eq!(Variant::of(v.kind()), Some(v));
        }
        assert!(Variant::new(Algo::Dqn, RewardKind::NoHole).is_err());
        assert!(Variant::of(PlannerKind::Greedy).is_none());
        let r = Rewards {
            acc: -0.4,
            hole: -0.5,
            pcacc: 0.75,
            total: 0.0,
        };
        let full = Variant::new(Algo::A3c, RewardKind::Full)
            .unwrap()
            .reward(&r);
        assert!((full - (0.05 * -0.4 - 0.25 + 0.1 * -0.5)).abs() < 1e-12);
        assert!((full - crate::complete::reward::total(r.acc, r.pcacc, r.hole)).abs() < 1e-12);
        let no_hole = Variant::new(Algo::A3c, RewardKind::NoHole)
            .unwrap()
            .reward(&r);
        assert!((no_hole - (0.05 * -0.4 - 0.25)).abs() < 1e-12);
        let dqn = Variant::new(Algo::Dqn, RewardKind::Full)
            .unwrap()
            .reward(&r);
        assert!((dqn - (0.05 * -0.4 + 0.1 * -0.5)).abs() < 1e-12);
    }
}
