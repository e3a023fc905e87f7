//! Triangle meshes with a label per triangle, per-vertex colors and optional textures: built
//! by scenes (`BoxScene::mesh`), loaded from OBJ + MTL (diffuse color `Kd`, diffuse texture `map_Kd`), or
//! from glTF 2.0 (`.gltf`/`.glb`, node transforms, base color factor and texture).

use anyhow::{bail, Context, Result};
use std::path::Path;

/// A diffuse material: a color, or a texture (row-major RGBA8 texels packed r | g << 8 | ...).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub color: [u8; 3],
    pub texture: Option<Texture>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<u32>,
}

/// A labeled triangle mesh in world coordinates (meters).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub triangles: Vec<[u32; 3]>,
    pub tri_material: Vec<u32>,
    pub tri_label: Vec<u8>,
    pub materials: Vec<Material>,
}

impl Mesh {
    /// Check indices, coordinates and sizes; `what` names the source in errors.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.triangles.is_empty() {
            bail!("{what}: the mesh has no triangles");
        }
        let n = self.positions.len();
        if self.colors.len() != n || self.uvs.len() != n {
            bail!("{what}: per-vertex colors / uvs do not match the {n} vertices");
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            bail!("{what}: vertex {i} has a non-finite coordinate");
        }
        if let Some((t, tri)) = self
            .triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as usize >= n))
        {
            bail!(
                "{what}: triangle {t} uses vertex {:?} but there are {n} vertices",
                tri
            );
        }
        if self
            .tri_material
            .iter()
            .any(|&m| m as usize >= self.materials.len())
        {
            bail!("{what}: a triangle uses a material that does not exist");
        }
        Ok(())
    }

    /// Append `other`, renumbering its vertices and materials.
    pub fn extend(&mut self, other: &Mesh) {
        let (v0, m0) = (self.positions.len() as u32, self.materials.len() as u32);
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        self.uvs.extend_from_slice(&other.uvs);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + v0)));
        self.tri_material
            .extend(other.tri_material.iter().map(|m| m + m0));
        self.tri_label.extend_from_slice(&other.tri_label);
        self.materials.extend_from_slice(&other.materials);
    }

    /// A closed cylinder of `radius` and `height` standing on y = 0 around the y axis, `segments`
    /// sides, one color and label.
    pub fn cylinder(radius: f32, height: f32, segments: u32, label: u8, color: [u8; 3]) -> Mesh {
        let mut m = Mesh {
            materials: vec![Material {
                color,
                texture: None,
            }],
            ..Default::default()
        };
        let seg = segments.max(3);
        let ring = |y: f32, m: &mut Mesh| -> u32 {
            let start = m.positions.len() as u32;
            for k in 0..seg {
                let a = k as f32 / seg as f32 * std::f32::consts::TAU;
                m.positions.push([radius * a.cos(), y, radius * a.sin()]);
            }
            start
        };
        let (b, t) = (ring(0.0, &mut m), ring(height, &mut m));
        m.positions.push([0.0, 0.0, 0.0]);
        m.positions.push([0.0, height, 0.0]);
        let (cb, ct) = (m.positions.len() as u32 - 2, m.positions.len() as u32 - 1);
        for k in 0..seg {
            let n = (k + 1) % seg;
            for tri in [
                [b + k, b + n, t + n],
                [b + k, t + n, t + k],
                [cb, b + n, b + k],
                [ct, t + k, t + n],
            ] {
                m.triangles.push(tri);
                m.tri_material.push(0);
                m.tri_label.push(label);
            }
        }
        m.colors = vec![color; m.positions.len()];
        m.uvs = vec![[0.0, 0.0]; m.positions.len()];
        m
    }

    /// A mesh from `tobj` models and materials (`Kd` colors, `map_Kd` textures through
    /// `texture`, vertex colors when the OBJ has them), every triangle labeled `label`. A
    /// texture that `texture` cannot give (`None`) leaves its material with the `Kd` color.
    pub fn from_tobj(
        models: &[tobj::Model],
        mats: &[tobj::Material],
        label: u8,
        mut texture: impl FnMut(&str) -> Option<Texture>,
    ) -> Result<Mesh> {
        let mut m = Mesh::default();
        let mut cache: std::collections::HashMap<String, Option<Texture>> = Default::default();
        for mt in mats {
            let kd = mt.diffuse.unwrap_or([0.8, 0.8, 0.8]);
            let color = kd.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8);
            let tex = match &mt.diffuse_texture {
                Some(t) if !t.is_empty() => {
                    cache.entry(t.clone()).or_insert_with(|| texture(t)).clone()
                }
                _ => None,
            };
            m.materials.push(Material {
                color,
                texture: tex,
            });
        }
        let default_mat = m.materials.len() as u32;
        m.materials.push(Material {
            color: [200, 200, 200],
            texture: None,
        });
        for model in models {
            let mesh = &model.mesh;
            let v0 = m.positions.len() as u32;
            let mat = mesh
                .material_id
                .filter(|&i| i < mats.len())
                .map_or(default_mat, |i| i as u32);
            let color = m.materials[mat as usize].color;
            let nv = mesh.positions.len() / 3;
            for i in 0..nv {
                m.positions.push([
                    mesh.positions[3 * i],
                    mesh.positions[3 * i + 1],
                    mesh.positions[3 * i + 2],
                ]);
                let c = if mesh.vertex_color.len() == mesh.positions.len() {
                    [0, 1, 2].map(|k| {
                        (mesh.vertex_color[3 * i + k] * 255.0)
                            .round()
                            .clamp(0.0, 255.0) as u8
                    })
                } else {
                    color
                };
                m.colors.push(c);
                m.uvs.push(if mesh.texcoords.len() >= 2 * nv {
                    [mesh.texcoords[2 * i], mesh.texcoords[2 * i + 1]]
                } else {
                    [0.0, 0.0]
                });
            }
            for t in mesh.indices.chunks(3).filter(|t| t.len() == 3) {
                m.triangles.push([v0 + t[0], v0 + t[1], v0 + t[2]]);
                m.tri_material.push(mat);
                m.tri_label.push(label);
            }
        }
        Ok(m)
    }

    /// Load an OBJ (+ MTL and its diffuse textures) with every triangle labeled `label`.
    pub fn load_obj(path: &Path, label: u8) -> Result<Mesh> {
        guard(&path.display().to_string(), || {
            Self::load_obj_unguarded(path, label)
        })
    }

    fn load_obj_unguarded(path: &Path, label: u8) -> Result<Mesh> {
        let what = path.display().to_string();
        let opts = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let (models, mats) =
            tobj::load_obj(path, &opts).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let m = Self::from_tobj(&models, &mats.unwrap_or_default(), label, |t| {
            let found = find_texture(dir, t);
            let result = match &found {
                Some(p) => load_texture(p),
                None => Err(anyhow::anyhow!(
                    "not found (looked for {t:?} and {:?} beside the model)",
                    file_name_of(t)
                )),
            };
            result
                .map_err(|e| {
                    crate::warn(&format!(
                        "{what}: texture {t:?}: {e:#}; using the material's Kd color"
                    ))
                })
                .ok()
        })
        .with_context(|| what.clone())?;
        m.validate(&what)?;
        Ok(m)
    }
}

