//! Real furniture from Sweet Home 3D libraries (`.sh3f`, Debian's `sweethome3d-furniture` puts
//! them in `/usr/share/sweethome3d/furniture`): a zip holding `PluginFurnitureCatalog.properties`
//! (entries `name#N`, `category#N`, `model#N`, `width#N`/`depth#N`/`height#N` in cm,
//! `doorOrWindow#N`, `creator#N`; the catalog's `license`) and OBJ/MTL/texture files in
//! arbitrary units, Y up. Entries are scaled to their catalog size (width along x, height along
//! y, depth along z), stood on y = 0 and centred, and mapped to the 11 classes by [`CLASS_TABLE`].

use crate::labels;
use crate::mesh::{Mesh, Texture};
use anyhow::{anyhow, bail, Context, Result};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Where Debian installs the libraries.
pub const DEBIAN_DIR: &str = "/usr/share/sweethome3d/furniture";

/// Name/category keywords (lower case, first match wins) to class names. Doors and windows are
/// handled before this table: windows -> window, doors -> wall.
pub const CLASS_TABLE: &[(&str, &str)] = &[
    ("armchair", "chair"),
    ("chair", "chair"),
    ("stool", "chair"),
    ("seat", "chair"),
    ("bench", "chair"),
    ("bed", "bed"),
    ("tatami", "bed"),
    ("crib", "bed"),
    ("sofa", "sofa"),
    ("couch", "sofa"),
    ("settee", "sofa"),
    ("table", "table"),
    ("desk", "table"),
    ("tv", "tvs"),
    ("television", "tvs"),
    ("monitor", "tvs"),
    ("screen", "tvs"),
    ("wardrobe", "furniture"),
    ("cabinet", "furniture"),
    ("shelves", "furniture"),
    ("shelf", "furniture"),
    ("bookcase", "furniture"),
    ("dresser", "furniture"),
    ("cupboard", "furniture"),
    ("refrigerator", "furniture"),
    ("fridge", "furniture"),
    ("stove", "furniture"),
    ("oven", "furniture"),
    ("dishwasher", "furniture"),
    ("washbasin", "furniture"),
    ("sink", "furniture"),
    ("bath", "furniture"),
    ("shower", "furniture"),
    ("toilet", "furniture"),
    ("radiator", "furniture"),
    ("piano", "furniture"),
    ("fireplace", "furniture"),
    ("staircase", "furniture"),
];

/// One catalog entry.
#[derive(Clone, Debug)]
pub struct Entry {
    pub library: PathBuf,
    pub index: usize,
    pub name: String,
    pub category: String,
    /// Path of the OBJ inside the zip (no leading `/`).
    pub model: String,
    /// Catalog size in meters: width (x), height (y), depth (z).
    pub size: [f32; 3],
    pub door_or_window: bool,
    pub label: u8,
    pub creator: String,
    pub license: String,
}

/// The class of an entry (see the module docs).
pub fn classify(name: &str, category: &str, door_or_window: bool) -> u8 {
    let n = name.to_lowercase();
    if door_or_window {
        return labels::parse(if n.contains("window") {
            "window"
        } else {
            "wall"
        })
        .unwrap();
    }
    for hay in [&n, &category.to_lowercase()] {
        for (k, class) in CLASS_TABLE {
            if hay.contains(k) {
                return labels::parse(class).unwrap();
            }
        }
    }
    labels::parse("objects").unwrap()
}

/// Java `.properties` (comments, `key=value` / `key:value`, `\` escapes and continuations).
fn parse_properties(text: &str) -> HashMap<String, String> {
    let mut out = HashMap::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let mut l = line.trim_start().to_string();
        if l.is_empty() || l.starts_with('#') || l.starts_with('!') {
            continue;
        }
        while l.ends_with('\\') && !l.ends_with("\\\\") {
            l.pop();
            l.push_str(lines.next().unwrap_or("").trim_start());
        }
        let Some(pos) = l.find(['=', ':']) else {
            continue;
        };
        let key = l[..pos].trim().to_string();
        let mut val = String::new();
        let mut chars = l[pos + 1..].trim_start().chars();
        while let Some(c) = chars.next() {
            if c == '\\' {
                match chars.next() {
                    Some('u') => {
                        let hex: String = chars.by_ref().take(4).collect();
                        if let Some(ch) =
                            u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32)
                        {
                            val.push(ch);
                        }
                    }
                    Some('n') => val.push('\n'),
                    Some('t') => val.push('\t'),
                    Some(o) => val.push(o),
                    None => {}
                }
            } else {
                val.push(c);
            }
        }
        out.insert(key, val);
    }
    out
}

fn open_zip(library: &Path) -> Result<zip::ZipArchive<std::fs::File>> {
    let f = std::fs::File::open(library)
        .with_context(|| format!("{}: cannot open", library.display()))?;
    zip::ZipArchive::new(f)
        .map_err(|e| anyhow!("{}: not a valid .sh3f (zip) file: {e}", library.display()))
}

fn read_entry(z: &mut zip::ZipArchive<std::fs::File>, name: &str, lib: &Path) -> Result<Vec<u8>> {
    let mut f = z
        .by_name(name)
        .map_err(|_| anyhow!("{}: missing {name}", lib.display()))?;
    let mut v = Vec::new();
    f.read_to_end(&mut v)
        .with_context(|| format!("{}: cannot read {name}", lib.display()))?;
    Ok(v)
}

