//! Procedural furniture made of boxes and cylinders (chairs, tables, beds, sofas, cabinets, TVs,
//! small objects, each with per-part colors) and a seeded random room generator in the spirit of
//! 3D-FUTURE: a room with walls, floor, ceiling, a door and windows, furniture standing on the floor,
//! large pieces against walls, nothing intersecting; pieces come from the procedural set and,
//! when libraries are given, from real Sweet Home 3D models.

use super::analytic::{AaBox, BoxScene};
use super::sh3f;
use crate::labels;
use crate::mesh::Mesh;
pub use crate::rng::Rng;
use anyhow::Result;
use glam::Vec3;

fn part(min: [f32; 3], max: [f32; 3], label: &str, color: [u8; 3]) -> AaBox {
    AaBox {
        min: Vec3::from(min),
        max: Vec3::from(max),
        label: labels::parse(label).unwrap(),
        color,
    }
}

fn shade(c: [u8; 3], f: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * f).round().clamp(0.0, 255.0) as u8)
}

/// Procedural pieces, built around the origin on the floor (y = 0), footprint centred.
pub const KINDS: [&str; 7] = [
    "chair",
    "table",
    "bed",
    "sofa",
    "furniture",
    "tvs",
    "objects",
];

/// One procedural piece as a mesh: the boxes of [`piece`], except that half the small objects
/// are cylinders (cups, vases, bins).
pub fn piece_mesh(kind: &str, rng: &mut Rng) -> Mesh {
    if kind == "objects" && rng.uniform() < 0.5 {
        let (r, h) = (rng.range(0.04, 0.15), rng.range(0.08, 0.5));
        let c = [
            rng.range(40.0, 230.0) as u8,
            rng.range(40.0, 230.0) as u8,
            rng.range(40.0, 230.0) as u8,
        ];
        return Mesh::cylinder(r, h, 24, labels::parse("objects").unwrap(), c);
    }
    BoxScene {
        boxes: piece(kind, rng),
    }
    .mesh()
}

/// One procedural piece of class `kind` with random proportions and colors.
pub fn piece(kind: &str, rng: &mut Rng) -> Vec<AaBox> {
    let c = [
        rng.range(40.0, 230.0) as u8,
        rng.range(40.0, 230.0) as u8,
        rng.range(40.0, 230.0) as u8,
    ];
    let leg = |x: f32, z: f32, t: f32, h: f32, l: &str| {
        part([x - t, 0.0, z - t], [x + t, h, z + t], l, shade(c, 0.6))
    };
    match kind {
        "chair" => {
            let (w, d, h) = (
                rng.range(0.4, 0.55),
                rng.range(0.4, 0.55),
                rng.range(0.42, 0.5),
            );
            let mut v: Vec<AaBox> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .iter()
                .map(|(sx, sz)| {
                    leg(
                        sx * (w / 2.0 - 0.03),
                        sz * (d / 2.0 - 0.03),
                        0.02,
                        h,
                        "chair",
                    )
                })
                .collect();
            v.push(part(
                [-w / 2.0, h, -d / 2.0],
                [w / 2.0, h + 0.05, d / 2.0],
                "chair",
                c,
            ));
            v.push(part(
                [-w / 2.0, h + 0.05, -d / 2.0],
                [w / 2.0, h + rng.range(0.35, 0.5), -d / 2.0 + 0.05],
                "chair",
                shade(c, 0.85),
            ));
            v
        }
        "table" => {
            let (w, d, h) = (
                rng.range(0.8, 1.6),
                rng.range(0.6, 1.0),
                rng.range(0.7, 0.78),
            );
            let mut v: Vec<AaBox> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .iter()
                .map(|(sx, sz)| {
                    leg(
                        sx * (w / 2.0 - 0.05),
                        sz * (d / 2.0 - 0.05),
                        0.03,
                        h - 0.04,
                        "table",
                    )
                })
                .collect();
            v.push(part(
                [-w / 2.0, h - 0.04, -d / 2.0],
                [w / 2.0, h, d / 2.0],
                "table",
                c,
            ));
            v
        }
        "bed" => {
            let (w, d) = (rng.range(0.9, 1.8), rng.range(1.9, 2.1));
            vec![
                part(
                    [-w / 2.0, 0.0, -d / 2.0],
                    [w / 2.0, 0.3, d / 2.0],
                    "bed",
                    shade(c, 0.7),
                ),
                part(
                    [-w / 2.0 + 0.03, 0.3, -d / 2.0 + 0.03],
                    [w / 2.0 - 0.03, 0.5, d / 2.0 - 0.03],
                    "bed",
                    [235, 235, 225],
                ),
                part(
                    [-w / 2.0, 0.0, -d / 2.0],
                    [w / 2.0, 0.9, -d / 2.0 + 0.06],
                    "bed",
                    c,
                ),
            ]
        }
        "sofa" => {
            let (w, d) = (rng.range(1.4, 2.2), rng.range(0.8, 0.95));
            vec![
                part(
                    [-w / 2.0, 0.0, -d / 2.0],
                    [w / 2.0, 0.42, d / 2.0],
                    "sofa",
                    c,
                ),
                part(
                    [-w / 2.0, 0.42, -d / 2.0],
                    [w / 2.0, 0.85, -d / 2.0 + 0.2],
                    "sofa",
                    shade(c, 0.8),
                ),
                part(
                    [-w / 2.0, 0.42, -d / 2.0 + 0.2],
                    [-w / 2.0 + 0.18, 0.62, d / 2.0],
                    "sofa",
                    shade(c, 0.9),
                ),
                part(
                    [w / 2.0 - 0.18, 0.42, -d / 2.0 + 0.2],
                    [w / 2.0, 0.62, d / 2.0],
                    "sofa",
                    shade(c, 0.9),
                ),
            ]
        }
        "furniture" => {
            let (w, d, h) = (
                rng.range(0.6, 1.6),
                rng.range(0.35, 0.6),
                rng.range(0.8, 2.1),
            );
            vec![
                part(
                    [-w / 2.0, 0.0, -d / 2.0],
                    [w / 2.0, h, d / 2.0],
                    "furniture",
                    c,
                ),
                part(
                    [-0.02, h * 0.4, d / 2.0],
                    [0.02, h * 0.6, d / 2.0 + 0.02],
                    "furniture",
                    shade(c, 0.5),
                ),
            ]
        }
        "tvs" => {
            let (w, h) = (rng.range(0.8, 1.3), rng.range(0.5, 0.8));
            vec![
                part(
                    [-w / 2.0 - 0.1, 0.0, -0.22],
                    [w / 2.0 + 0.1, 0.5, 0.22],
                    "furniture",
                    shade(c, 0.8),
                ),
                part(
                    [-w / 2.0, 0.5, -0.04],
                    [w / 2.0, 0.5 + h, 0.04],
                    "tvs",
                    [20, 20, 25],
                ),
            ]
        }
        _ => {
            let s = rng.range(0.1, 0.35);
            vec![part(
                [-s / 2.0, 0.0, -s / 2.0],
                [s / 2.0, s * rng.range(0.8, 2.0), s / 2.0],
                "objects",
                c,
            )]
        }
    }
}

