//! `cssc benchmark`: the seed's Tables 1 and 2 rebuilt on a `cssc dataset` split, with pictures.
//! (Not `cssc bench`, the shader microbenchmarks of [`crate::bench`].)
//!
//! How it works: every row of [`ROWS`] is one way of completing a scene (the input alone, the
//! completed volume alone, classical stages, learned stages under each planner, with and without
//! the given label image, and the ceiling rows of [`oracle`], which read the ground truth). Each (scene, row) runs in-process through [`crate::complete`] and is
//! scored by [`crate::eval`] against the scene's `gt.ply`; its cloud and figures are written to
//! `OUT/scenes/<scene>/<row>/` (`completed.ply`, then `result.json` last, which marks it done, so
//! an interrupted benchmark resumes). Rows whose parts do not exist in this build (a planner, a
//! weights file) are listed as missing with the reason. [`tables`] averages the results into
//! `table1` / `table2` (`.md`, `.csv`), [`pictures`] draws `plot_views.png` and a turntable strip
//! per scene, [`pages`] writes `index.html` (the tables, the plot, per scene its strip and
//! links) and per scene a viewer page of the input, each row's completion and the ground truth.

pub mod oracle;
pub mod pages;
pub mod pictures;
pub mod tables;

use crate::complete::config::Config;
use crate::complete::learned::{self, LearnedVolume};
use crate::complete::planner::PlannerKind;
use crate::complete::stages::{GivenLabels, GuidedInpaint, StageChoice, Stages};
use crate::complete::{self, Input, RunOptions};
use crate::eval::{self, Backend, Metrics};
use crate::formats::ply;
use crate::gpu::GpuContext;
use crate::nets::weights::Weights;
use crate::nets::NetId;
use crate::scene::dataset::SceneInput;
use crate::{atomic, cloud::PointCloud};
use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a row completes a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowKind {
    /// The back-projected input `P0`.
    Input,
    /// The learned volume rendered at the planner's views and back-projected into the holes
    /// (depth and labels from `Dc`, `Sc` only), like the seed's SSCNet row.
    VolumeOnly,
    /// Rule-based stages.
    Classical,
    /// Learned stages.
    Learned,
    /// The planner rows' stages guided by the ground-truth volume ([`oracle::TrueVolume`]).
    OracleVolume,
    /// The planner rows' volume, with perfect 2-D inpainting ([`oracle::OracleInpaint`]); it
    /// spends the view budget (no area test).
    OracleInpaint,
    /// The ground truth seen from `v0` and the 20 action views ([`oracle::ceiling`]).
    Ceiling,
}

/// One row of the tables.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub name: &'static str,
    pub kind: RowKind,
    /// The planner of every row but `input`.
    pub planner: Option<PlannerKind>,
    /// Whether the given label image is used (else the segmentation net labels the input).
    pub labels: bool,
    pub what: &'static str,
}

const fn row(
    name: &'static str,
    kind: RowKind,
    planner: Option<PlannerKind>,
    labels: bool,
    what: &'static str,
) -> Row {
    Row {
        name,
        kind,
        planner,
        labels,
        what,
    }
}

