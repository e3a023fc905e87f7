//! `cssc batch`: many scenes from a manifest, split into shards, resumable.
//!
//! How it works: a manifest (SPEC.md, "Batch manifest") is JSON lines, one scene a line. Shard
//! `I/N` takes the scenes at manifest positions `k` with `k % N == I` (0-based): shard sizes
//! differ by at most one, and appending lines to the manifest never moves a scene to another
//! shard. Each scene's results live in `OUT/<id>/`: a finished scene holds `report.json` (and
//! `batch.json`) and is never redone; a failed one holds only `error.txt` (and `log.txt`) and is
//! tried again by the next run. Work in progress sits in `OUT/.work/<id>/` and is moved into place
//! by one rename, so `OUT/<id>/` never holds a half-written result. Each run writes its shard's
//! summary to `OUT/summary_shard_I_of_N.json`; [`Status::scan`] merges everything in `OUT`.
//! The scheduling (worker processes) is the command's (`cli/batch.rs`).

use crate::atomic;
use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// One scene of a manifest, its paths resolved against the manifest's folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// 1-based line of the manifest (for messages).
    pub line: usize,
    pub id: String,
    pub rgb: PathBuf,
    pub depth: PathBuf,
    pub camera: PathBuf,
    pub label: Option<PathBuf>,
    /// A folder holding `gt.ply` (and `views/` for the rewards).
    pub gt: Option<PathBuf>,
}

/// A parsed manifest.
#[derive(Clone, Debug)]
pub struct Manifest {
    pub path: PathBuf,
    pub scenes: Vec<Entry>,
}

const KEYS: [&str; 6] = ["id", "rgb", "depth", "camera", "label", "gt"];

/// Whether `id` can name a folder on every file system: 1..=128 of `[A-Za-z0-9._-]`, not
/// starting with `.`.
fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 128
        && !id.starts_with('.')
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

impl Manifest {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read the manifest", path.display()))?;
        Self::parse(&text, path)
    }

    /// Parse manifest text; `path` names it in messages and its folder anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let base = path.parent().unwrap_or(Path::new("")).to_path_buf();
        let mut scenes: Vec<Entry> = Vec::new();
        let mut seen = std::collections::HashMap::new();
        for (k, raw) in text.lines().enumerate() {
            let line = k + 1;
            let at = || format!("{}:{line}", path.display());
            if raw.trim().is_empty() {
                continue;
            }
            let v: Value = serde_json::from_str(raw)
                .with_context(|| format!("{}: not a JSON object", at()))?;
            let Some(obj) = v.as_object() else {
                bail!("{}: not a JSON object", at());
            };
            if let Some(k) = obj.keys().find(|k| !KEYS.contains(&k.as_str())) {
                bail!("{}: unknown key {k:?} (keys: {})", at(), KEYS.join(", "));
            }
            let text_of = |key: &str| -> Result<Option<String>> {
                match obj.get(key) {
                    None | Some(Value::Null) => Ok(None),
                    Some(Value::String(s)) if !s.is_empty() => Ok(Some(s.clone())),
                    Some(_) => bail!("{}: {key:?} must be a non-empty string", at()),
                }
            };
            let need = |key: &str| -> Result<String> {
                text_of(key)?.with_context(|| format!("{}: missing {key:?}", at()))
            };
            let id = need("id")?;
            if !valid_id(&id) {
                bail!(
                    "{}: id {id:?} cannot name a folder (use 1-128 of A-Z a-z 0-9 . _ -, not starting with .)",
                    at()
                );
            }
            if let Some(first) = seen.insert(id.clone(), line) {
                bail!("{}: id {id:?} is already used on line {first}", at());
            }
            let resolve = |s: String| base.join(s);
            scenes.push(Entry {
                line,
                rgb: resolve(need("rgb")?),
                depth: resolve(need("depth")?),
                camera: resolve(need("camera")?),
                label: text_of("label")?.map(resolve),
                gt: text_of("gt")?.map(resolve),
                id,
            });
        }
        if scenes.is_empty() {
            bail!("{}: the manifest lists no scene", path.display());
        }
        Ok(Manifest {
            path: path.to_path_buf(),
            scenes,
        })
    }

    /// The scenes of shard `s` in manifest order.
    pub fn shard(&self, s: Shard) -> Vec<&Entry> {
        self.scenes
            .iter()
            .enumerate()
            .filter(|(k, _)| k % s.count == s.index)
            .map(|(_, e)| e)
            .collect()
    }
}

