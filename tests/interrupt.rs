//! Interruption: SIGINT / SIGTERM while `cssc complete`, `cssc dataset` or `cssc benchmark` work
//! leave no partial output in place (a finished earlier result stays whole), and the next run
//! finishes the work (the dataset and the benchmark resume).

mod common;
use common::{cssc, interrupt_when, s};
use std::path::Path;
use std::process::{Child, Command, Stdio};

fn start(args: &[&str]) -> Child {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cssc"));
    cmd.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    // a shell that starts the suite in the background (`cargo test &`) leaves SIGINT ignored,
    // which the command would inherit: give it the default action, as in a terminal
    // SAFETY: only an async-signal-safe call between fork and exec
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    cmd.spawn().unwrap()
}

fn hidden_partials(dir: &Path) -> Vec<String> {
    common::names(dir)
        .into_iter()
        .filter(|n| n.contains(".partial"))
        .collect()
}

#[test]
fn interrupted_complete_leaves_nothing_in_place_and_the_next_run_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::write_demo_input(dir.path());
    let out = dir.path().join("out");
    let mut args = vec!["complete"];
    args.extend(input.args());
    args.extend(["-o", s(&out), "--planner", "u5", "--max-views", "3"]);
    for signal in ["-INT", "-TERM"] {
        let child = start(&args);
        // interrupt once the run has begun writing (its working folder exists)
        let hit =
            interrupt_when(child, signal, || !hidden_partials(dir.path()).is_empty()).is_some();
        assert!(
            hit,
            "{signal}: the run ended before it could be interrupted"
        );
        assert!(
            !out.exists(),
            "{signal}: a partial output folder is in place"
        );
    }
    let (ok, _, err) = cssc(&args);
    assert!(ok, "{err}");
    assert!(out.join("completed.ply").is_file() && out.join("report.json").is_file());
    assert!(
        hidden_partials(dir.path()).is_empty(),
        "{:?}",
        hidden_partials(dir.path())
    );
}

#[test]
fn interrupted_dataset_and_benchmark_keep_whole_results_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("rooms");
    let ds = [
        "dataset",
        "--scenes",
        "3",
        "--seed",
        "9",
        "--view-size",
        "16",
        "--gt-points",
        "20000",
        "-o",
        s(&data),
    ];
    let first = data.join("scene_0000/scene.json");
    assert!(interrupt_when(start(&ds), "-TERM", || first.is_file()).is_some());
    // every scene folder in place is complete
    for e in std::fs::read_dir(&data).unwrap().filter_map(|e| e.ok()) {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with("scene_") {
            assert!(e.path().join("scene.json").is_file(), "{n} is partial");
        }
    }
    let (ok, stdout, err) = cssc(&ds);
    assert!(ok, "{err}");
    assert!(stdout.contains("kept"), "{stdout}");
    // The benchmark: an earlier table stays whole, the rerun with --resume finishes.
    let out = dir.path().join("bench");
    let bm = common::benchmark_args(&data, &out, "input,classical");
    let (ok, _, err) = cssc(&bm);
    assert!(ok, "{err}");
    let table = std::fs::read(out.join("table1.csv")).unwrap();
    let done = out.join("scenes/scene_0001/classical/result.json");
    std::fs::remove_dir_all(out.join("scenes")).unwrap();
    let mut resume = bm.to_vec();
    resume.push("--resume");
    assert!(interrupt_when(start(&resume), "-INT", || done.is_file()).is_some());
    assert_eq!(std::fs::read(out.join("table1.csv")).unwrap(), table);
    let (ok, _, err) = cssc(&resume);
    assert!(ok, "{err}");
    // the same figures (the seconds column is wall time)
    let figures = |b: &[u8]| -> Vec<String> {
        String::from_utf8_lossy(b)
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(
        figures(&std::fs::read(out.join("table1.csv")).unwrap()),
        figures(&table)
    );
}