/// Every row, in table order.
pub const ROWS: [Row; 18] = [
    row(
        "input",
        RowKind::Input,
        None,
        true,
        "the back-projected input P0",
    ),
    row(
        "volume-only",
        RowKind::VolumeOnly,
        Some(PlannerKind::Greedy),
        true,
        "learned volume rendered at the greedy views, holes filled from Dc, Sc only",
    ),
    row(
        "classical",
        RowKind::Classical,
        Some(PlannerKind::Greedy),
        true,
        "rule-based stages, greedy views",
    ),
    row(
        "u5",
        RowKind::Learned,
        Some(PlannerKind::U5),
        true,
        "learned stages, 5 uniform views",
    ),
    row(
        "u10",
        RowKind::Learned,
        Some(PlannerKind::U10),
        true,
        "learned stages, 10 uniform views",
    ),
    row(
        "u20",
        RowKind::Learned,
        Some(PlannerKind::U20),
        true,
        "learned stages, all 20 views",
    ),
    row(
        "random",
        RowKind::Learned,
        Some(PlannerKind::Random),
        true,
        "learned stages, random views",
    ),
    row(
        "greedy",
        RowKind::Learned,
        Some(PlannerKind::Greedy),
        true,
        "learned stages, most holes first",
    ),
    row(
        "dqn",
        RowKind::Learned,
        Some(PlannerKind::Dqn),
        true,
        "learned stages, DQN agent",
    ),
    row(
        "a3c",
        RowKind::Learned,
        Some(PlannerKind::A3c),
        true,
        "learned stages, A3C agent",
    ),
    row(
        "oracle-volume",
        RowKind::OracleVolume,
        Some(PlannerKind::Greedy),
        true,
        "learned 2-D stages guided by the ground-truth volume, greedy views",
    ),
    row(
        "oracle-inpaint",
        RowKind::OracleInpaint,
        Some(PlannerKind::Greedy),
        true,
        "holes filled from the ground truth splatted at each view (perfect 2-D inpainting), greedy views",
    ),
    row(
        "ceiling",
        RowKind::Ceiling,
        None,
        true,
        "the ground truth seen from v0 and all 20 action views",
    ),
    row(
        "a3c-no-hole",
        RowKind::Learned,
        Some(PlannerKind::A3cNoHole),
        true,
        "A3C trained without R_hole",
    ),
    row(
        "a3c-no-3d",
        RowKind::Learned,
        Some(PlannerKind::A3cNo3d),
        true,
        "A3C trained without R_pcacc",
    ),
    row(
        "classical-no-label",
        RowKind::Classical,
        Some(PlannerKind::Greedy),
        false,
        "rule-based stages, labels from the seg net",
    ),
    row(
        "greedy-no-label",
        RowKind::Learned,
        Some(PlannerKind::Greedy),
        false,
        "learned stages, greedy, labels from the seg net",
    ),
    row(
        "a3c-no-label",
        RowKind::Learned,
        Some(PlannerKind::A3c),
        false,
        "learned stages, A3C, labels from the seg net",
    ),
];

/// `--rows` takes the rows by name.
impl clap::ValueEnum for Row {
    fn value_variants<'a>() -> &'a [Self] {
        &ROWS
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name).help(self.what))
    }
}

/// What the benchmark runs on and with.
pub struct Setup<'a> {
    pub ctx: &'a GpuContext,
    pub config: Config,
    pub weights: Weights,
    /// The stages of the planner rows (`u5` ... `a3c`, `*-no-label` but `classical-no-label`):
    /// learned (the seed's) or classical.
    pub planner_stages: StageChoice,
    /// Mixed with each scene's name into the random row's generator (`--seed`).
    pub seed: u64,
}