/// One placed object of a scene file: a procedural piece (`procedural` + `seed`), a Sweet Home 3D
/// entry (`library` + `entry`) or a mesh file (`mesh` + `label`), turned by `turns` quarter turns
/// about +Y, then moved by `translation`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub procedural: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<std::path::PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entry: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<std::path::PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    #[serde(default)]
    pub turns: u32,
    pub translation: [f32; 3],
}

/// The untransformed mesh of `spec` (paths relative to `base`), its class, source and license.
pub fn object_mesh(
    spec: &ObjectSpec,
    base: &std::path::Path,
) -> Result<(Mesh, u8, String, String)> {
    if let Some(kind) = &spec.procedural {
        if !KINDS.contains(&kind.as_str()) {
            anyhow::bail!("unknown procedural piece {kind:?} (one of {KINDS:?})");
        }
        let mesh = piece_mesh(kind, &mut Rng::new(spec.seed.unwrap_or(0)));
        return Ok((
            mesh,
            labels::parse(kind).unwrap(),
            format!("procedural {kind}"),
            "project's own".into(),
        ));
    }
    if let Some(lib) = &spec.library {
        let lib = base.join(lib);
        let n = spec
            .entry
            .ok_or_else(|| anyhow::anyhow!("{}: an object needs \"entry\"", lib.display()))?;
        let entries = sh3f::catalog(&lib)?;
        let e = entries
            .iter()
            .find(|e| e.index == n)
            .ok_or_else(|| anyhow::anyhow!("{}: no entry {n}", lib.display()))?;
        return Ok((
            sh3f::load(e)?,
            e.label,
            format!("{}#{} {}", lib.display(), e.index, e.name),
            e.license.clone(),
        ));
    }
    if let Some(m) = &spec.mesh {
        let path = base.join(m);
        let l = spec
            .label
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("{}: a mesh object needs \"label\"", path.display()))?;
        let id = labels::parse(l)
            .ok_or_else(|| anyhow::anyhow!("{}: unknown class {l:?}", path.display()))?;
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let mesh = if ext == "obj" {
            Mesh::load_obj(&path, id)?
        } else {
            Mesh::load_gltf(&path, id)?
        };
        return Ok((
            mesh,
            id,
            path.display().to_string(),
            "as given with the mesh".into(),
        ));
    }
    anyhow::bail!("an object needs \"procedural\", \"library\" or \"mesh\"")
}

