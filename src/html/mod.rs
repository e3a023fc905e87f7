//! Self-contained HTML pages a person opens anywhere, with no install and no network: the
//! point-cloud viewer page ([`Viewer`]: `report.html` of `cssc complete` and `cssc demo`, the
//! benchmark's scene pages, `cssc view --html`) and pages of tables and pictures ([`Doc`]: the
//! benchmark's `index.html`).
//!
//! How it works: a page is one file holding its style, its script ([`VIEWER_JS`], a WebGL2
//! point renderer) and its data. Data never enters the page as markup or script: the page's
//! description is JSON in a `<script type="application/json">` element (which the browser does
//! not run; `<`, `>` and `&` inside it are written as `\u003c`, `\u003e`, `\u0026`, so no string
//! can close the element), each cloud a base64 blob in a `<script type="application/octet-
//! stream">` element, and the script builds the page from them with `textContent` and DOM
//! calls only. So a scene name such as `<script>alert(1)</script>` shows as that text. The only
//! strings written into markup are the page title, escaped by [`escape`].
//!
//! A cloud is packed per point as its position quantised to 16 bits per axis over the page's
//! bounding box (a tenth of a millimetre for a room), its colour, label and source (0 =
//! observed, k = filled at step k): 11 bytes a point. Clouds larger than a page's cap are
//! subsampled evenly (the same points every time), and the page says how many it shows of how
//! many.

use crate::camera::Camera;
use crate::cloud::PointCloud;
use crate::labels;
use anyhow::{bail, Context, Result};
use base64::Engine;
use serde_json::{json, Value};
use std::path::Path;

/// The viewer's script: WebGL2 points, orbit / zoom / pan, colour modes, frusta, sections.
pub const VIEWER_JS: &str = include_str!("viewer.js");
/// The pages' style.
pub const STYLE: &str = include_str!("style.css");

/// At most this many points of all clouds of a viewer page together, unless a page says
/// otherwise: the demo's report stays a few megabytes and a laptop draws it at once.
pub const POINT_CAP: usize = 1_000_000;

/// `s` as HTML text: `&`, `<`, `>`, `"` and `'` escaped.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A JSON value as the text of a `<script type="application/json">` element: no `<`, `>` or
/// `&` appears in it, so nothing in the data can end the element or start markup.
pub fn json_text(v: &Value) -> String {
    v.to_string()
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026")
}

/// PNG bytes as a `data:` URL for an `<img>` the script builds.
pub fn png_url(png: &[u8]) -> String {
    format!(
        "data:image/png;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(png)
    )
}

/// One cloud of a viewer page.
pub struct Layer<'a> {
    pub name: String,
    pub cloud: &'a PointCloud,
    /// Per point: 0 observed, k filled at step k (all 0 when `None`).
    pub source: Option<Vec<u8>>,
    /// Shown when the page opens.
    pub visible: bool,
}

/// A camera drawn as a frustum, which a click looks through.
pub struct View {
    pub name: String,
    pub camera: Camera,
    /// The input camera (drawn apart from the planner's views).
    pub input: bool,
}

/// A block of the page below the viewer (or of a [`Doc`]): built by the script from data.
pub enum Section {
    /// A table of text cells; `title` above it.
    Table {
        title: String,
        columns: Vec<String>,
        rows: Vec<Vec<String>>,
    },
    /// Pictures with their titles (PNG bytes, embedded).
    Images {
        title: String,
        images: Vec<(String, Vec<u8>)>,
    },
    /// Pictures beside the page (relative paths), each optionally a link.
    Files {
        title: String,
        images: Vec<(String, String)>,
        links: Vec<(String, String)>,
    },
    /// A paragraph of text.
    Text { title: String, text: String },
}

impl Section {
    fn to_json(&self) -> Value {
        match self {
            Section::Table {
                title,
                columns,
                rows,
            } => json!({"kind": "table", "title": title, "columns": columns, "rows": rows}),
            Section::Images { title, images } => json!({"kind": "images", "title": title,
                "images": images.iter().map(|(t, png)| json!({"title": t, "src": png_url(png)})).collect::<Vec<_>>()}),
            Section::Files {
                title,
                images,
                links,
            } => json!({"kind": "files", "title": title,
                "images": images.iter().map(|(t, p)| json!({"title": t, "src": p})).collect::<Vec<_>>(),
                "links": links.iter().map(|(t, p)| json!({"title": t, "href": p})).collect::<Vec<_>>()}),
            Section::Text { title, text } => json!({"kind": "text", "title": title, "text": text}),
        }
    }
}