/// The entries of a library.
pub fn catalog(library: &Path) -> Result<Vec<Entry>> {
    let mut z = open_zip(library)?;
    let bytes = read_entry(&mut z, "PluginFurnitureCatalog.properties", library)?;
    let props = parse_properties(&String::from_utf8_lossy(&bytes));
    let license = props
        .get("license")
        .cloned()
        .unwrap_or_else(|| "see the library's LICENSE.TXT".into());
    let mut out = Vec::new();
    for n in 1.. {
        let Some(name) = props.get(&format!("name#{n}")) else {
            break;
        };
        let get = |k: &str| props.get(&format!("{k}#{n}")).cloned().unwrap_or_default();
        let num = |k: &str| -> Result<f32> {
            get(k)
                .trim()
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| {
                    anyhow!("{}: entry {n} ({name}) has no valid {k}", library.display())
                })
        };
        let model = get("model").trim_start_matches('/').to_string();
        if model.is_empty() {
            bail!("{}: entry {n} ({name}) has no model", library.display());
        }
        let dw = get("doorOrWindow").trim() == "true";
        let category = get("category");
        out.push(Entry {
            library: library.to_path_buf(),
            index: n,
            label: classify(name, &category, dw),
            name: name.clone(),
            category,
            model,
            size: [
                num("width")? / 100.0,
                num("height")? / 100.0,
                num("depth")? / 100.0,
            ],
            door_or_window: dw,
            creator: get("creator"),
            license: license.clone(),
        });
    }
    if out.is_empty() {
        bail!("{}: the catalog lists no furniture", library.display());
    }
    Ok(out)
}

/// Load an entry's model scaled to its catalog size, standing on y = 0, centred in x and z.
pub fn load(entry: &Entry) -> Result<Mesh> {
    let lib = &entry.library;
    let what = format!("{}: {}", lib.display(), entry.model);
    let mut z = open_zip(lib)?;
    let obj = read_entry(&mut z, &entry.model, lib)?;
    let dir = entry
        .model
        .rsplit_once('/')
        .map_or(String::new(), |(d, _)| format!("{d}/"));
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // The material loader may not touch the archive, so the folder's .mtl files are read first.
    let names: Vec<String> = z
        .file_names()
        .filter(|n| n.starts_with(&dir) && n.ends_with(".mtl"))
        .map(String::from)
        .collect();
    let mut mtls: HashMap<String, Vec<u8>> = HashMap::new();
    for n in names {
        let d = read_entry(&mut z, &n, lib)?;
        mtls.insert(n, d);
    }
    let (models, mats) = crate::mesh::guard(&what, || {
        tobj::load_obj_buf(&mut std::io::Cursor::new(obj), &opts, |p| {
            let name = format!("{dir}{}", p.to_string_lossy());
            let data = mtls.get(&name).ok_or(tobj::LoadError::OpenFileFailed)?;
            tobj::load_mtl_buf(&mut std::io::Cursor::new(data))
        })
        .map_err(|e| anyhow!("{what}: {e}"))
    })?;
    let mut m = Mesh::from_tobj(&models, &mats.unwrap_or_default(), entry.label, |t| {
        let got = read_entry(&mut z, &format!("{dir}{t}"), lib)
            .and_then(|bytes| image::load_from_memory(&bytes).map_err(anyhow::Error::from));
        match got {
            Ok(img) => Some(Texture::from_image(&img)),
            Err(e) => {
                crate::warn(&format!(
                    "{what}: texture {t:?}: {e:#}; using the material's Kd color"
                ));
                None
            }
        }
    })
    .with_context(|| what.clone())?;
    m.validate(&what)?;
    // Scale to the catalog size and stand on the floor.
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in &m.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let scale: [f32; 3] = std::array::from_fn(|k| {
        if hi[k] > lo[k] {
            entry.size[k] / (hi[k] - lo[k])
        } else {
            1.0
        }
    });
    for p in &mut m.positions {
        p[0] = (p[0] - (lo[0] + hi[0]) / 2.0) * scale[0];
        p[1] = (p[1] - lo[1]) * scale[1];
        p[2] = (p[2] - (lo[2] + hi[2]) / 2.0) * scale[2];
    }
    Ok(m)
}

/// The CC-0 and CC-BY libraries Debian installs, when present.
pub fn debian_libraries() -> Vec<PathBuf> {
    ["BlendSwap-CC-0.sh3f", "BlendSwap-CC-BY.sh3f"]
        .iter()
        .map(|f| Path::new(DEBIAN_DIR).join(f))
        .filter(|p| p.exists())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_and_properties() {
        let l = |s: &str| labels::parse(s).unwrap();
        assert_eq!(classify("Armchair", "Living room", false), l("chair"));
        assert_eq!(classify("Wardrobe", "Bedroom", false), l("furniture"));
        assert_eq!(classify("Plastic cup", "Kitchen", false), l("objects"));
        assert_eq!(
            classify("Upper corner cabinet", "Kitchen", false),
            l("furniture")
        );
        assert_eq!(classify("Window", "Doors and windows", true), l("window"));
        assert_eq!(classify("Front door", "Doors and windows", true), l("wall"));
        assert_eq!(classify("TV", "Living room", false), l("tvs"));
        let p = parse_properties("# c\nname#1=Caf\\u00e9 table\nwidth#1 = 40.5\nlong=a\\\n  b\n");
        assert_eq!(p["name#1"], "Café table");
        assert_eq!(p["width#1"], "40.5");
        assert_eq!(p["long"], "ab");
    }
}