/// Turn `m` by `turns` quarter turns about +Y.
pub fn turn(m: &mut Mesh, turns: u32) {
    for p in &mut m.positions {
        for _ in 0..turns % 4 {
            *p = [p[2], p[1], -p[0]];
        }
    }
}

/// Move `m` by `t`.
pub fn translate(m: &mut Mesh, t: Vec3) {
    for p in &mut m.positions {
        *p = (Vec3::from(*p) + t).to_array();
    }
}

/// A generated room: its mesh and what was placed (class, source, license).
pub struct Room {
    /// The walls, floor, ceiling and windows.
    pub shell: Vec<AaBox>,
    /// Everything placed, as a scene file would list it.
    pub specs: Vec<ObjectSpec>,
    pub mesh: Mesh,
    /// Floor-plan extent: x in [0, size.x], z in [0, size.z], height size.y.
    pub size: Vec3,
    pub objects: Vec<Placed>,
}

#[derive(Clone, Debug)]
pub struct Placed {
    pub label: u8,
    pub source: String,
    pub license: String,
    /// World-space bounds.
    pub min: Vec3,
    pub max: Vec3,
}

fn overlaps(a: (Vec3, Vec3), b: (Vec3, Vec3)) -> bool {
    a.0.x < b.1.x && b.0.x < a.1.x && a.0.z < b.1.z && b.0.z < a.1.z
}

impl Room {
    /// The room as a scene file (boxes for the shell, objects for the rest) with `camera`.
    pub fn to_scene_json(&self, camera: Option<(Vec3, Vec3)>) -> serde_json::Value {
        let boxes: Vec<serde_json::Value> = self
            .shell
            .iter()
            .map(|b| serde_json::json!({"min": b.min.to_array(), "max": b.max.to_array(), "label": labels::NAMES[b.label as usize], "color": b.color}))
            .collect();
        let mut v =
            serde_json::json!({"name": "generated room", "boxes": boxes, "objects": self.specs});
        if let Some((eye, target)) = camera {
            v["camera"] = serde_json::json!({"eye": eye.to_array(), "target": target.to_array()});
        }
        v
    }
}

/// The mesh of a scene file: its boxes, then every object built, turned and moved (paths relative
/// to `base`). Errors name `what`.
pub fn scene_mesh(text: &str, base: &std::path::Path, what: &str) -> Result<Mesh> {
    use anyhow::Context;
    #[derive(serde::Deserialize)]
    struct File {
        #[serde(default)]
        objects: Vec<ObjectSpec>,
    }
    let boxes = BoxScene::boxes_from_json(text, what)?;
    let f: File =
        serde_json::from_str(text).with_context(|| format!("{what}: invalid scene JSON"))?;
    let mut mesh = BoxScene { boxes }.mesh();
    for (i, spec) in f.objects.iter().enumerate() {
        let (mut m, ..) = object_mesh(spec, base).with_context(|| format!("{what}: object {i}"))?;
        turn(&mut m, spec.turns);
        translate(&mut m, Vec3::from(spec.translation));
        mesh.extend(&m);
    }
    mesh.validate(what)?;
    Ok(mesh)
}

/// Where input cameras stand (`cssc dataset` puts the eye at 0.3-0.7 of the width, 0.2-0.5 m
/// from the wall z = size.z): no object is placed there, so no input view starts inside one.
pub fn camera_zone(size: Vec3) -> (Vec3, Vec3) {
    (
        Vec3::new(0.25 * size.x, 0.0, size.z - 0.9),
        Vec3::new(0.75 * size.x, size.y, size.z),
    )
}

/// Share of the pieces drawn from the real models when a library is given.
pub const REAL_SHARE: f32 = 0.75;