impl Setup<'_> {
    /// Why `row` cannot run with these weights, if it cannot.
    pub fn missing(&self, row: &Row) -> Option<String> {
        let kind = match (row.kind, self.planner_stages) {
            (RowKind::Learned | RowKind::OracleVolume | RowKind::OracleInpaint, c) => match c {
                StageChoice::Classical => RowKind::Classical,
                StageChoice::Learned => RowKind::Learned,
            },
            (k, _) => k,
        };
        let inpainting = [NetId::InpaintLabel, NetId::InpaintDepth, NetId::InpaintRgb];
        let mut need: Vec<NetId> = match kind {
            RowKind::Input | RowKind::Classical | RowKind::Ceiling => vec![],
            RowKind::VolumeOnly => vec![NetId::Volume],
            RowKind::Learned => [NetId::Volume].into_iter().chain(inpainting).collect(),
            RowKind::OracleVolume | RowKind::OracleInpaint => unreachable!("mapped above"),
        };
        if !row.labels && !matches!(kind, RowKind::Input | RowKind::Ceiling) {
            need.insert(0, NetId::Seg);
        }
        need.extend(row.planner.and_then(PlannerKind::net));
        let absent: Vec<&str> = need
            .into_iter()
            .filter(|&n| !self.weights.has(n))
            .map(NetId::file_stem)
            .collect();
        (!absent.is_empty()).then(|| {
            format!(
                "no {} weights in {}",
                absent.join(", "),
                self.weights.dir.display()
            )
        })
    }

    fn stages(&self, row: &Row, loaded: &Loaded) -> Result<Stages> {
        let (inp, gt) = (&loaded.input, &loaded.gt);
        let labels = row.labels.then(|| inp.label.clone());
        let planner_stages = || {
            learned::stages(
                self.ctx,
                Some(self.planner_stages),
                &self.weights,
                labels.clone(),
            )
        };
        Ok(match row.kind {
            RowKind::Input | RowKind::Ceiling => {
                unreachable!("the {} row runs no stages", row.name)
            }
            RowKind::VolumeOnly => Stages {
                segmenter: Box::new(GivenLabels(labels)),
                volume: Box::new(LearnedVolume::load(self.ctx, &self.weights)?),
                inpainter: Box::new(GuidedInpaint {
                    confident_mass: 0.0,
                    ..Default::default()
                }),
                weights: Some(self.weights.dir.display().to_string()),
            },
            RowKind::Classical => learned::stages(
                self.ctx,
                Some(StageChoice::Classical),
                &self.weights,
                labels,
            )?,
            RowKind::Learned => planner_stages()?,
            RowKind::OracleVolume => Stages {
                volume: Box::new(oracle::TrueVolume { gt: gt.clone() }),
                ..planner_stages()?
            },
            RowKind::OracleInpaint => Stages {
                inpainter: Box::new(oracle::OracleInpaint::new(self.ctx, gt)?),
                ..planner_stages()?
            },
        })
    }
}

/// One finished (scene, row).
#[derive(Clone, Debug)]
pub struct RowResult {
    pub metrics: Metrics,
    pub views: usize,
    pub seconds: f64,
}

/// The folder of (scene, row).
pub fn row_dir(out: &Path, scene: &str, row: &str) -> PathBuf {
    out.join("scenes").join(scene).join(row)
}

/// The result of (scene, row) if it is finished.
pub fn load_result(out: &Path, scene: &str, row: &str) -> Result<Option<RowResult>> {
    let p = row_dir(out, scene, row).join("result.json");
    if !p.is_file() {
        return Ok(None);
    }
    let v: Value = serde_json::from_slice(&std::fs::read(&p)?)
        .with_context(|| format!("{}: not JSON", p.display()))?;
    Ok(Some(RowResult {
        metrics: Metrics::from_json(&v["metrics"])
            .with_context(|| format!("{}: metrics", p.display()))?,
        views: v["views"].as_u64().unwrap_or(0) as usize,
        seconds: v["seconds"].as_f64().unwrap_or(0.0),
    }))
}

/// A scene's input (with `P0`) and ground truth, read once for all its rows and its strip.
pub struct Loaded {
    pub input: SceneInput,
    pub gt: PointCloud,
}

impl Loaded {
    pub fn read(s: &Setup, dir: &Path) -> Result<Self> {
        Ok(Loaded {
            input: SceneInput::read(s.ctx, dir, s.config.far)?,
            gt: ply::read(&dir.join("gt.ply"))?,
        })
    }

    /// The scene in `slot`, read into it on first use.
    pub fn once<'a>(slot: &'a mut Option<Loaded>, s: &Setup, dir: &Path) -> Result<&'a Loaded> {
        if slot.is_none() {
            *slot = Some(Loaded::read(s, dir)?);
        }
        Ok(slot.as_ref().expect("filled above"))
    }
}

