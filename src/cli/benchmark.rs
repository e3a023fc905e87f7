//! `cssc benchmark` (the seed's tables on a dataset split, with pictures) and `cssc view` (a
//! turntable strip of any cloud).

use anyhow::{bail, Result};
use cssc::benchmark::{self, Row, Setup};
use cssc::camera::Camera;
use cssc::complete::config::Config;
use cssc::complete::stages::StageChoice;
use cssc::formats::ply;
use cssc::gpu::GpuContext;
use cssc::nets::weights::Weights;
use cssc::nets::Size;
use cssc::render::turntable;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchmarkArgs {
    /// A `cssc dataset` folder.
    #[arg(long, required_unless_present = "list_rows")]
    data: Option<PathBuf>,
    /// Output folder: tables, plot, per scene and row the completed cloud and its figures.
    #[arg(short, long, required_unless_present = "list_rows")]
    out: Option<PathBuf>,
    /// Comma-separated rows (default: all; see --list-rows).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    rows: Option<Vec<Row>>,
    /// Only the first N scenes.
    #[arg(long)]
    scenes: Option<usize>,
    /// Which scenes of --data.
    #[arg(long, value_enum, default_value_t = Scenes::All)]
    split: Scenes,
    /// Keep the finished (scene, row) pairs of a previous run in OUT and do the rest.
    #[arg(long)]
    resume: bool,
    /// The sizes (default: tiny on a CPU adapter, else paper).
    #[arg(long, value_enum)]
    config: Option<Size>,
    /// Weights folder of the learned rows (default: the shipped weights/<config>).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Stages of the planner rows (u5 ... a3c and the learned *-no-label rows).
    #[arg(long, value_enum, default_value_t = StageChoice::Learned)]
    planner_stages: StageChoice,
    /// The random row's draw: its views in each scene come from a generator seeded by the
    /// scene's name and this.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The view budget of every row (default: the config's; at most the 20 action views).
    #[arg(long)]
    max_views: Option<usize>,
    /// Print the rows and exit.
    #[arg(long)]
    list_rows: bool,
}

/// `--split`: the scenes a benchmark runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Scenes {
    /// Every scene of --data.
    All,
    /// The test split `cssc train` keeps apart.
    Test,
}

pub fn run(a: BenchmarkArgs) -> Result<()> {
    if a.list_rows {
        for r in benchmark::ROWS {
            println!("{:<20} {}", r.name, r.what);
        }
        return Ok(());
    }
    let (Some(data), Some(out)) = (&a.data, &a.out) else {
        bail!("give --data DIR and -o OUT");
    };
    let rows = a.rows.clone().unwrap_or_else(|| benchmark::ROWS.to_vec());
    let test_split = a.split == Scenes::Test;
    let non_empty = out.is_dir() && std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some());
    if non_empty && !a.resume {
        bail!(
            "{}: exists and is not empty; pass --resume to continue it, or choose another -o",
            out.display()
        );
    }
    let ctx = GpuContext::shared()?;
    let mut config = Config::given_or_for(a.config, ctx.is_cpu());
    if let Some(n) = a.max_views {
        if n == 0 || n > cssc::camera::NUM_ACTIONS {
            bail!(
                "--max-views {n}: the budget is 1 to {} views",
                cssc::camera::NUM_ACTIONS
            );
        }
        config.max_views = n;
    }
    let size = config.size;
    let weights = Weights::in_dir_or_shipped(a.weights.as_deref(), size);
    let mut scenes = benchmark::scenes_of(data, test_split, size)?;
    if let Some(n) = a.scenes {
        if n == 0 {
            bail!("--scenes must be at least 1");
        }
        scenes.truncate(n);
    }
    let setup = Setup {
        ctx,
        config,
        weights,
        planner_stages: a.planner_stages,
        seed: a.seed,
    };
    for r in &rows {
        if let Some(why) = setup.missing(r) {
            eprintln!("row {}: missing ({why})", r.name);
        }
    }
    let t0 = Instant::now();
    let runnable = rows.iter().filter(|r| setup.missing(r).is_none()).count();
    use std::io::IsTerminal;
    let bar = cssc::runloop::bar(
        (scenes.len() * runnable) as u64,
        "benchmark",
        std::io::stderr().is_terminal(),
    );
    if let Some(b) = &bar {
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} scene x row, ETA {eta} {msg}",
            )
            .expect("a valid template"),
        );
    }
    let sums = benchmark::run(&setup, &scenes, &rows, out, |k, n, what| match &bar {
        Some(b) => {
            b.set_position(k as u64);
            b.set_message(what.to_string());
        }
        None => eprintln!("[{k}/{n}] {what}"),
    })?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    print!(
        "{}",
        cssc::benchmark::tables::table1_md(&sums, scenes.len())
    );
    for s in &sums {
        for (scene, why) in &s.failed {
            eprintln!("row {} failed on {scene}: {why}", s.row.name);
        }
    }
    println!(
        "\ntables, plot_views.png and per-scene strips in {} ({:.1} s)",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct ViewArgs {
    /// Point clouds (PLY), one row of the strip each, all seen from the same cameras (around
    /// all of them).
    #[arg(required = true, num_args = 1..)]
    clouds: Vec<PathBuf>,
    /// Output PNG: 8 tiles side by side per cloud, titled.
    #[arg(short, long, required_unless_present = "html")]
    out: Option<PathBuf>,
    /// Also (or instead) a self-contained HTML page with the clouds in a 3-D viewer.
    #[arg(long)]
    html: Option<PathBuf>,
    /// A title above the strip.
    #[arg(long)]
    title: Option<String>,
    /// What the points' colours show: their colour, their label, or their source (grey where
    /// observed, a hue per step where filled; a completed.ply carries it).
    #[arg(long, value_enum, default_value_t = ColorBy::Rgb)]
    color: ColorBy,
    /// Put azimuth 0 on this camera's side (e.g. the input camera.json).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Tile width and height in pixels.
    #[arg(long, default_value = "240x180")]
    tile: String,
}

/// `cssc view --color`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ColorBy {
    Rgb,
    Label,
    Source,
}