impl Mesh {
    /// The color of triangle `t` at barycentric weights `w`: its material's texture (nearest
    /// texel, repeat, OBJ's upward v) or the interpolated vertex colors, like `shaders/raster.wgsl`.
    pub fn shade(&self, t: usize, w: [f32; 3]) -> [u8; 3] {
        let tri = self.triangles[t];
        match &self.materials[self.tri_material[t] as usize].texture {
            Some(tex) => {
                let uv = (0..3).fold([0.0f32; 2], |s, k| {
                    let q = self.uvs[tri[k] as usize];
                    [s[0] + q[0] * w[k], s[1] + q[1] * w[k]]
                });
                let x = ((uv[0].rem_euclid(1.0) * tex.width as f32) as u32).min(tex.width - 1);
                let y = (((1.0 - uv[1].rem_euclid(1.0)) * tex.height as f32) as u32)
                    .min(tex.height - 1);
                let c = tex.texels[(y * tex.width + x) as usize];
                [c as u8, (c >> 8) as u8, (c >> 16) as u8]
            }
            None => [0, 1, 2].map(|ch| {
                (0..3)
                    .map(|k| self.colors[tri[k] as usize][ch] as f32 * w[k])
                    .sum::<f32>()
                    .round()
                    .clamp(0.0, 255.0) as u8
            }),
        }
    }

