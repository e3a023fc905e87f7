//! `cssc batch`: shards that partition a manifest and give the same results as one process,
//! failures recorded while the rest goes on, resumption, `cssc eval --batch` on the output, and
//! the job-array script under a real single-node Slurm (`slurm/localhost.sh`).

mod common;
use common::{cssc, fresh, read_json, s};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Cheap and fast `cssc complete` options for every run here.
const RUN: [&str; 6] = [
    "--stages",
    "classical",
    "--planner",
    "u5",
    "--max-views",
    "2",
];

/// Six generated rooms and their manifest (built once per test binary).
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("batch_rooms");
        let (ok, _, err) = cssc(&[
            "dataset",
            "--scenes",
            "6",
            "--seed",
            "11",
            "--view-size",
            "16",
            "--gt-points",
            "30000",
            "-o",
            s(&dir),
        ]);
        assert!(ok, "{err}");
        dir
    })
}

/// `cssc batch` without any Slurm variables of the calling environment.
fn batch(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cssc"))
        .arg("batch")
        .args(args)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .env_remove("SLURM_ARRAY_TASK_MAX")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ids() -> Vec<String> {
    (0..6).map(|k| format!("scene_{k:04}")).collect()
}

fn completed(out: &Path, id: &str) -> Vec<u8> {
    std::fs::read(out.join(id).join("completed.ply"))
        .unwrap_or_else(|e| panic!("{}/{id}: {e}", out.display()))
}

/// One process over all scenes, the reference of the sharded runs.
fn single_run() -> &'static Path {
    static OUT: OnceLock<PathBuf> = OnceLock::new();
    OUT.get_or_init(|| {
        let out = fresh("batch_single");
        let m = dataset().join("manifest.jsonl");
        let mut args = vec!["--manifest", s(&m), "-o", s(&out)];
        args.extend(RUN);
        let (ok, stdout, err) = batch(&args);
        assert!(ok, "{err}");
        assert!(stdout.contains("6 done, 0 failed, 0 skipped"), "{stdout}");
        out
    })
}