/// The colours `by` gives the cloud read from `path`.
fn recolor(cloud: &mut cssc::cloud::PointCloud, by: ColorBy, path: &std::path::Path) -> Result<()> {
    match by {
        ColorBy::Rgb => {}
        ColorBy::Label => {
            if !cloud.has_labels {
                bail!("{}: the cloud has no label property", path.display());
            }
            cloud.colors = cloud
                .labels
                .iter()
                .map(|&l| cssc::labels::color(l))
                .collect();
        }
        ColorBy::Source => {
            if !cloud.has_sources() {
                bail!(
                    "{}: the cloud has no source property (cssc complete's completed.ply has)",
                    path.display()
                );
            }
            let steps = cloud.source.iter().copied().max().unwrap_or(0).max(1) as f32;
            cloud.colors = cloud
                .source
                .iter()
                .map(|&s| {
                    if s == 0 {
                        [158, 158, 158]
                    } else {
                        hue(0.8 * (s as f32 - 1.0) / (steps - 1.0).max(1.0))
                    }
                })
                .collect();
        }
    }
    Ok(())
}

/// A saturated colour of hue `h` in [0, 1) (the viewer page's step colours).
fn hue(h: f32) -> [u8; 3] {
    [0.0f32, 4.0, 2.0].map(|o| {
        let v = (((h * 6.0 + o) % 6.0) - 3.0).abs() - 1.0;
        (255.0 * v.clamp(0.0, 1.0)).round() as u8
    })
}

pub fn view(a: ViewArgs) -> Result<()> {
    let (w, h) = a
        .tile
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|&(w, h)| (8..=2048).contains(&w) && (8..=2048).contains(&h))
        .ok_or_else(|| anyhow::anyhow!("--tile {:?}: expected WxH, 8..=2048 each", a.tile))?;
    let clouds: Vec<_> = a
        .clouds
        .iter()
        .map(|p| {
            let mut c = ply::read(p)?;
            recolor(&mut c, a.color, p)?;
            Ok(c)
        })
        .collect::<Result<_>>()?;
    let front = a
        .camera
        .as_deref()
        .map(Camera::load)
        .transpose()?
        .map(|c| c.position());
    let ctx = GpuContext::shared()?;
    // the cameras look at all the clouds together
    let all = cssc::cloud::PointCloud {
        positions: clouds
            .iter()
            .flat_map(|c| c.positions.iter().copied())
            .collect(),
        ..Default::default()
    };
    let names: Vec<String> = a
        .clouds
        .iter()
        .map(|p| {
            p.file_name()
                .map_or(String::new(), |n| n.to_string_lossy().to_string())
        })
        .collect();
    let points: usize = clouds.iter().map(|c| c.len()).sum();
    if let Some(out) = &a.out {
        let cams = turntable::cameras(&all, front, w, h).map_err(|e| {
            let names: Vec<String> = a.clouds.iter().map(|p| p.display().to_string()).collect();
            anyhow::anyhow!("{}: {e}", names.join(", "))
        })?;
        let refs: Vec<&cssc::cloud::PointCloud> = clouds.iter().collect();
        let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let strip = turntable::strip(ctx, &refs, &name_refs, a.title.as_deref(), &cams)?;
        strip.save(out)?;
        println!(
            "{} clouds, {points} points from {} azimuths in {}",
            clouds.len(),
            turntable::AZIMUTHS,
            out.display()
        );
    }
    if let Some(path) = &a.html {
        let mut page = cssc::html::Viewer::new(a.title.clone().unwrap_or_else(|| names.join(", ")));
        for (cloud, name) in clouds.iter().zip(&names) {
            page.layers.push(cssc::html::Layer {
                name: name.clone(),
                cloud,
                source: cloud.has_sources().then(|| cloud.source.clone()),
                visible: true,
            });
        }
        if let Some(c) = &a.camera {
            page.views.push(cssc::html::View {
                name: "camera".into(),
                camera: Camera::load(c)?,
                input: true,
            });
        }
        page.write(path)?;
        println!("{points} points in the viewer page {}", path.display());
    }
    Ok(())
}