    /// `n` points uniformly by area over the triangles (seeded), with the color rendering would
    /// give (texture or interpolated vertex colors) and the triangle's label.
    pub fn sample_surface(&self, n: usize, seed: u64) -> crate::cloud::PointCloud {
        use glam::Vec3;
        let p = |i: u32| Vec3::from(self.positions[i as usize]);
        let mut acc = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0f64;
        for t in &self.triangles {
            total += 0.5 * (p(t[1]) - p(t[0])).cross(p(t[2]) - p(t[0])).length() as f64;
            acc.push(total);
        }
        let mut rng = crate::rng::Rng::new(seed);
        let mut next = move || rng.uniform_f64();
        let mut out = crate::cloud::PointCloud::with_capacity(n);
        if total <= 0.0 {
            return out;
        }
        for _ in 0..n {
            let r = next() * total;
            let t = acc
                .partition_point(|&a| a < r)
                .min(self.triangles.len() - 1);
            let (mut a, mut b) = (next() as f32, next() as f32);
            if a + b > 1.0 {
                (a, b) = (1.0 - a, 1.0 - b);
            }
            let tri = self.triangles[t];
            let w = [1.0 - a - b, a, b];
            let pos = p(tri[0]) * w[0] + p(tri[1]) * w[1] + p(tri[2]) * w[2];
            let color = self.shade(t, w);
            out.push(pos.to_array(), color, self.tri_label[t]);
        }
        out
    }
}

impl Mesh {
    /// Load a glTF 2.0 file (`.gltf` with embedded or external buffers, or `.glb`): every
    /// triangle primitive of the default scene with its node transforms, base color factor or
    /// base-color texture, labeled `label`.
    pub fn load_gltf(path: &Path, label: u8) -> Result<Mesh> {
        guard(&path.display().to_string(), || {
            Self::load_gltf_unguarded(path, label)
        })
    }

    fn load_gltf_unguarded(path: &Path, label: u8) -> Result<Mesh> {
        let what = path.display().to_string();
        let bytes = std::fs::read(path).with_context(|| format!("{what}: cannot read"))?;
        check_glb_lengths(&bytes).with_context(|| what.clone())?;
        let gltf::Gltf {
            document: doc,
            blob,
        } = gltf::Gltf::from_slice(&bytes).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
        let base = path.parent();
        let buffers =
            gltf::import_buffers(&doc, base, blob).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
        refuse_node_cycles(&doc).with_context(|| what.clone())?;
        // Images are decoded when a material uses them; one that cannot be read is warned
        // about once and its material keeps the base color.
        let mut images: std::collections::HashMap<usize, Option<Texture>> = Default::default();
        let mut m = Mesh::default();
        let mut mat_of: std::collections::HashMap<Option<usize>, u32> = Default::default();
        let scene = doc
            .default_scene()
            .or_else(|| doc.scenes().next())
            .ok_or_else(|| anyhow::anyhow!("{what}: no scene"))?;
        let mut stack: Vec<(gltf::Node, glam::Mat4)> =
            scene.nodes().map(|n| (n, glam::Mat4::IDENTITY)).collect();
        while let Some((node, parent)) = stack.pop() {
            let world = parent * glam::Mat4::from_cols_array_2d(&node.transform().matrix());
            for child in node.children() {
                stack.push((child, world));
            }
            let Some(mesh) = node.mesh() else { continue };
            for prim in mesh.primitives() {
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    continue;
                }
                let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
                let Some(pos) = reader.read_positions() else {
                    continue;
                };
                let gm = prim.material();
                let key = gm.index();
                let mat = match mat_of.get(&key) {
                    Some(&i) => i,
                    None => {
                        let pbr = gm.pbr_metallic_roughness();
                        let f = pbr.base_color_factor();
                        let color = [0, 1, 2].map(|k| {
                            (f[k].max(0.0).powf(1.0 / 2.2) * 255.0)
                                .round()
                                .clamp(0.0, 255.0) as u8
                        });
                        let texture = match pbr.base_color_texture() {
                            Some(info) => {
                                let img = info.texture().source();
                                images
                                    .entry(img.index())
                                    .or_insert_with(|| {
                                        let t = gltf::image::Data::from_source(
                                            img.source(),
                                            base,
                                            &buffers,
                                        )
                                        .map_err(anyhow::Error::from)
                                        .and_then(|d| gltf_texture(&d));
                                        match t {
                                            Ok(t) => Some(t),
                                            Err(e) => {
                                                crate::warn(&format!("{what}: image {} ({}) cannot be read ({e:#}); using the base color", img.index(), image_name(&img)));
                                                None
                                            }
                                        }
                                    })
                                    .clone()
                            }
                            None => None,
                        };
                        let i = m.materials.len() as u32;
                        m.materials.push(Material { color, texture });
                        mat_of.insert(key, i);
                        i
                    }
                };
                let color = m.materials[mat as usize].color;
                let v0 = m.positions.len() as u32;
                let positions: Vec<[f32; 3]> = pos
                    .map(|p| world.transform_point3(glam::Vec3::from(p)).to_array())
                    .collect();
                let n = positions.len();
                let uvs: Vec<[f32; 2]> = match reader.read_tex_coords(0) {
                    // glTF's v runs down the image, OBJ's (ours) up.
                    Some(t) => t.into_f32().map(|[u, v]| [u, 1.0 - v]).collect(),
                    None => vec![[0.0, 0.0]; n],
                };
                let colors: Vec<[u8; 3]> = match reader.read_colors(0) {
                    Some(c) => c.into_rgb_u8().collect(),
                    None => vec![color; n],
                };
                if uvs.len() != n || colors.len() != n {
                    bail!("{what}: attribute counts differ in mesh {:?}", mesh.name());
                }
                m.positions.extend(positions);
                m.uvs.extend(uvs);
                m.colors.extend(colors);
                let idx: Vec<u32> = match reader.read_indices() {
                    Some(i) => i.into_u32().collect(),
                    None => (0..n as u32).collect(),
                };
                for t in idx.chunks(3).filter(|t| t.len() == 3) {
                    m.triangles.push([v0 + t[0], v0 + t[1], v0 + t[2]]);
                    m.tri_material.push(mat);
                    m.tri_label.push(label);
                }
            }
        }
        if m.materials.is_empty() {
            m.materials.push(Material {
                color: [200, 200, 200],
                texture: None,
            });
        }
        m.validate(&what)?;
        Ok(m)
    }
}

