//! `cssc render`: ground-truth RGB, depth and labels of a scene at a camera (+ surface samples).

use anyhow::{bail, Context, Result};
use cssc::camera::Camera;
use cssc::formats::ply;
use cssc::gpu::GpuContext;
use cssc::labels;
use cssc::mesh::Mesh;
use cssc::render::raster::GpuMesh;
use cssc::scene::sh3f;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RenderArgs {
    /// A box-scene file (`scenes/*.json`), one mesh (`.obj` with its `.mtl` and textures,
    /// `.gltf`, `.glb`), or a Sweet Home 3D library (`.sh3f`) with `--entry`.
    scene: PathBuf,
    #[arg(long)]
    camera: PathBuf,
    #[arg(short, long)]
    out: PathBuf,
    /// Class of a single mesh: an id 0..=11 or a name (chair, table, ...).
    #[arg(long)]
    label: Option<String>,
    /// Also write points.ply: N area-weighted surface samples cut to the camera's frustum
    /// between 0.1 m and 6 m.
    #[arg(long)]
    points: Option<usize>,
    /// Entry of a Sweet Home 3D library (`.sh3f`), 1-based as in its catalog.
    #[arg(long)]
    entry: Option<usize>,
    /// Nothing beyond this depth (m).
    #[arg(long, default_value_t = 20.0)]
    far: f32,
}

pub fn run(a: RenderArgs) -> Result<()> {
    let cam = Camera::load(&a.camera)?;
    let what = a.scene.display().to_string();
    let ext = a
        .scene
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let mesh = match ext.as_str() {
        "json" => {
            let text = std::fs::read_to_string(&a.scene)
                .with_context(|| format!("{what}: cannot read"))?;
            let base = a.scene.parent().unwrap_or(std::path::Path::new("."));
            cssc::scene::room::scene_mesh(&text, base, &what)?
        }
        "obj" | "gltf" | "glb" => {
            let Some(l) = &a.label else {
                bail!("{what}: a single mesh needs --label ID|NAME")
            };
            let id = labels::parse(l).ok_or_else(|| {
                anyhow::anyhow!("--label {l:?} is not a class (0..=11 or a name)")
            })?;
            if ext == "obj" {
                Mesh::load_obj(&a.scene, id)?
            } else {
                Mesh::load_gltf(&a.scene, id)?
            }
        }
        "sh3f" => {
            let Some(n) = a.entry else {
                bail!("{what}: a Sweet Home 3D library needs --entry N (1-based)")
            };
            let entries = sh3f::catalog(&a.scene)?;
            let e = entries
                .iter()
                .find(|e| e.index == n)
                .ok_or_else(|| anyhow::anyhow!("{what}: no entry {n} (1..={})", entries.len()))?;
            eprintln!(
                "{} ({}), class {}, {:.2}x{:.2}x{:.2} m, by {}, license: {}",
                e.name,
                e.category,
                labels::NAMES[e.label as usize],
                e.size[0],
                e.size[1],
                e.size[2],
                e.creator,
                e.license
            );
            sh3f::load(e)?
        }
        _ => bail!(
            "{what}: expected a scene file (.json), a mesh (.obj, .gltf, .glb) or a library (.sh3f)"
        ),
    };
    let ctx = GpuContext::shared()?;
    let maps = GpuMesh::upload(ctx, &mesh)?.render(ctx, &cam, a.far)?;
    let samples = a
        .points
        .map(|n| mesh.sample_surface(n, 1).frustum_cut(&cam, 0.1, 6.0));
    super::images::write_maps(&a.out, &maps, false)?;
    if let Some(pts) = &samples {
        ply::write(&a.out.join("points.ply"), pts)?;
    }
    println!(
        "rendered {} triangles at {}x{}: {} pixels hit{}",
        mesh.triangles.len(),
        cam.width,
        cam.height,
        maps.depth.len() as u64 - maps.hole_count(),
        samples.map_or(String::new(), |p| format!(
            ", {} surface samples in the frustum",
            p.len()
        ))
    );
    Ok(())
}