/// Complete the loaded scene by `row`, score it and write its folder.
pub fn run_row(
    s: &Setup,
    out: &Path,
    scene: &str,
    loaded: &Loaded,
    row: &Row,
) -> Result<RowResult> {
    let Loaded { input: inp, gt } = loaded;
    let t = Instant::now();
    type Done = (PointCloud, usize, String, Vec<usize>, Vec<usize>);
    let (cloud, views, stop, chosen, added): Done = match row.kind {
        RowKind::Input => (inp.p0.clone(), 0, "the input alone".into(), vec![], vec![]),
        RowKind::Ceiling => {
            let (action, _) = complete::views(&s.config, &inp.p0, &inp.camera)?;
            let c = oracle::ceiling(s.ctx, gt, &inp.camera, &action, s.config.far)?;
            let all: Vec<usize> = (1..=action.len()).collect();
            let n = action.len();
            (
                c,
                n,
                "the ground truth seen from every view".into(),
                all,
                vec![],
            )
        }
        _ => {
            let stages = s.stages(row, loaded)?;
            // the oracle's fills do not follow Vc, against which the area test counts holes:
            // it spends the budget (no area test, no planner stop)
            let config = Config {
                stop_ratio: if row.kind == RowKind::OracleInpaint {
                    0.0
                } else {
                    s.config.stop_ratio
                },
                ..s.config.clone()
            };
            // the random row draws its views per scene (a generator seeded by the scene's
            // name and --seed: the same draw every run, a different one in each scene)
            let seed = crate::train::data::fnv(scene.as_bytes()) ^ s.seed;
            let kind = row.planner.expect("every row but the input has a planner");
            let mut plan = crate::method::planner(s.ctx, kind, seed, &s.weights)?;
            if row.kind == RowKind::OracleInpaint {
                plan = Box::new(oracle::SpendBudget(plan));
            }
            let c = complete::complete(
                s.ctx,
                &Input {
                    rgb: inp.rgb.clone(),
                    depth: inp.depth.clone(),
                    camera: inp.camera,
                },
                &stages,
                plan.as_mut(),
                &RunOptions {
                    config: &config,
                    max_views: s.config.max_views,
                    ground_truth: None,
                    keep_images: false,
                },
                |_| {},
            )?;
            let chosen = c.steps.iter().map(|r| r.view + 1).collect();
            let added = c.steps.iter().map(|r| r.points_added).collect();
            (
                c.cloud,
                c.steps.len(),
                c.stop_reason.to_string(),
                chosen,
                added,
            )
        }
    };
    let seconds = t.elapsed().as_secs_f64();
    let metrics = eval::evaluate(&cloud, gt, None, Backend::fastest(s.ctx))
        .with_context(|| format!("{scene} / {}: evaluating", row.name))?;
    let d = row_dir(out, scene, row.name);
    atomic::ensure_dir(&d)?;
    ply::write(&d.join("completed.ply"), &cloud)?;
    let v = json!({
        "scene": scene,
        "row": row.name,
        "what": row.what,
        "views": views,
        "chosen_views": chosen,
        "points_added": added,
        "stop_reason": stop,
        "seconds": seconds,
        "metrics": metrics.to_json(),
    });
    atomic::write(
        &d.join("result.json"),
        serde_json::to_string_pretty(&v)?.as_bytes(),
    )?;
    Ok(RowResult {
        metrics,
        views,
        seconds,
    })
}

/// Which scenes of a dataset folder the benchmark runs on.
pub fn scenes_of(
    data: &Path,
    test_split: bool,
    size: crate::nets::Size,
) -> Result<Vec<(String, PathBuf)>> {
    let list: Vec<(String, PathBuf)> = if test_split {
        let ds = crate::train::data::Dataset::open(data, size)?;
        ds.split(crate::train::data::Split::Test)
            .into_iter()
            .map(|i| (ds.scenes[i].name.clone(), ds.scenes[i].dir.clone()))
            .collect()
    } else {
        crate::scene::dataset::built_scenes(data)?
    };
    if list.is_empty() {
        bail!(
            "{}: no scene folders (with scene.json); build them with `cssc dataset`",
            data.display()
        );
    }
    Ok(list)
}