impl Mesh {
    /// About `n` blue-noise surface samples (the seed's Poisson-disk recipe): `2n` area-weighted
    /// candidates, accepted in order when no accepted sample lies within `r = 0.75 sqrt(A / n)`
    /// (A the total area; a hash grid of cell `r` finds neighbours). Returns the samples and `r`.
    pub fn sample_poisson(&self, n: usize, seed: u64) -> (crate::cloud::PointCloud, f32) {
        use glam::Vec3;
        let area: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let p = |i: u32| Vec3::from(self.positions[i as usize]);
                0.5 * (p(t[1]) - p(t[0])).cross(p(t[2]) - p(t[0])).length() as f64
            })
            .sum();
        let r = (0.75 * (area / n.max(1) as f64).sqrt()) as f32;
        let cand = self.sample_surface(2 * n, seed);
        let mut out = crate::cloud::PointCloud::with_capacity(n);
        if r <= 0.0 {
            return (cand, 0.0);
        }
        let cell = |p: Vec3| (p / r).floor().as_ivec3();
        let mut grid: std::collections::HashMap<glam::IVec3, Vec<u32>> = Default::default();
        let r2 = r * r;
        for i in 0..cand.len() {
            let p = Vec3::from(cand.positions[i]);
            let c = cell(p);
            let mut free = true;
            'search: for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(v) = grid.get(&(c + glam::IVec3::new(dx, dy, dz))) {
                            if v.iter().any(|&j| {
                                Vec3::from(out.positions[j as usize]).distance_squared(p) < r2
                            }) {
                                free = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if free {
                grid.entry(c).or_default().push(out.len() as u32);
                out.push(cand.positions[i], cand.colors[i], cand.labels[i]);
            }
        }
        (out, r)
    }
}

/// A GLB's header and chunk lengths must fit the file (the `gltf` crate allocates what they
/// claim before it looks: found by `tests/fuzz.rs`). Not a GLB: nothing to check.
fn check_glb_lengths(b: &[u8]) -> Result<()> {
    if !b.starts_with(b"glTF") {
        return Ok(());
    }
    let word = |o: usize| -> Result<usize> {
        b.get(o..o + 4)
            .map(|w| u32::from_le_bytes(w.try_into().expect("4 bytes")) as usize)
            .ok_or_else(|| anyhow::anyhow!("GLB: truncated at byte {o}"))
    };
    let total = word(8)?;
    if total > b.len() {
        bail!(
            "GLB: the header claims {total} bytes, the file has {}",
            b.len()
        );
    }
    let mut at = 12;
    while at + 8 <= total {
        let len = word(at)?;
        if len > total - at - 8 {
            bail!(
                "GLB: a chunk at byte {at} claims {len} bytes, only {} follow",
                total - at - 8
            );
        }
        at += 8 + len;
    }
    Ok(())
}

/// What names a glTF image in messages: its URI, name or buffer view.
fn image_name(img: &gltf::Image) -> String {
    match img.source() {
        gltf::image::Source::Uri { uri, .. } if !uri.starts_with("data:") => format!("{uri:?}"),
        _ => img
            .name()
            .map_or_else(|| "embedded".to_string(), |n| format!("{n:?}")),
    }
}