#[test]
fn two_shards_give_the_one_process_results_and_eval_reads_them() {
    let reference = single_run();
    let out = fresh("batch_sharded");
    let m = dataset().join("manifest.jsonl");
    for (shard, want) in [
        ("0/2", ["scene_0000", "scene_0002", "scene_0004"]),
        ("1/2", ["scene_0001", "scene_0003", "scene_0005"]),
    ] {
        let mut args = vec![
            "--manifest",
            s(&m),
            "-o",
            s(&out),
            "--shard",
            shard,
            "--jobs",
            "2",
        ];
        args.extend(RUN);
        let (ok, _, err) = batch(&args);
        assert!(ok, "{err}");
        let name = format!("summary_shard_{}_of_2.json", &shard[..1]);
        let summary = read_json(&out.join(name));
        let mut done: Vec<String> = summary["done"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        done.sort();
        assert_eq!(done, want, "shard {shard}");
    }
    for id in ids() {
        assert_eq!(completed(&out, &id), completed(reference, &id), "{id}");
        let record = read_json(&out.join(&id).join("batch.json"));
        assert_eq!(record["id"], id.as_str());
        assert!(record["gt"]
            .as_str()
            .unwrap()
            .ends_with(&format!("{id}/gt.ply")));
    }
    let left = std::fs::read_dir(out.join(".work")).map_or(0, |d| d.count());
    assert_eq!(left, 0, "work folders left behind");
    // `cssc eval --batch` finds each scene's ground truth through batch.json.
    let (ok, stdout, err) = cssc(&["eval", "--batch", s(&out), "--cpu", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["scenes"], 6, "{stdout}");
    assert_eq!(v["skipped"], 0, "{stdout}");
    let cd = v["mean"]["cd_l1"].as_f64().unwrap();
    assert!(cd > 0.0 && cd < 0.5, "{stdout}");
}

#[test]
fn a_failed_scene_is_recorded_the_rest_go_on_and_a_rerun_redoes_nothing_finished() {
    let data = dataset();
    let dir = fresh("batch_failing");
    // A scene whose depth image is not there, in the middle.
    let text = std::fs::read_to_string(data.join("manifest.jsonl"))
        .unwrap()
        .replace("scene_0002/input_depth.png", "scene_0002/missing_depth.png");
    let m = data.join("manifest_failing.jsonl");
    std::fs::write(&m, &text).unwrap();
    let out = dir.join("out");
    let mut args = vec!["--manifest", s(&m), "-o", s(&out)];
    args.extend(RUN);
    let (ok, stdout, err) = batch(&args);
    assert!(!ok, "a failed scene must fail the run: {stdout}");
    assert!(
        err.contains("1 of 6 scenes failed (first: scene_0002:"),
        "{err}"
    );
    assert!(stdout.contains("5 done, 1 failed"), "{stdout}");
    let why = std::fs::read_to_string(out.join("scene_0002/error.txt")).unwrap();
    assert!(why.contains("missing_depth.png"), "{why}");
    assert!(!out.join("scene_0002/completed.ply").exists());
    let before: Vec<Vec<u8>> = ids()
        .iter()
        .filter(|id| *id != "scene_0002")
        .map(|id| std::fs::read(out.join(id).join("batch.json")).unwrap())
        .collect();
    // Mend the manifest: the rerun does only the failed scene.
    std::fs::write(&m, text.replace("missing_depth.png", "input_depth.png")).unwrap();
    let (ok, stdout, err) = batch(&args);
    assert!(ok, "{err}");
    assert!(stdout.contains("1 done, 0 failed, 5 skipped"), "{stdout}");
    let after: Vec<Vec<u8>> = ids()
        .iter()
        .filter(|id| *id != "scene_0002")
        .map(|id| std::fs::read(out.join(id).join("batch.json")).unwrap())
        .collect();
    assert_eq!(before, after, "a finished scene was redone");
    assert!(!out.join("scene_0002/error.txt").exists());
    assert_eq!(
        completed(&out, "scene_0002"),
        completed(single_run(), "scene_0002")
    );
    let (ok, stdout, err) = batch(&["--manifest", s(&m), "-o", s(&out), "--status"]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("6 scenes: 6 done, 0 failed, 0 not run"),
        "{stdout}"
    );
    assert_eq!(read_json(&out.join("summary.json"))["done"], 6);
}

#[test]
fn bad_shards_and_manifests_fail_with_one_line() {
    let m = dataset().join("manifest.jsonl");
    let out = fresh("batch_bad");
    for (args, want) in [
        (vec!["--shard", "2/2"], "need 0 <= I < N"),
        (vec!["--shard", "x"], "expected I/N"),
        (vec!["--jobs", "0"], "--jobs must be in"),
    ] {
        let mut a = vec!["--manifest", s(&m), "-o", s(&out)];
        a.extend(args);
        let (ok, _, err) = batch(&a);
        assert!(!ok);
        assert!(
            err.contains(want) && err.trim().lines().count() == 1,
            "{err}"
        );
    }
    // A scene over its time limit is stopped and recorded.
    let (ok, _, err) = batch(&[
        "--manifest",
        s(&m),
        "-o",
        s(&out),
        "--shard",
        "0/6",
        "--scene-timeout",
        "0.05",
    ]);
    assert!(!ok);
    assert!(
        err.contains("scene_0000: stopped after the --scene-timeout of 0.05 s"),
        "{err}"
    );
    let why = std::fs::read_to_string(out.join("scene_0000/error.txt")).unwrap();
    assert!(why.starts_with("stopped after"), "{why}");
    let bad = fresh("batch_bad_manifest.jsonl");
    std::fs::write(
        &bad,
        "{\"id\":\"a\",\"rgb\":\"r.png\",\"camera\":\"c.json\"}\n",
    )
    .unwrap();
    let (ok, _, err) = batch(&["--manifest", s(&bad), "-o", s(&out)]);
    assert!(!ok);
    assert!(err.contains(":1: missing \"depth\""), "{err}");
}

/// A single-node Slurm started for one test and stopped when dropped.
struct Slurm {
    dir: PathBuf,
    conf: PathBuf,
}

impl Slurm {
    fn start() -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!("cssc-slurm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("slurm/localhost.sh");
        let out = Command::new("bash")
            .arg(&script)
            .args(["start", s(&dir)])
            .output()
            .map_err(|e| format!("cannot run {}: {e}", script.display()))?;
        if !out.status.success() {
            let _ = Command::new("bash")
                .arg(&script)
                .args(["stop", s(&dir)])
                .status();
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        let conf = dir.join("slurm.conf");
        Ok(Slurm { dir, conf })
    }

    fn cmd(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Submit the job-array script; the job id.
    fn submit(&self, array: &str, manifest: &Path, out: &Path, logs: &Path) -> String {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("slurm/complete_array.sbatch");
        let o = self
            .cmd("sbatch")
            .args(["--parsable", "--gres=none", "--cpus-per-task=1"])
            .arg(format!("--array={array}"))
            .arg(format!("--output={}/%A_%a.log", logs.display()))
            .arg(&script)
            .env("MANIFEST", manifest)
            .env("OUT", out)
            .env("SHARDS", "3")
            .env("CSSC", env!("CARGO_BIN_EXE_cssc"))
            .env("CSSC_ARGS", RUN.join(" "))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "sbatch: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    }

    /// Wait until no task of `job` is queued or running.
    fn wait(&self, job: &str) {
        let t = Instant::now();
        loop {
            let o = self
                .cmd("squeue")
                .args(["-h", "-j", job, "-o", "%i"])
                .output()
                .unwrap();
            if String::from_utf8_lossy(&o.stdout).trim().is_empty() {
                return;
            }
            assert!(
                t.elapsed() < Duration::from_secs(300),
                "job {job} still queued after 300 s"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("slurm/localhost.sh");
        let _ = Command::new("bash")
            .arg(script)
            .args(["stop", s(&self.dir)])
            .status();
    }
}

#[test]
fn slurm_job_array_completes_every_scene_once_and_a_killed_task_resumes() {
    let slurm = match Slurm::start() {
        Ok(sl) => sl,
        Err(why) => {
            assert!(
                std::env::var_os("CSSC_REQUIRE_SLURM").is_none(),
                "CSSC_REQUIRE_SLURM is set but Slurm did not start: {why}"
            );
            eprintln!("skipped: a single-node Slurm cannot start here ({why}); install slurm-wlm and munge and run as root");
            return;
        }
    };
    let m = dataset().join("manifest.jsonl");
    let dir = fresh("batch_slurm");
    let (out, logs) = (dir.join("out"), dir.join("logs"));
    std::fs::create_dir_all(&logs).unwrap();
    let job = slurm.submit("0-2", &m, &out, &logs);
    // Shard 1 holds scene_0001 and scene_0004: kill its task once the first is finished.
    let first = out.join("scene_0001/report.json");
    let t = Instant::now();
    while !first.is_file() {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "scene_0001 never finished"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let st = slurm
        .cmd("scancel")
        .arg(format!("{job}_1"))
        .status()
        .unwrap();
    assert!(st.success());
    slurm.wait(&job);
    assert!(
        !out.join("scene_0004/report.json").exists(),
        "the killed task finished scene_0004 before the cancel landed"
    );
    assert!(!out.join("summary_shard_1_of_3.json").exists());
    for id in [
        "scene_0000",
        "scene_0001",
        "scene_0002",
        "scene_0003",
        "scene_0005",
    ] {
        let rec = read_json(&out.join(id).join("batch.json"));
        let shard = ["0", "1", "2"][id[id.len() - 1..].parse::<usize>().unwrap() % 3];
        assert_eq!(rec["slurm_job"], format!("{job}_{shard}"), "{id}");
    }
    let kept = std::fs::read(out.join("scene_0001/batch.json")).unwrap();
    // Resubmit the killed task alone: it keeps shard 1 of 3 and does only what is left.
    let again = slurm.submit("1", &m, &out, &logs);
    slurm.wait(&again);
    let log = std::fs::read_to_string(logs.join(format!("{again}_1.log"))).unwrap();
    assert!(
        log.contains("shard 1/3: 1 done, 0 failed, 1 skipped"),
        "{log}"
    );
    assert_eq!(
        std::fs::read(out.join("scene_0001/batch.json")).unwrap(),
        kept
    );
    let rec = read_json(&out.join("scene_0004/batch.json"));
    assert_eq!(rec["slurm_job"], format!("{again}_1"));
    let summary = read_json(&out.join("summary_shard_1_of_3.json"));
    assert_eq!(summary["skipped"], serde_json::json!(["scene_0001"]));
    assert_eq!(summary["done"], serde_json::json!(["scene_0004"]));
    // The same results as one process over the whole manifest.
    for id in ids() {
        assert_eq!(completed(&out, &id), completed(single_run(), &id), "{id}");
    }
    let (ok, stdout, err) = batch(&["--manifest", s(&m), "-o", s(&out), "--status"]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("6 scenes: 6 done, 0 failed, 0 not run"),
        "{stdout}"
    );
    assert!(stdout.contains("3 shard summaries merged"), "{stdout}");
}
