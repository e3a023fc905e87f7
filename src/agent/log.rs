//! What agent training leaves in `OUT/train_agent_<variant>/`: `episodes.csv` (one row per
//! finished episode: worker, scene, views, return, why it ended, env steps, seconds),
//! `state.json` (counters and the curves), `log.json` (the run's settings and last figures)
//! and `curves.png` (left: the return smoothed over episodes; right: views per episode,
//! smoothed).

use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// One finished episode.
#[derive(Clone, Debug)]
pub struct Finished {
    pub worker: usize,
    pub scene: String,
    pub views: usize,
    pub ret: f64,
    pub reason: crate::complete::StopReason,
}

/// What a training run (A3C or DQN) ends with.
pub struct Summary {
    pub state: AgentState,
    /// The trained (global / online) net's parameters.
    pub params: super::global::HostParams,
    pub interrupted: bool,
}

/// The counters and curves of a run (`state.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct AgentState {
    pub algo: String,
    pub variant: String,
    pub size: String,
    pub seed: u64,
    pub episodes: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub seconds: f64,
    /// Seconds spent stepping environments (all workers together).
    pub env_seconds: f64,
    /// (episode, smoothed return)
    pub returns: Vec<(u64, f64)>,
    /// (episode, smoothed views per episode)
    pub views: Vec<(u64, f64)>,
}

impl AgentState {
    /// Count a finished episode and append its row to `episodes.csv`.
    pub fn record(&mut self, dir: &Path, f: &Finished) -> Result<()> {
        self.episodes += 1;
        let smooth = |c: &[(u64, f64)], x: f64| c.last().map_or(x, |l| 0.95 * l.1 + 0.05 * x);
        let r = smooth(&self.returns, f.ret);
        let v = smooth(&self.views, f.views as f64);
        self.returns.push((self.episodes, r));
        self.views.push((self.episodes, v));
        let path = dir.join("episodes.csv");
        let new = !path.is_file();
        let mut csv = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        if new {
            writeln!(
                csv,
                "episode,worker,scene,views,return,reason,env_steps,seconds"
            )?;
        }
        writeln!(
            csv,
            "{},{},{},{},{:.6},\"{}\",{},{:.2}",
            self.episodes,
            f.worker,
            f.scene,
            f.views,
            f.ret,
            f.reason.to_string().replace('"', "'"),
            self.env_steps,
            self.seconds
        )?;
        Ok(())
    }

    /// Keep the rows of `episodes.csv` a checkpoint knows (a resumed run rewrites the rest).
    pub fn truncate_csv(&self, dir: &Path) -> Result<()> {
        let path = dir.join("episodes.csv");
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(());
        };
        let keep: Vec<&str> = text.lines().take(1 + self.episodes as usize).collect();
        crate::atomic::write(&path, (keep.join("\n") + "\n").as_bytes())
    }

    /// `state.json`, `log.json` (with `settings`) and `curves.png`.
    pub fn write(&self, dir: &Path, settings: serde_json::Value) -> Result<()> {
        crate::atomic::write(
            &dir.join("state.json"),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )?;
        let log = serde_json::json!({
            "algo": self.algo, "variant": self.variant, "size": self.size, "seed": self.seed,
            "episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates,
            "seconds": self.seconds,
            "episodes_per_s": self.episodes as f64 / self.seconds.max(1e-9),
            "env_steps_per_s": self.env_steps as f64 / self.seconds.max(1e-9),
            "env_seconds_per_step": self.env_seconds / (self.env_steps.max(1) as f64),
            "smoothed_return": self.returns.last().map(|r| r.1),
            "smoothed_views": self.views.last().map(|r| r.1),
            "settings": settings,
        });
        crate::atomic::write(
            &dir.join("log.json"),
            serde_json::to_string_pretty(&log)?.as_bytes(),
        )?;
        // the trainer's two-panel plot: return on the left, views per episode on the right
        let views: Vec<_> = self
            .views
            .iter()
            .map(|&(e, v)| (e, vec![("views".to_string(), v)]))
            .collect();
        crate::plot::curves::plot(&dir.join("curves.png"), &self.returns, &views)
    }
}
