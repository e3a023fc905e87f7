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

use crate::complete::reward::{Rewards, ALPHA, BETA, GAMMA};
use anyhow::{bail, Result};

/// The learning algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    A3c,
    Dqn,
}

/// Which reward the agent learns from: the seed's `R_total` or its ablations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RewardKind {
    /// `R_total = a R_acc + b (R_pcacc - 1) + g R_hole`.
    Full,
    /// Without `R_hole`.
    NoHole,
    /// Without `R_pcacc` (the 3-D term).
    No3d,
    /// `a R_acc + g R_hole` only: the seed's DQN baseline.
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

    /// The variant `--algo` and `--reward` name (`full`, `no-hole`, `no-3d`; DQN takes only
    /// its own reward).
    pub fn new(algo: &str, reward: &str) -> Result<Variant> {
        let reward = match reward {
            "full" => RewardKind::Full,
            "no-hole" => RewardKind::NoHole,
            "no-3d" => RewardKind::No3d,
            _ => bail!("unknown --reward {reward:?}: use full, no-hole or no-3d"),
        };
        match algo {
            "a3c" => Ok(Variant {
                algo: Algo::A3c,
                reward,
            }),
            "dqn" if reward == RewardKind::Full => Ok(Variant {
                algo: Algo::Dqn,
                reward: RewardKind::AccHole,
            }),
            "dqn" => bail!("the DQN baseline learns from R_acc and R_hole only (the seed's); --reward is for a3c"),
            _ => bail!("unknown --algo {algo:?}: use a3c or dqn"),
        }
    }

    /// The planner name of `cssc complete --planner` and of the benchmark rows.
    pub fn planner_name(self) -> &'static str {
        match (self.algo, self.reward) {
            (Algo::Dqn, _) => "dqn",
            (Algo::A3c, RewardKind::NoHole) => "a3c-no-hole",
            (Algo::A3c, RewardKind::No3d) => "a3c-no-3d",
            (Algo::A3c, _) => "a3c",
        }
    }

    pub fn by_planner(name: &str) -> Option<Variant> {
        let name = name.to_ascii_lowercase();
        Variant::ALL.into_iter().find(|v| v.planner_name() == name)
    }

    /// The weights file's name (`weights/<config>/<name>.safetensors`).
    pub fn weights_name(self) -> &'static str {
        match self.planner_name() {
            "dqn" => "agent_dqn",
            "a3c-no-hole" => "agent_a3c_no_hole",
            "a3c-no-3d" => "agent_a3c_no_3d",
            _ => "agent_a3c",
        }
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

/// The progress bar over episodes (`None` when progress is not shown).
pub(crate) fn log_bar(
    show: bool,
    episodes: u64,
    at: u64,
    what: &str,
) -> Option<indicatif::ProgressBar> {
    let b = crate::train::bar(episodes, what, show)?;
    b.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    b.set_position(at);
    b.reset_eta();
    Some(b)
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
            assert_eq!(Variant::by_planner(v.planner_name()), Some(v));
        }
        assert!(Variant::new("dqn", "no-hole").is_err());
        assert!(Variant::by_planner("greedy").is_none());
        let r = Rewards {
            acc: -0.4,
            hole: -0.5,
            pcacc: 0.75,
            total: 0.0,
        };
        let full = Variant::new("a3c", "full").unwrap().reward(&r);
        assert!((full - (0.05 * -0.4 - 0.25 + 0.1 * -0.5)).abs() < 1e-12);
        assert!((full - crate::complete::reward::total(r.acc, r.pcacc, r.hole)).abs() < 1e-12);
        let no_hole = Variant::new("a3c", "no-hole").unwrap().reward(&r);
        assert!((no_hole - (0.05 * -0.4 - 0.25)).abs() < 1e-12);
        let dqn = Variant::new("dqn", "full").unwrap().reward(&r);
        assert!((dqn - (0.05 * -0.4 + 0.1 * -0.5)).abs() < 1e-12);
    }
}