/// A viewer page: clouds, cameras, and sections below.
pub struct Viewer<'a> {
    pub title: String,
    pub layers: Vec<Layer<'a>>,
    pub views: Vec<View>,
    pub sections: Vec<Section>,
    /// At most this many points of all layers together ([`POINT_CAP`] by default).
    pub cap: usize,
}

/// Every `stride`-th point of `n` from `offset`: an even subsample of about `keep` of them.
fn subsample(n: usize, keep: usize) -> Vec<usize> {
    if n <= keep {
        return (0..n).collect();
    }
    let step = n as f64 / keep as f64;
    (0..keep).map(|k| (k as f64 * step) as usize).collect()
}

impl<'a> Viewer<'a> {
    pub fn new(title: impl Into<String>) -> Self {
        Viewer {
            title: title.into(),
            layers: Vec::new(),
            views: Vec::new(),
            sections: Vec::new(),
            cap: POINT_CAP,
        }
    }

    /// The page as one HTML document.
    pub fn html(&self) -> Result<String> {
        let total: usize = self.layers.iter().map(|l| l.cloud.len()).sum();
        if total == 0 {
            bail!("the page has no point to show");
        }
        // every layer keeps the same share of its points, so the cap holds for all together
        let share = (self.cap as f64 / total as f64).min(1.0);
        let (lo, hi) = bounds(&self.layers);
        let scale: Vec<f32> = (0..3)
            .map(|k| ((hi[k] - lo[k]) / 65535.0).max(1e-9))
            .collect();
        let mut blobs = String::new();
        let mut metas = Vec::new();
        for (i, l) in self.layers.iter().enumerate() {
            if let Some(s) = &l.source {
                if s.len() != l.cloud.len() {
                    bail!(
                        "layer {}: {} sources for {} points",
                        l.name,
                        s.len(),
                        l.cloud.len()
                    );
                }
            }
            let n = l.cloud.len();
            let keep = subsample(n, (n as f64 * share).floor() as usize);
            let m = keep.len();
            let mut b = Vec::with_capacity(11 * m);
            for &k in &keep {
                for (a, p) in l.cloud.positions[k].iter().enumerate() {
                    let q = ((p - lo[a]) / scale[a]).round().clamp(0.0, 65535.0) as u16;
                    b.extend(q.to_le_bytes());
                }
            }
            for &k in &keep {
                b.extend(l.cloud.colors.get(k).copied().unwrap_or([200; 3]));
            }
            for &k in &keep {
                b.push(l.cloud.labels.get(k).copied().unwrap_or(0));
            }
            for &k in &keep {
                b.push(l.source.as_ref().map_or(0, |s| s[k]));
            }
            let steps = l
                .source
                .as_ref()
                .map_or(0, |s| *s.iter().max().unwrap_or(&0));
            metas.push(
                json!({"name": l.name, "shown": m, "points": n, "visible": l.visible,
                "labels": l.cloud.has_labels, "steps": steps, "blob": format!("cloud{i}")}),
            );
            blobs.push_str(&format!(
                "<script type=\"application/octet-stream\" id=\"cloud{i}\">{}</script>\n",
                base64::engine::general_purpose::STANDARD.encode(&b)
            ));
        }
        let views: Vec<Value> = self
            .views
            .iter()
            .map(|v| {
                json!({"name": v.name, "input": v.input, "width": v.camera.width,
                "height": v.camera.height, "fx": v.camera.fx, "fy": v.camera.fy,
                "cx": v.camera.cx, "cy": v.camera.cy,
                "world_from_camera": v.camera.world_from_camera.to_cols_array()})
            })
            .collect();
        let meta = json!({
            "title": self.title,
            "origin": lo, "scale": scale,
            "cap": self.cap, "total": total,
            "layers": metas,
            "views": views,
            "classes": labels::NAMES,
            "palette": labels::PALETTE,
            "sections": self.sections.iter().map(Section::to_json).collect::<Vec<_>>(),
        });
        Ok(page(&self.title, &meta, &blobs, true))
    }

