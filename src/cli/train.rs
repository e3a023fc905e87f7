//! `cssc train STAGE --data DIR -o WEIGHTS_DIR`: caches, the stage's training, the manifest;
//! `cssc train eval --data DIR --weights DIR`: the per-stage table on the test split.

use anyhow::{bail, Context, Result};
use cssc::agent::{Algo, RewardKind};
use cssc::complete::learned::LearnedVolume;
use cssc::complete::stages::StageChoice;
use cssc::gpu::GpuContext;
use cssc::nets::volume::{VolumeConfig, VolumeNet};
use cssc::nets::weights::Weights;
use cssc::nets::{NetId, Size};
use cssc::nn::checkpoint;
use cssc::nn::module::Module;
use cssc::runloop::bar;
use cssc::train::data::{fnv, Dataset, Split};
use cssc::train::inpaint::InpaintStage;
use cssc::train::joint::JointStage;
use cssc::train::stages::{calibrate_empty, Calibration, Common, SegStage, VolumeStage};
use cssc::train::trainer::{self, Options, Stage, Summary};
use cssc::train::{eval, StageKind};
use serde_json::json;
use std::path::{Path, PathBuf};

/// What `cssc train` trains: a stage's nets (by the stage's name), the agent, or `eval` (the
/// per-stage table of the test split).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Target {
    Stage(StageKind),
    Agent,
    Eval,
}

impl clap::ValueEnum for Target {
    fn value_variants<'a>() -> &'a [Self] {
        static ALL: std::sync::OnceLock<Vec<Target>> = std::sync::OnceLock::new();
        ALL.get_or_init(|| {
            StageKind::ALL
                .into_iter()
                .map(Target::Stage)
                .chain([Target::Agent, Target::Eval])
                .collect()
        })
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        let (name, help) = match self {
            Target::Stage(k) => (k.name(), k.what()),
            Target::Agent => ("agent", "the view-planning agent (--algo)"),
            Target::Eval => ("eval", "the per-stage table of the test split"),
        };
        Some(clap::builder::PossibleValue::new(name).help(help))
    }
}

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(value_enum)]
    pub(super) stage: Target,
    /// A `cssc dataset` folder (built at this --config's view resolution).
    #[arg(long)]
    pub(super) data: PathBuf,
    /// Weights folder: trained nets are written here, fixed ones read from here.
    #[arg(short, long, default_value = "weights/tiny")]
    pub(super) out: PathBuf,
    /// The nets' size (`paper` wants a GPU).
    #[arg(long, value_enum, default_value_t = Size::Tiny)]
    pub(super) config: Size,
    /// Total steps (a resumed run continues to this count).
    #[arg(long)]
    pub(super) steps: Option<u64>,
    /// Continue the run in OUT/train_<stage>/ where it stopped.
    #[arg(long)]
    pub(super) resume: bool,
    #[arg(long, default_value_t = 0)]
    pub(super) seed: u64,
    /// Crops (scenes for the volume) per step.
    #[arg(long)]
    pub(super) batch: Option<usize>,
    #[arg(long)]
    pub(super) lr: Option<f32>,
    /// Validate every N steps.
    #[arg(long, default_value_t = 100)]
    pub(super) val_every: u64,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = 100)]
    pub(super) ckpt_every: u64,
    /// eval: also run `cssc complete` end to end on this many test scenes.
    #[arg(long, default_value_t = 0)]
    pub(super) end_to_end: usize,
    /// Plain output, no progress bars.
    #[arg(long)]
    pub(super) no_progress: bool,
    /// agent: the learning algorithm.
    #[arg(long, value_enum, default_value_t = Algo::A3c)]
    pub(super) algo: Algo,
    /// agent: the reward (R_total, or an ablation of it); a3c only.
    #[arg(long, value_enum, default_value_t = RewardKind::Full)]
    pub(super) reward: RewardKind,
    /// agent: episodes to train (a resumed run continues to this count).
    #[arg(long, default_value_t = 600)]
    pub(super) episodes: u64,
    /// agent: A3C's local workers.
    #[arg(long, default_value_t = 3)]
    pub(super) workers: usize,
    /// agent: the stages of the environment (default: learned where every stage's weights
    /// file is in --out, else classical, as `cssc complete` chooses).
    #[arg(long, value_enum)]
    pub(super) stages: Option<StageChoice>,
    /// agent: the view budget of an episode (default: the config's, as `cssc complete`; at
    /// most the 20 action views).
    #[arg(long)]
    pub(super) max_views: Option<usize>,
    /// agent: start the policy from this weights file (a shipped agent) instead of a fresh
    /// draw; the optimiser starts fresh.
    #[arg(long)]
    pub(super) init: Option<PathBuf>,
}