/// Shard `index` of `count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || index >= count {
            bail!(
                "shard {index}/{count}: need 0 <= I < N (shards are 0-based, like --array=0-(N-1))"
            );
        }
        Ok(Shard { index, count })
    }

    /// `I/N`.
    pub fn parse(s: &str) -> Result<Self> {
        let (i, n) = s
            .split_once('/')
            .with_context(|| format!("--shard {s:?}: expected I/N, e.g. 0/4"))?;
        let num = |t: &str| {
            t.trim()
                .parse::<usize>()
                .with_context(|| format!("--shard {s:?}: {t:?} is not a number"))
        };
        Self::new(num(i)?, num(n)?)
    }

    /// The shard of a Slurm array task: index `SLURM_ARRAY_TASK_ID`, count `count` when given,
    /// else `SLURM_ARRAY_TASK_COUNT`, else `SLURM_ARRAY_TASK_MAX + 1` (an array `0-(N-1)`).
    /// `None` outside an array job.
    pub fn from_env(
        get: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Self>> {
        let Some(id) = get("SLURM_ARRAY_TASK_ID") else {
            if let Some(n) = count {
                bail!("--shards {n} needs SLURM_ARRAY_TASK_ID (run it as a Slurm array task) or use --shard I/N");
            }
            return Ok(None);
        };
        let num = |name: &str, v: String| {
            v.trim()
                .parse::<usize>()
                .with_context(|| format!("{name}={v:?} is not a number"))
        };
        let index = num("SLURM_ARRAY_TASK_ID", id)?;
        let count = match count {
            Some(n) => n,
            None => {
                if let Some(min) = get("SLURM_ARRAY_TASK_MIN") {
                    if num("SLURM_ARRAY_TASK_MIN", min)? != 0 {
                        bail!("the Slurm array does not start at 0: shards are 0-based, submit with --array=0-(N-1) (or give --shards N)");
                    }
                }
                match (get("SLURM_ARRAY_TASK_COUNT"), get("SLURM_ARRAY_TASK_MAX")) {
                    (Some(c), _) => num("SLURM_ARRAY_TASK_COUNT", c)?,
                    (None, Some(m)) => num("SLURM_ARRAY_TASK_MAX", m)? + 1,
                    (None, None) => bail!(
                        "SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor SLURM_ARRAY_TASK_MAX: give --shards N"
                    ),
                }
            }
        };
        Self::new(index, count).map(Some)
    }

    /// `summary_shard_I_of_N.json`.
    pub fn summary_name(&self) -> String {
        format!("summary_shard_{}_of_{}.json", self.index, self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Where a scene of `out` stands.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneState {
    /// `OUT/<id>/report.json` is there.
    Done,
    /// `OUT/<id>/error.txt` with its first line.
    Failed(String),
    Todo,
}

/// The result folder of scene `id`.
pub fn scene_dir(out: &Path, id: &str) -> PathBuf {
    out.join(id)
}

/// The work folder of scene `id` (removed before each attempt).
pub fn work_dir(out: &Path, id: &str) -> PathBuf {
    out.join(".work").join(id)
}

pub fn state(out: &Path, id: &str) -> SceneState {
    let d = scene_dir(out, id);
    if d.join("report.json").is_file() {
        return SceneState::Done;
    }
    match std::fs::read_to_string(d.join("error.txt")) {
        Ok(t) => SceneState::Failed(t.lines().next().unwrap_or("").to_string()),
        Err(_) => SceneState::Todo,
    }
}

/// Move a finished work folder into place as `OUT/<id>/` (replacing a failed attempt).
pub fn publish(out: &Path, id: &str, work: &Path) -> Result<PathBuf> {
    let dest = scene_dir(out, id);
    if dest.exists() {
        if state(out, id) == SceneState::Done {
            bail!("{}: already complete", dest.display());
        }
        std::fs::remove_dir_all(&dest)
            .with_context(|| format!("{}: cannot remove the failed attempt", dest.display()))?;
    }
    std::fs::rename(work, &dest)
        .with_context(|| format!("{}: cannot move results into place", dest.display()))?;
    Ok(dest)
}

/// Record a failure: `OUT/<id>/error.txt` (the one-line cause, then `log`) and `log.txt`.
pub fn record_failure(out: &Path, id: &str, cause: &str, log: &str) -> Result<()> {
    let d = scene_dir(out, id);
    atomic::ensure_dir(&d)?;
    atomic::write(&d.join("log.txt"), log.as_bytes())?;
    atomic::write(&d.join("error.txt"), format!("{cause}\n").as_bytes())
}

/// The merged state of every manifest scene in `out`.
#[derive(Clone, Debug, Default)]
pub struct Status {
    pub done: Vec<String>,
    pub failed: Vec<(String, String)>,
    pub todo: Vec<String>,
    /// Sum of the per-scene seconds recorded in `batch.json`.
    pub seconds: f64,
}

impl Status {
    pub fn scan(manifest: &Manifest, out: &Path) -> Self {
        let mut s = Status::default();
        for e in &manifest.scenes {
            match state(out, &e.id) {
                SceneState::Done => {
                    s.seconds += read_json(&scene_dir(out, &e.id).join("batch.json"))
                        .and_then(|v| v["seconds"].as_f64())
                        .unwrap_or(0.0);
                    s.done.push(e.id.clone());
                }
                SceneState::Failed(why) => s.failed.push((e.id.clone(), why)),
                SceneState::Todo => s.todo.push(e.id.clone()),
            }
        }
        s
    }

    pub fn to_json(&self, manifest: &Manifest, out: &Path) -> Value {
        let shards: Vec<Value> = summaries(out)
            .into_iter()
            .filter_map(|p| read_json(&p))
            .collect();
        json!({
            "manifest": manifest.path.display().to_string(),
            "scenes": manifest.scenes.len(),
            "done": self.done.len(),
            "failed": self.failed.iter().map(|(id, why)| json!({"id": id, "error": why})).collect::<Vec<_>>(),
            "todo": self.todo,
            "scene_seconds": self.seconds,
            "shard_runs": shards,
        })
    }
}

/// The per-shard summary files in `out`, sorted.
pub fn summaries(out: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("summary_shard_") && n.ends_with(".json"))
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn read_json(p: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// The ground truth of a scene folder for `cssc eval --batch`: `dir/name` if it is there, else the
/// `gt` path recorded in `dir/batch.json` by `cssc batch`.
pub fn ground_truth_of(dir: &Path, name: &str) -> PathBuf {
    let own = dir.join(name);
    if own.is_file() {
        return own;
    }
    read_json(&dir.join("batch.json"))
        .and_then(|v| v["gt"].as_str().map(PathBuf::from))
        .unwrap_or(own)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(n: usize) -> Manifest {
        let text: String = (0..n)
            .map(|k| format!("{{\"id\":\"s{k}\",\"rgb\":\"a.png\",\"depth\":\"d.png\",\"camera\":\"c.json\"}}\n"))
            .collect();
        Manifest::parse(&text, Path::new("m/manifest.jsonl")).unwrap()
    }

    #[test]
    fn shards_are_balanced_disjoint_and_stable_when_the_manifest_grows() {
        let m = manifest(10);
        let sizes: Vec<usize> = (0..3)
            .map(|i| m.shard(Shard::new(i, 3).unwrap()).len())
            .collect();
        assert_eq!(sizes, vec![4, 3, 3]);
        let mut all: Vec<&str> = (0..3)
            .flat_map(|i| m.shard(Shard::new(i, 3).unwrap()))
            .map(|e| e.id.as_str())
            .collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 10);
        let grown = manifest(17);
        for i in 0..3 {
            let s = Shard::new(i, 3).unwrap();
            let before: Vec<&str> = m.shard(s).iter().map(|e| e.id.as_str()).collect();
            let after: Vec<&str> = grown.shard(s).iter().map(|e| e.id.as_str()).collect();
            assert_eq!(&after[..before.len()], &before[..]);
        }
    }

    #[test]
    fn paths_resolve_against_the_manifest_folder() {
        let m = Manifest::parse(
            "{\"id\":\"a\",\"rgb\":\"x/rgb.png\",\"depth\":\"/abs/d.png\",\"camera\":\"c.json\",\"gt\":\"g\"}\n\n",
            Path::new("data/m.jsonl"),
        )
        .unwrap();
        let e = &m.scenes[0];
        assert_eq!(e.rgb, Path::new("data/x/rgb.png"));
        assert_eq!(e.depth, Path::new("/abs/d.png"));
        assert_eq!(e.gt.as_deref(), Some(Path::new("data/g")));
        assert_eq!(e.label, None);
    }

    #[test]
    fn bad_manifests_are_refused_with_the_line() {
        let p = Path::new("m.jsonl");
        let ok = "{\"id\":\"a\",\"rgb\":\"r\",\"depth\":\"d\",\"camera\":\"c\"}\n";
        for (text, want) in [
            ("", "no scene"),
            ("[1]\n", "m.jsonl:1: not a JSON object"),
            ("{\"id\":\"a\"\n", "m.jsonl:1: not a JSON object"),
            (
                "{\"id\":\"a\",\"rgb\":\"r\",\"camera\":\"c\"}",
                "m.jsonl:1: missing \"depth\"",
            ),
            (
                "{\"id\":\"../x\",\"rgb\":\"r\",\"depth\":\"d\",\"camera\":\"c\"}",
                "cannot name a folder",
            ),
            (
                "{\"id\":\"a\",\"rgb\":\"r\",\"depth\":\"d\",\"camera\":\"c\",\"lable\":\"l\"}",
                "unknown key \"lable\"",
            ),
            (
                "{\"id\":\"a\",\"rgb\":3,\"depth\":\"d\",\"camera\":\"c\"}",
                "\"rgb\" must be a non-empty string",
            ),
        ] {
            let e = format!("{:#}", Manifest::parse(text, p).unwrap_err());
            assert!(e.contains(want), "{text:?}: {e}");
        }
        let e = format!(
            "{:#}",
            Manifest::parse(&format!("{ok}{ok}"), p).unwrap_err()
        );
        assert!(
            e.contains("m.jsonl:2: id \"a\" is already used on line 1"),
            "{e}"
        );
    }

    #[test]
    fn shard_from_arguments_and_slurm() {
        assert_eq!(Shard::parse("2/5").unwrap(), Shard::new(2, 5).unwrap());
        for bad in ["5/5", "1/0", "1", "a/2", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_env(env(&[]), None).unwrap(), None);
        let s = Shard::from_env(
            env(&[
                ("SLURM_ARRAY_TASK_ID", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "3"),
            ]),
            None,
        );
        assert_eq!(s.unwrap(), Some(Shard::new(1, 3).unwrap()));
        let s = Shard::from_env(
            env(&[("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_MAX", "3")]),
            None,
        );
        assert_eq!(s.unwrap(), Some(Shard::new(2, 4).unwrap()));
        // A resubmitted single task (`--array=1`) keeps the count from --shards.
        let s = Shard::from_env(
            env(&[
                ("SLURM_ARRAY_TASK_ID", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "1"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
            ]),
            Some(3),
        );
        assert_eq!(s.unwrap(), Some(Shard::new(1, 3).unwrap()));
        let e = Shard::from_env(
            env(&[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_MIN", "1")]),
            None,
        )
        .unwrap_err();
        assert!(format!("{e}").contains("0-based"), "{e}");
        assert!(Shard::from_env(env(&[]), Some(3)).is_err());
    }
}