    /// Write the page to `path` (atomically).
    pub fn write(&self, path: &Path) -> Result<()> {
        let html = self
            .html()
            .with_context(|| format!("{}: cannot make the page", path.display()))?;
        crate::atomic::write(path, html.as_bytes())
    }
}

/// The bounding box of every finite point of the layers.
fn bounds(layers: &[Layer]) -> ([f32; 3], [f32; 3]) {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in layers.iter().flat_map(|l| &l.cloud.positions) {
        if p.iter().all(|v| v.is_finite()) {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if lo[0] > hi[0] {
        return ([0.0; 3], [1.0; 3]);
    }
    (lo, hi)
}

/// A page of sections only (tables, pictures, links): the benchmark's index.
pub struct Doc {
    pub title: String,
    pub sections: Vec<Section>,
}

impl Doc {
    pub fn html(&self) -> String {
        let meta = json!({
            "title": self.title,
            "sections": self.sections.iter().map(Section::to_json).collect::<Vec<_>>(),
        });
        page(&self.title, &meta, "", false)
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        crate::atomic::write(path, self.html().as_bytes())
    }
}

/// The document: style, data elements, the script last.
fn page(title: &str, meta: &Value, blobs: &str, viewer: bool) -> String {
    format!(
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>\n{STYLE}</style>\n</head>\n\
         <body class=\"{}\">\n<noscript>This page needs JavaScript (and WebGL2 for the viewer).</noscript>\n\
         <script type=\"application/json\" id=\"meta\">{}</script>\n{blobs}\
         <script>\n{VIEWER_JS}</script>\n</body>\n</html>\n",
        escape(title),
        if viewer { "viewer" } else { "doc" },
        json_text(meta)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_strings_cannot_become_markup() {
        let evil = "</script><script>alert(1)</script>\"><img src=x onerror=alert(2)>&";
        assert_eq!(
            escape(evil),
            "&lt;/script&gt;&lt;script&gt;alert(1)&lt;/script&gt;&quot;&gt;&lt;img src=x onerror=alert(2)&gt;&amp;"
        );
        let t = json_text(&json!({"name": evil}));
        assert!(
            !t.contains('<') && !t.contains('>') && !t.contains('&'),
            "{t}"
        );
        let back: Value = serde_json::from_str(&t).unwrap();
        assert_eq!(back["name"], evil);
        let doc = Doc {
            title: evil.into(),
            sections: vec![Section::Text {
                title: evil.into(),
                text: evil.into(),
            }],
        }
        .html();
        // the page's own markup is the only markup: one script element of data, one of code
        assert_eq!(doc.matches("<script").count(), 2, "{doc}");
        assert!(!doc.contains("<img"));
    }

    #[test]
    fn clouds_are_subsampled_evenly_to_the_cap() {
        let cloud = PointCloud {
            positions: (0..1000).map(|i| [i as f32, 0.0, 1.0]).collect(),
            colors: vec![[1, 2, 3]; 1000],
            labels: vec![3; 1000],
            has_labels: true,
            ..Default::default()
        };
        let mut v = Viewer::new("t");
        v.cap = 100;
        v.layers.push(Layer {
            name: "a".into(),
            cloud: &cloud,
            source: None,
            visible: true,
        });
        let html = v.html().unwrap();
        let meta = html.split("id=\"meta\">").nth(1).unwrap();
        let meta: Value = serde_json::from_str(meta.split("</script>").next().unwrap()).unwrap();
        assert_eq!(meta["layers"][0]["shown"], 100);
        assert_eq!(meta["layers"][0]["points"], 1000);
        assert_eq!(subsample(10, 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(subsample(3, 5), vec![0, 1, 2]);
        let blob = html.split("id=\"cloud0\">").nth(1).unwrap();
        let blob = blob.split("</script>").next().unwrap();
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(blob)
            .unwrap();
        assert_eq!(bytes.len(), 100 * 11);
    }
}
