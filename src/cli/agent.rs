//! `cssc train agent --algo a3c|dqn --data DIR -o WEIGHTS_DIR [--episodes N] [--reward R]
//! [--resume] [--max-views N] [--init FILE]`: the view-planning agent on the train split's scenes, its weights file and
//! manifest entry.

use super::train::TrainArgs;
use anyhow::{bail, Result};
use cssc::agent::env::CompletionEnv;
use cssc::agent::global::HostParams;
use cssc::agent::log::AgentState;
use cssc::agent::{a3c, dqn, Algo, Variant};
use cssc::complete::config::Config;
use cssc::complete::stages::StageChoice;
use cssc::gpu::GpuContext;
use cssc::nets::planner_net::{PlannerConfig, PlannerNet};
use cssc::nets::weights::Weights;
use cssc::nets::{NetId, Size};
use cssc::nn::checkpoint;
use cssc::train::data::{Dataset, Split};
use serde_json::json;
use std::path::PathBuf;

pub fn run(ctx: &GpuContext, a: &TrainArgs, ds: &Dataset, size: Size) -> Result<()> {
    let variant = Variant::new(a.algo, a.reward)?;
    let cfg = Config::of(size);
    let weights = Weights {
        dir: a.out.clone(),
        size,
    };
    let choice = StageChoice::resolve(a.stages, &weights.missing());
    let train: Vec<PathBuf> = ds
        .split(Split::Train)
        .into_iter()
        .map(|i| ds.scenes[i].dir.clone())
        .collect();
    if train.is_empty() {
        bail!("{}: no scene in the train split", ds.root.display());
    }
    let net_cfg = PlannerConfig::new(size);
    if net_cfg.resolution != cfg.area_size as usize {
        bail!(
            "the {} planner net takes {0}x{0} views but the config's action views are {1}x{1}",
            net_cfg.resolution,
            cfg.area_size
        );
    }
    let name = variant.net();
    let dir = a.out.join(format!("train_{name}"));
    cssc::atomic::ensure_dir(&dir)?;
    let command = super::train::command_line();
    // the weights file is written from the host parameters through a net on this device
    let out_net = PlannerNet::new(ctx, net_cfg.clone(), variant.algo == Algo::Dqn, a.seed)?;
    let path = weights.path(name);
    let init = match &a.init {
        Some(f) => {
            checkpoint::load(ctx, f, &out_net, &size.meta(name), None)?;
            eprintln!("starting the policy from {}", f.display());
            Some(HostParams::read(ctx, &out_net)?)
        }
        None => None,
    };
    let max_views = a.max_views.unwrap_or(cfg.max_views);
    if max_views == 0 {
        bail!("--max-views 0: an episode needs at least one view");
    }
    let mut save = |p: &HostParams, s: &AgentState| -> Result<()> {
        p.write(ctx, &out_net)?;
        let (ep, steps) = (s.episodes.to_string(), s.env_steps.to_string());
        let seed = a.seed.to_string();
        let mut meta = size.meta(name).to_vec();
        meta.extend([
            ("stage", "agent"),
            ("episodes", ep.as_str()),
            ("env_steps", steps.as_str()),
            ("seed", seed.as_str()),
        ]);
        checkpoint::save(ctx, &path, &out_net, &meta, None)
    };
    let env = |w: usize, workers: usize| -> Result<CompletionEnv> {
        // each worker plays its own share of the scenes (and caches only those)
        let mine: Vec<PathBuf> = train.iter().skip(w).step_by(workers).cloned().collect();
        CompletionEnv::new(
            cfg.clone(),
            choice,
            weights.clone(),
            variant,
            if mine.is_empty() { train.clone() } else { mine },
            max_views,
        )
    };
    eprintln!(
        "training {} ({}) on {} train scenes of {}, environment: {} stages, config {}",
        variant.kind().name(),
        name,
        train.len(),
        ds.root.display(),
        choice.name(),
        size.name()
    );
    let (state, interrupted) = match variant.algo {
        Algo::A3c => {
            let mut o = a3c::Options::new(
                dir.clone(),
                variant.kind().name(),
                size.name(),
                a.episodes,
                a.seed,
            );
            o.workers = a.workers.max(1);
            o.resume = a.resume;
            o.progress = !a.no_progress;
            o.init = init.clone();
            if let Some(lr) = a.lr {
                o.lr = lr;
            }
            let workers = o.workers;
            let s = a3c::train(|w| env(w, workers), &net_cfg, &o, &mut save)?;
            (s.state, s.interrupted)
        }
        Algo::Dqn => {
            let mut o = dqn::Options::new(dir.clone(), size.name(), a.episodes, a.seed);
            o.resume = a.resume;
            o.init = init.clone();
            o.progress = !a.no_progress;
            if let Some(lr) = a.lr {
                o.lr = lr;
            }
            if let Some(b) = a.batch {
                o.batch = b;
            }
            let s = dqn::train(env(0, 1)?, &net_cfg, &o, &mut save)?;
            (s.state, s.interrupted)
        }
    };
    manifest(ctx, a, ds, name, choice, &command, &state)?;
    if interrupted {
        bail!(
            "interrupted at episode {} of {}: checkpoint written; `--resume` continues",
            state.episodes,
            a.episodes
        );
    }
    println!(
        "{}: {} episodes, {} env steps in {:.0} s ({:.2} episodes/s, {:.2} env steps/s, {:.3} s per env step), smoothed return {:.3}, views {:.2}; weights in {}",
        variant.kind().name(),
        state.episodes,
        state.env_steps,
        state.seconds,
        state.episodes as f64 / state.seconds.max(1e-9),
        state.env_steps as f64 / state.seconds.max(1e-9),
        state.env_seconds / state.env_steps.max(1) as f64,
        state.returns.last().map_or(0.0, |r| r.1),
        state.views.last().map_or(0.0, |r| r.1),
        path.display()
    );
    Ok(())
}

fn manifest(
    ctx: &GpuContext,
    a: &TrainArgs,
    ds: &Dataset,
    name: NetId,
    choice: StageChoice,
    command: &str,
    s: &AgentState,
) -> Result<()> {
    let path = a.out.join("manifest.json");
    let (mut m, dataset_seed) = super::train::manifest_and_dataset_seed(&a.out, ds)?;
    m[name.file_stem()] = json!({
        "file": name.file_name(),
        "stage": "agent",
        "algo": s.algo,
        "command": command,
        "dataset": {
            "path": ds.root.display().to_string(),
            "seed": dataset_seed,
            "scenes": ds.scenes.len(),
            "train": ds.split(Split::Train).len(),
        },
        "environment_stages": choice.name(),
        "max_views": a.max_views.unwrap_or(Config::of(a.config).max_views),
        "init": a.init.as_ref().map(|p| p.display().to_string()),
        "seed": a.seed,
        "episodes": s.episodes,
        "env_steps": s.env_steps,
        "updates": s.updates,
        "wall_seconds": s.seconds,
        "env_seconds_per_step": s.env_seconds / s.env_steps.max(1) as f64,
        "device": format!("{} ({:?})", ctx.info.name, ctx.info.backend),
        "final_smoothed_return": s.returns.last().map(|r| r.1),
        "final_smoothed_views": s.views.last().map(|r| r.1),
        "commit": env!("CSSC_COMMIT"),
    });
    cssc::atomic::write(&path, serde_json::to_string_pretty(&m)?.as_bytes())
}