/// Run `rows` on `scenes` (finished pairs are kept), then write the tables, the per-stage
/// table, `plot_views.png` and the strips; `progress(done, total, what)` after each pair.
pub fn run(
    s: &Setup,
    scenes: &[(String, PathBuf)],
    rows: &[Row],
    out: &Path,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Vec<tables::RowSummary>> {
    atomic::ensure_dir(out)?;
    let mut sums: Vec<tables::RowSummary> = rows
        .iter()
        .map(|r| tables::RowSummary {
            row: *r,
            missing: s.missing(r),
            results: vec![],
            failed: vec![],
        })
        .collect();
    let total = scenes.len() * sums.iter().filter(|r| r.missing.is_none()).count();
    // The strips show the first of these rows that can run.
    let main = ["a3c", "greedy", "u10", "u20", "u5", "classical"]
        .iter()
        .find(|m| {
            sums.iter()
                .any(|r| r.row.name == **m && r.missing.is_none())
        })
        .copied();
    let mut done = 0;
    for (name, dir) in scenes {
        let mut loaded: Option<Loaded> = None;
        for sum in sums.iter_mut().filter(|r| r.missing.is_none()) {
            let result = match load_result(out, name, sum.row.name) {
                Ok(Some(r)) => Ok(r),
                Ok(None) => Loaded::once(&mut loaded, s, dir)
                    .and_then(|l| run_row(s, out, name, l, &sum.row)),
                Err(e) => Err(e),
            };
            match result {
                Ok(r) => sum.results.push((name.clone(), r)),
                Err(e) => {
                    let why = format!("{e:#}").replace('\n', " ");
                    let d = row_dir(out, name, sum.row.name);
                    atomic::ensure_dir(&d)?;
                    atomic::write(&d.join("error.txt"), format!("{why}\n").as_bytes())?;
                    sum.failed.push((name.clone(), why));
                }
            }
            done += 1;
            progress(done, total, &format!("{name} / {}", sum.row.name));
        }
        if let Some(main) = main {
            let d = row_dir(out, name, main);
            if d.join("result.json").is_file() {
                let l = Loaded::once(&mut loaded, s, dir)?;
                let completed = ply::read(&d.join("completed.ply"))?;
                pictures::scene_strip(
                    s.ctx,
                    &out.join("scenes").join(name).join("strip.png"),
                    name,
                    &l.input.p0,
                    &completed,
                    main,
                    &l.gt,
                    l.input.camera.position(),
                )?;
            }
        }
        let finished: Vec<&str> = sums
            .iter()
            .filter(|r| r.results.iter().any(|(n, _)| n == name))
            .map(|r| r.row.name)
            .collect();
        if !finished.is_empty() {
            let l = Loaded::once(&mut loaded, s, dir)?;
            pages::scene_page(out, name, l, &finished, main)?;
        }
    }
    let n = scenes.len();
    atomic::write(
        &out.join("table1.csv"),
        tables::table1_csv(&sums).as_bytes(),
    )?;
    atomic::write(
        &out.join("table1.md"),
        tables::table1_md(&sums, n).as_bytes(),
    )?;
    atomic::write(
        &out.join("table2.csv"),
        tables::table2_csv(&sums).as_bytes(),
    )?;
    atomic::write(
        &out.join("table2.md"),
        tables::table2_md(&sums, n).as_bytes(),
    )?;
    let eval_json = s.weights.dir.join("eval.json");
    let stages = match std::fs::read(&eval_json) {
        Ok(b) => {
            let v: Value = serde_json::from_slice(&b)
                .with_context(|| format!("{}: not JSON", eval_json.display()))?;
            tables::stages_md(&v, &eval_json.display().to_string())
        }
        Err(_) => format!(
            "No per-stage evaluation: {} is missing (run `cssc train eval`).\n",
            eval_json.display()
        ),
    };
    atomic::write(&out.join("table_stages.md"), stages.as_bytes())?;
    pictures::plot_views(&out.join("plot_views.png"), &sums)?;
    pages::index(out, s, scenes, &sums)?;
    let summary = json!({
        "scenes": scenes.iter().map(|s| &s.0).collect::<Vec<_>>(),
        "config": s.config.size.name(),
        "max_views": s.config.max_views,
        "weights": s.weights.dir.display().to_string(),
        "rows": sums.iter().map(|r| json!({
            "row": r.row.name, "what": r.row.what, "missing": r.missing,
            "scenes": r.results.len(), "failed": r.failed.len(),
        })).collect::<Vec<_>>(),
    });
    atomic::write(
        &out.join("benchmark.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(sums)
}