/// Steps, batch and learning rate a stage trains with unless told.
fn defaults(kind: StageKind) -> (u64, usize, f32) {
    match kind {
        StageKind::Seg => (2000, 4, 2e-3),
        StageKind::Volume => (1500, 1, 1e-3),
        StageKind::InpaintLabel => (2000, 4, 2e-3),
        StageKind::InpaintDepth => (2000, 4, 2e-3),
        StageKind::InpaintRgb => (1500, 4, 1e-3),
        StageKind::Joint => (300, 2, 2e-4),
    }
}

/// A tag of a weights file's content.
pub fn weights_tag(path: &Path) -> Result<String> {
    let b = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    Ok(format!("{:016x}", fnv(&b)))
}

/// The caches every stage reads, and the volume guidance where the stage needs it.
fn prepare(ctx: &GpuContext, ds: &Dataset, out: &Path, guide: bool, show: bool) -> Result<()> {
    let b = bar(ds.scenes.len() as u64, "caching scenes", show);
    ds.prepare(ctx, |k, _| {
        if let Some(b) = &b {
            b.set_position(k as u64)
        }
    })?;
    if let Some(b) = b {
        b.finish_and_clear();
    }
    if guide {
        let w = Weights {
            dir: out.to_path_buf(),
            size: ds.size,
        };
        let vol = LearnedVolume::load(ctx, &w)?;
        let tag = weights_tag(&w.path(NetId::Volume))?;
        let b = bar(ds.scenes.len() as u64, "projecting Vc", show);
        ds.prepare_guide(ctx, &vol, &tag, |k, _| {
            if let Some(b) = &b {
                b.set_position(k as u64)
            }
        })?;
        if let Some(b) = b {
            b.finish_and_clear();
        }
    }
    Ok(())
}