/// Generate room `seed`; `library` entries (real models), when given, are drawn for about
/// [`REAL_SHARE`] of the pieces (procedural boxes and cylinders for the rest).
pub fn generate(seed: u64, library: &[sh3f::Entry]) -> Result<Room> {
    let mut rng = Rng::new(seed);
    let size = Vec3::new(
        rng.range(3.5, 6.0),
        rng.range(2.5, 3.0),
        rng.range(3.5, 6.5),
    );
    let wall_c = [
        rng.range(170.0, 240.0) as u8,
        rng.range(170.0, 240.0) as u8,
        rng.range(160.0, 230.0) as u8,
    ];
    let mut shell = vec![
        part([0.0, 0.0, 0.0], size.to_array(), "wall", wall_c),
        part(
            [0.0, -0.005, 0.0],
            [size.x, 0.001, size.z],
            "floor",
            [
                rng.range(90.0, 180.0) as u8,
                rng.range(60.0, 130.0) as u8,
                50,
            ],
        ),
        part(
            [0.0, size.y - 0.001, 0.0],
            [size.x, size.y + 0.005, size.z],
            "ceiling",
            [240, 240, 240],
        ),
    ];
    // A door (class wall, like Sweet Home 3D doors) inset on the wall x = size.x.
    let dz = rng.range(0.3, size.z - 1.2);
    shell.push(part(
        [size.x - 0.01, 0.0, dz],
        [size.x, 2.05, dz + 0.9],
        "wall",
        [120, 80, 50],
    ));
    // One to three windows, inset on the walls z = 0 and x = 0.
    for _ in 0..(1 + (rng.uniform() * 2.99) as usize) {
        let (w, h, y) = (
            rng.range(0.8, 1.6),
            rng.range(0.9, 1.4),
            rng.range(0.8, 1.1),
        );
        if rng.uniform() < 0.5 {
            let x = rng.range(0.3, size.x - w - 0.3);
            shell.push(part(
                [x, y, 0.0],
                [x + w, y + h, 0.01],
                "window",
                [140, 190, 240],
            ));
        } else {
            let z = rng.range(0.3, size.z - w - 0.3);
            shell.push(part(
                [0.0, y, z],
                [0.01, y + h, z + w],
                "window",
                [140, 190, 240],
            ));
        }
    }
    let mut mesh = BoxScene {
        boxes: shell.clone(),
    }
    .mesh();
    let mut specs: Vec<ObjectSpec> = Vec::new();
    let mut objects: Vec<Placed> = Vec::new();
    let count = 4 + (rng.uniform() * 6.0) as usize;
    for k in 0..count * 8 {
        if objects.len() >= count {
            break;
        }
        let mut spec = if !library.is_empty() && rng.uniform() < REAL_SHARE {
            let e = rng.pick(library);
            ObjectSpec {
                procedural: None,
                seed: None,
                library: Some(e.library.clone()),
                entry: Some(e.index),
                mesh: None,
                label: None,
                turns: 0,
                translation: [0.0; 3],
            }
        } else {
            let kind = *rng.pick(&KINDS);
            let seed = (rng.uniform() * 16_777_216.0) as u64 ^ (k as u64) << 24;
            ObjectSpec {
                procedural: Some(kind.to_string()),
                seed: Some(seed),
                library: None,
                entry: None,
                mesh: None,
                label: None,
                turns: 0,
                translation: [0.0; 3],
            }
        };
        let Ok((mut piece_mesh, label, source, license)) =
            object_mesh(&spec, std::path::Path::new(""))
        else {
            continue;
        };
        // Footprint, random quarter turn, then a spot: big pieces against a wall.
        spec.turns = (rng.uniform() * 4.0) as u32;
        turn(&mut piece_mesh, spec.turns);
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for p in &piece_mesh.positions {
            lo = lo.min(Vec3::from(*p));
            hi = hi.max(Vec3::from(*p));
        }
        let ext = hi - lo;
        if ext.x > size.x - 0.2 || ext.z > size.z - 0.2 || ext.y > size.y - 0.1 {
            continue;
        }
        let against_wall = ext.x.max(ext.z) > 0.7 && rng.uniform() < 0.8;
        let (mut x, mut z) = (
            rng.range(0.05, size.x - ext.x - 0.05),
            rng.range(0.05, size.z - ext.z - 0.05),
        );
        if against_wall {
            match (rng.uniform() * 4.0) as u32 {
                0 => x = 0.02,
                1 => x = size.x - ext.x - 0.02,
                2 => z = 0.02,
                _ => z = size.z - ext.z - 0.02,
            }
        }
        let offset = Vec3::new(x, 0.0, z) - Vec3::new(lo.x, lo.y, lo.z);
        let bounds = (lo + offset, hi + offset);
        // Keep a 5 cm gap to everything placed so far, and the camera zone free.
        let grown = (bounds.0 - Vec3::splat(0.05), bounds.1 + Vec3::splat(0.05));
        if objects.iter().any(|o| overlaps(grown, (o.min, o.max)))
            || overlaps(grown, camera_zone(size))
        {
            continue;
        }
        translate(&mut piece_mesh, offset);
        spec.translation = offset.to_array();
        specs.push(spec);
        mesh.extend(&piece_mesh);
        objects.push(Placed {
            label,
            source,
            license,
            min: bounds.0,
            max: bounds.1,
        });
    }
    Ok(Room {
        shell,
        specs,
        mesh,
        size,
        objects,
    })
}