/// Refuse a node hierarchy in which a node is its own ancestor (the walk would never end) or has
/// more than one parent (glTF allows one; shared subtrees could grow the walk exponentially).
fn refuse_node_cycles(doc: &gltf::Document) -> Result<()> {
    let mut parent: Vec<Option<usize>> = vec![None; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            if let Some(p) = parent[c.index()].replace(n.index()) {
                if p != n.index() || n.children().filter(|x| x.index() == c.index()).count() > 1 {
                    bail!(
                        "node {} has more than one parent (nodes {p} and {}); glTF allows one",
                        c.index(),
                        n.index()
                    );
                }
            }
        }
    }
    // 0 unvisited, 1 on the current path, 2 done
    let mut state = vec![0u8; doc.nodes().len()];
    for root in doc.nodes() {
        if state[root.index()] != 0 {
            continue;
        }
        let mut stack: Vec<(gltf::Node, bool)> = vec![(root, false)];
        while let Some((node, leaving)) = stack.pop() {
            let i = node.index();
            if leaving {
                state[i] = 2;
                continue;
            }
            if state[i] == 2 {
                continue;
            }
            state[i] = 1;
            stack.push((node.clone(), true));
            for c in node.children() {
                match state[c.index()] {
                    1 => {
                        let name = c.name().map_or(String::new(), |n| format!(" ({n:?})"));
                        bail!(
                            "node {}{name} is its own ancestor: the node hierarchy has a cycle",
                            c.index()
                        );
                    }
                    0 => stack.push((c, false)),
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

fn gltf_texture(img: &gltf::image::Data) -> Result<Texture> {
    use gltf::image::Format;
    let step = match img.format {
        Format::R8G8B8 => 3,
        Format::R8G8B8A8 => 4,
        Format::R8 => 1,
        f => bail!("base-color texture format {f:?} is not supported"),
    };
    let texels = img
        .pixels
        .chunks(step)
        .map(|c| {
            if step == 1 {
                c[0] as u32 * 0x10101
            } else {
                c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16
            }
        })
        .collect();
    Ok(Texture {
        width: img.width,
        height: img.height,
        texels,
    })
}

/// Run a parse, turning a panic of the parsing crates under it (tobj 4.0 unwraps a color with
/// fewer than three values, gltf-json 1.4 indexes an empty list while validating: both found by
/// `tests/fuzz.rs`) into an error naming `what`.
pub fn guard<T>(what: &str, parse: impl FnOnce() -> Result<T>) -> Result<T> {
    // The panic prints nothing: the error says it in one line.
    quiet_guarded_panics();
    let was = GUARDED.with(|g| g.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(parse));
    GUARDED.with(|g| g.set(was));
    r.unwrap_or_else(|_| bail!("{what}: malformed file (its parser gave up on it)"))
}

thread_local! {
    /// Whether this thread is inside [`guard`].
    static GUARDED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Wrap the panic hook once so that panics inside [`guard`] print nothing.
fn quiet_guarded_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !GUARDED.with(|g| g.get()) {
                previous(info)
            }
        }));
    });
}

/// The last component of a texture path written on any system (`C:\\...\\Wood.jpg`, `a/b.png`).
pub fn file_name_of(t: &str) -> &str {
    t.rsplit(['/', '\\']).next().unwrap_or(t)
}

/// Where the texture `t` named by a material of a model in `dir` is: `dir/t`, else its file name
/// beside the model (exactly, then ignoring case).
pub fn find_texture(dir: &Path, t: &str) -> Option<std::path::PathBuf> {
    let direct = dir.join(t);
    if direct.is_file() {
        return Some(direct);
    }
    let name = file_name_of(t);
    if name.is_empty() {
        return None;
    }
    let beside = dir.join(name);
    if beside.is_file() {
        return Some(beside);
    }
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| {
            p.is_file()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().eq_ignore_ascii_case(name))
        })
}

fn load_texture(path: &Path) -> Result<Texture> {
    let img =
        image::open(path).with_context(|| format!("{}: cannot read texture", path.display()))?;
    Ok(Texture::from_image(&img))
}

impl Texture {
    /// Texels of a decoded image (alpha dropped).
    pub fn from_image(img: &image::DynamicImage) -> Texture {
        let img = img.to_rgb8();
        let texels = img
            .pixels()
            .map(|p| p.0[0] as u32 | (p.0[1] as u32) << 8 | (p.0[2] as u32) << 16)
            .collect();
        Texture {
            width: img.width(),
            height: img.height(),
            texels,
        }
    }
}