/// This process's command line as the manifest records it.
pub(super) fn command_line() -> String {
    std::iter::once("cssc".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `WEIGHTS/manifest.json` as it is (empty where there is none yet), and the seed the dataset
/// was generated with (null where `dataset.json` does not say).
pub(super) fn manifest_and_dataset_seed(
    out: &Path,
    ds: &Dataset,
) -> Result<(serde_json::Value, serde_json::Value)> {
    let m = match std::fs::read(out.join("manifest.json")) {
        Ok(b) => serde_json::from_slice(&b)?,
        Err(_) => json!({}),
    };
    let seed = std::fs::read(ds.root.join("dataset.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .map(|v| v["seed"].clone())
        .unwrap_or(serde_json::Value::Null);
    Ok((m, seed))
}

fn update_manifest(
    ctx: &GpuContext,
    o: &Options,
    ds: &Dataset,
    nets: &[NetId],
    s: &Summary,
    calibration: Option<Calibration>,
) -> Result<()> {
    let path = o.out.join("manifest.json");
    let (mut m, dataset_seed) = manifest_and_dataset_seed(&o.out, ds)?;
    for &net in nets {
        let key = net.file_stem();
        m[key] = json!({
            "file": net.file_name(),
            "stage": s.state.stage,
            "command": o.command,
            "dataset": {
                "path": ds.root.display().to_string(),
                "seed": dataset_seed,
                "scenes": ds.scenes.len(),
                "train": ds.split(Split::Train).len(),
                "val": ds.split(Split::Val).len(),
                "test": ds.split(Split::Test).len(),
            },
            "seed": o.seed,
            "steps": s.state.step,
            "wall_seconds": s.state.seconds,
            "batch": o.batch,
            "samples_per_second": s.samples_per_s.is_finite().then_some(s.samples_per_s),
            "device": format!("{} ({:?})", ctx.info.name, ctx.info.backend),
            "final_train_loss": s.state.train.last().map(|t| t.1),
            "final_validation": s.state.val.last().map(|v| v.1.iter().cloned().collect::<std::collections::BTreeMap<_, _>>()),
            "commit": env!("CSSC_COMMIT"),
        });
        if let (Some(c), NetId::Volume) = (calibration, net) {
            m[key]["empty_logit_calibration"] = json!({
                "shift": c.shift,
                "val_miou_before": c.miou.0,
                "val_miou_after": c.miou.1,
            });
        }
    }
    cssc::atomic::write(&path, serde_json::to_string_pretty(&m)?.as_bytes())
}

/// Shift the empty logit of the trained `OUT/volume.safetensors` by the validation split's
/// best shift ([`calibrate_empty`]); the resume checkpoint keeps the trained value, so a later
/// `--resume` continues the run unchanged and calibrates its own result again.
fn calibrate_volume(ctx: &GpuContext, o: &Options, ds: &Dataset) -> Result<Calibration> {
    let path = o.out.join(NetId::Volume.file_name());
    let net = VolumeNet::new(ctx, VolumeConfig::new(o.size), 0)?;
    let meta = checkpoint::load(ctx, &path, &net, &[], None)?;
    net.set_training(false);
    // a file calibrated before (a resume that had no step left) goes back to its trained value
    if let Some(old) = meta.get("empty_logit_shift") {
        net.shift_empty_logit(ctx, -old.parse::<f32>()?)?;
    }
    let c = calibrate_empty(ctx, &net, ds, &ds.split(Split::Val))?;
    net.shift_empty_logit(ctx, c.shift)?;
    let shift = c.shift.to_string();
    let mut meta: Vec<(&str, &str)> = meta
        .iter()
        .filter(|(k, _)| !["format", "empty_logit_shift"].contains(&k.as_str()))
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    meta.push(("empty_logit_shift", shift.as_str()));
    checkpoint::save(ctx, &path, &net, &meta, None)?;
    println!(
        "volume: empty logit shifted by {} (validation mIoU {:.4} -> {:.4})",
        c.shift, c.miou.0, c.miou.1
    );
    Ok(c)
}

fn run_stage<S: Stage>(ctx: &GpuContext, st: &S, o: &Options, ds: &Dataset) -> Result<()> {
    let s = trainer::train(ctx, st, o)?;
    let nets: Vec<NetId> = st.nets().iter().map(|n| n.0).collect();
    let calibration = if nets.contains(&NetId::Volume) && !s.interrupted {
        Some(calibrate_volume(ctx, o, ds)?)
    } else {
        None
    };
    update_manifest(ctx, o, ds, &nets, &s, calibration)?;
    if s.interrupted {
        bail!(
            "interrupted at step {} of {}: checkpoint written; `--resume` continues",
            s.state.step,
            o.steps
        );
    }
    let val = s.state.val.last().map_or(String::new(), |v| {
        v.1.iter()
            .map(|(k, x)| format!("{k} {x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    });
    println!(
        "{}: step {} of {}, loss {:.4}, validation {val}, {:.0} s ({:.2} samples/s, batch {}); weights in {}",
        s.state.stage,
        s.state.step,
        o.steps,
        s.last_loss,
        s.state.seconds,
        s.samples_per_s,
        o.batch,
        o.out.display()
    );
    Ok(())
}

pub fn run(a: TrainArgs) -> Result<()> {
    let size = a.config;
    let ctx = GpuContext::shared()?;
    let ds = Dataset::open(&a.data, size)?;
    let show = !a.no_progress;
    let kind = match a.stage {
        Target::Stage(k) => k,
        Target::Agent => return super::agent::run(ctx, &a, &ds, size),
        Target::Eval => {
            prepare(ctx, &ds, &a.out, true, show)?;
            let t = eval::run(ctx, &ds, &a.out, a.end_to_end, show)?;
            print!("{}", t.to_text());
            let p = a.out.join("eval.json");
            cssc::atomic::write(&p, serde_json::to_string_pretty(&t.to_json())?.as_bytes())?;
            println!("table in {}", p.display());
            return Ok(());
        }
    };
    let (steps, batch, lr) = defaults(kind);
    let batch = a.batch.unwrap_or(batch);
    let o = Options {
        data: a.data.clone(),
        out: if kind == StageKind::Joint {
            a.out.join("joint")
        } else {
            a.out.clone()
        },
        size,
        steps: a.steps.unwrap_or(steps),
        resume: a.resume,
        seed: a.seed,
        lr: a.lr.unwrap_or(lr),
        val_every: a.val_every.max(1),
        ckpt_every: a.ckpt_every.max(1),
        batch,
        progress: show,
        command: command_line(),
    };
    cssc::atomic::ensure_dir(&o.out)?;
    let guide = !matches!(kind, StageKind::Seg | StageKind::Volume);
    prepare(ctx, &ds, &a.out, guide, show)?;
    let c = Common::new(ds.clone(), batch)?;
    let fixed = Weights {
        dir: a.out.clone(),
        size,
    };
    match kind {
        StageKind::Seg => run_stage(ctx, &SegStage::new(ctx, c, a.seed)?, &o, &ds),
        StageKind::Volume => run_stage(ctx, &VolumeStage::new(ctx, c, a.seed)?, &o, &ds),
        StageKind::Joint => run_stage(ctx, &JointStage::new(ctx, c, &fixed)?, &o, &ds),
        _ => run_stage(
            ctx,
            &InpaintStage::new(ctx, kind, c, a.seed, &fixed)?,
            &o,
            &ds,
        ),
    }
}
