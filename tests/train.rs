//! `cssc train` on a small fixture (six generated rooms at the tiny step resolution; by the
//! name hash scene_0004 is the test split, scene_0005 validation): every stage trains a few
//! steps and writes its weights, logs, curves and manifest entry; a run stopped and resumed
//! ends bit for bit where an uninterrupted one does; training steps lower the loss of the
//! batch they train on; `cssc train eval` prints the per-stage table; `cssc complete` runs the
//! learned stages without a label image.

mod common;
use common::*;

use cssc::nets::weights::Weights;
use cssc::nets::Size;
use cssc::nn::optim::Adam;
use cssc::nn::tape::Tape;
use cssc::train::data::Dataset;
use cssc::train::inpaint::InpaintStage;
use cssc::train::stages::Common;
use cssc::train::trainer::Stage;
use cssc::train::StageKind;
use std::path::Path;

fn tensors(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut v: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.data().to_vec()))
        .collect();
    v.sort();
    v
}

fn train(data: &Path, out: &Path, stage: &str, extra: &[&str]) -> String {
    let mut args = vec![
        "train",
        stage,
        "--data",
        s(data),
        "-o",
        s(out),
        "--no-progress",
        "--val-every",
        "2",
        "--ckpt-every",
        "2",
    ];
    args.extend_from_slice(extra);
    let (ok, stdout, err) = cssc(&args);
    assert!(ok, "train {stage} failed: {err}");
    stdout
}

#[test]
fn stages_train_resume_exactly_and_complete_without_labels() {
    let dir = tempfile::tempdir().unwrap();
    let (data, w) = (dir.path().join("rooms"), dir.path().join("weights"));
    let (ok, _, err) = cssc(&[
        "dataset",
        "--scenes",
        "6",
        "--seed",
        "3",
        "-o",
        s(&data),
        "--config",
        "tiny",
        "--gt-points",
        "40000",
        "--depth-noise",
        "0.01",
        "--dropout",
        "0.02",
    ]);
    assert!(ok, "{err}");

    // the inpainting stages need the volume net, the depth and color stages the label net
    train(&data, &w, "volume", &["--steps", "2"]);
    for f in [
        "volume.safetensors",
        "manifest.json",
        "train_volume/train.csv",
        "train_volume/val.csv",
        "train_volume/curves.png",
        "train_volume/log.json",
    ] {
        assert!(w.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(w.join("train_volume/train.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let loss: f64 = csv
        .lines()
        .nth(2)
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(loss.is_finite() && loss > 0.0);

    // the empty logit of the shipped file is shifted by the validation split's best shift,
    // the resume checkpoint keeps the trained value, a resume with no step left does not
    // shift it twice
    let cal = read_json(&w.join("manifest.json"))["volume"]["empty_logit_calibration"].clone();
    let shift = cal["shift"].as_f64().unwrap() as f32;
    assert!(
        cal["val_miou_after"].as_f64().unwrap() >= cal["val_miou_before"].as_f64().unwrap(),
        "{cal}"
    );
    let bias0 = |p: &Path| -> f32 {
        let t = tensors(p);
        let b = &t
            .iter()
            .find(|(n, _)| n == "classify.bias")
            .expect("classify.bias")
            .1;
        f32::from_le_bytes(b[..4].try_into().unwrap())
    };
    let shipped = bias0(&w.join("volume.safetensors"));
    let trained = bias0(&w.join("train_volume/volume.resume.safetensors"));
    assert!(
        (shipped - trained - shift).abs() < 1e-5,
        "{shipped} {trained} {shift}"
    );
    train(&data, &w, "volume", &["--steps", "2", "--resume"]);
    assert_eq!(bias0(&w.join("volume.safetensors")), shipped);

    // resume: 4 steps at once == 2 steps, stop, resume to 4
    train(
        &data,
        &w,
        "inpaint-label",
        &["--steps", "4", "--batch", "2"],
    );
    let once = tensors(&w.join("inpaint_label.safetensors"));
    std::fs::remove_dir_all(w.join("train_inpaint-label")).unwrap();
    train(
        &data,
        &w,
        "inpaint-label",
        &["--steps", "2", "--batch", "2"],
    );
    let half = tensors(&w.join("inpaint_label.safetensors"));
    assert_ne!(half, once, "two steps and four gave the same weights");
    train(
        &data,
        &w,
        "inpaint-label",
        &["--steps", "4", "--batch", "2", "--resume"],
    );
    assert!(
        tensors(&w.join("inpaint_label.safetensors")) == once,
        "resumed training differs from an uninterrupted run"
    );
    // a resume with another seed is refused
    let (ok, _, err) = cssc(&[
        "train",
        "inpaint-label",
        "--data",
        s(&data),
        "-o",
        s(&w),
        "--steps",
        "6",
        "--resume",
        "--seed",
        "9",
        "--no-progress",
    ]);
    assert!(!ok && err.contains("same --seed"), "{err}");

    for stage in ["seg", "inpaint-depth", "inpaint-rgb"] {
        train(&data, &w, stage, &["--steps", "2", "--batch", "2"]);
    }
    let manifest = read_json(&w.join("manifest.json"));
    for net in [
        "seg",
        "volume",
        "inpaint_label",
        "inpaint_depth",
        "inpaint_rgb",
    ] {
        let e = &manifest[net];
        assert!(
            e["command"].as_str().unwrap().starts_with("cssc train"),
            "{net}: {e}"
        );
        assert_eq!(e["dataset"]["seed"], 3, "{net}");
        assert!(e["steps"].as_u64().unwrap() >= 2 && e["wall_seconds"].as_f64().unwrap() > 0.0);
    }

    // training steps lower the loss of the batch they train on
    let ctx = ctx();
    let ds = Dataset::open(&data, Size::Tiny).unwrap();
    let fixed = Weights {
        dir: w.clone(),
        size: Size::Tiny,
    };
    let st = InpaintStage::new(
        ctx,
        StageKind::InpaintDepth,
        Common::new(ds, 2).unwrap(),
        5,
        &fixed,
    )
    .unwrap();
    let batch = st.batches(1)(0).unwrap();
    let nets = st.nets();
    // the trainer's clipping (global gradient norm 5) at a tenth of its learning rate: Adam's
    // first steps at the full 2e-3 overshoot on a single batch (3.0 -> 21.2 once here)
    let mut adam = Adam {
        lr: 2e-4,
        max_norm: 5.0,
        ..Default::default()
    };
    let mut losses = Vec::new();
    for _ in 0..6 {
        let t = Tape::new(ctx);
        let (loss, _) = st.loss(&t, &batch).unwrap();
        losses.push(loss.read(ctx).unwrap()[0]);
        let g = t.backward(&loss).unwrap();
        adam.step(ctx, &nets[0].1.params(), &g).unwrap();
    }
    assert!(
        losses[5] < 0.9 * losses[0],
        "six steps on one batch did not lower its loss: {losses:?}"
    );

    // joint training through the projection layer writes its nets apart
    train(&data, &w, "joint", &["--steps", "1"]);
    for net in ["volume", "inpaint_label", "inpaint_depth", "inpaint_rgb"] {
        assert!(
            w.join(format!("joint/{net}.safetensors")).is_file(),
            "joint {net}"
        );
    }

    // the per-stage table
    let (ok, table, err) = cssc(&[
        "train",
        "eval",
        "--data",
        s(&data),
        "-o",
        s(&w),
        "--no-progress",
    ]);
    assert!(ok, "{err}");
    for row in [
        "classical",
        "learned",
        "joint, PBP",
        "segmentation net: mIoU",
        "Table 6",
    ] {
        assert!(table.contains(row), "{row} missing from\n{table}");
    }
    assert!(w.join("eval.json").is_file());

    // the learned stages end to end, without a label image
    let scene = data.join("scene_0004");
    let out = dir.path().join("out");
    let complete = |out: &Path, weights: &Path| {
        cssc(&[
            "complete",
            "--rgb",
            s(&scene.join("input_rgb.png")),
            "--depth",
            s(&scene.join("input_depth.png")),
            "--camera",
            s(&scene.join("camera.json")),
            "-o",
            s(out),
            "--config",
            "tiny",
            "--stages",
            "learned",
            "--weights",
            s(weights),
            "--max-views",
            "2",
        ])
    };
    let (ok, _, err) = complete(&out, &w);
    assert!(ok, "{err}");
    let report = read_json(&out.join("report.json"));
    let stages = report["stages"].to_string();
    assert!(
        stages.contains("segmentation net") && stages.contains("SSCNet"),
        "{stages}"
    );
    let cloud = cssc::formats::ply::read(&out.join("completed.ply")).unwrap();
    assert!(cloud.has_labels && cloud.labels.iter().any(|&l| l != 0));
    // asking for learned stages without weights names what is missing
    let (ok, _, err) = complete(&dir.path().join("out2"), &dir.path().join("nothing"));
    assert!(!ok && err.contains("no weights for seg"), "{err}");

    agent_trains_within_its_budget_from_an_init_policy(&data, &w);
    interrupted_training_checkpoints_and_resumes(&data, &dir.path().join("w_int"));
}

/// `cssc train agent --max-views 2 --init FILE` on the rooms: every episode ends at 2 views or
/// sooner, and the manifest entry records the budget and the start.
fn agent_trains_within_its_budget_from_an_init_policy(data: &Path, w: &Path) {
    let init = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/tiny/agent_a3c.safetensors");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "agent",
            "--algo",
            "a3c",
            "--data",
            s(data),
            "-o",
            s(w),
            "--stages",
            "classical",
            "--no-progress",
        ];
        args.extend_from_slice(extra);
        cssc(&args)
    };
    let (ok, _, err) = train(&[
        "--episodes",
        "2",
        "--workers",
        "1",
        "--max-views",
        "2",
        "--init",
        s(&init),
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("starting the policy from"), "{err}");
    let log = std::fs::read_to_string(w.join("train_agent_a3c/episodes.csv")).unwrap();
    let views: Vec<u64> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert!(
        !views.is_empty() && views.iter().all(|&v| (1..=2).contains(&v)),
        "{log}"
    );
    let m = read_json(&w.join("manifest.json"));
    assert_eq!(m["agent_a3c"]["max_views"], 2);
    assert_eq!(m["agent_a3c"]["init"], init.display().to_string());
    // a policy file of another net is refused before any episode
    let seg = w.join("seg.safetensors");
    let (ok, _, err) = train(&["--episodes", "1", "--init", s(&seg)]);
    assert!(!ok && err.contains("seg.safetensors"), "{err}");
}

/// SIGINT and SIGTERM during `cssc train`: the run stops after its step with a whole checkpoint
/// and weights file, exits non-zero naming the step, and `--resume` continues from there.
fn interrupted_training_checkpoints_and_resumes(data: &Path, w: &Path) {
    use std::process::{Command, Stdio};
    let steps_done = || -> usize {
        std::fs::read_to_string(w.join("train_seg/train.csv"))
            .map_or(0, |t| t.lines().count().saturating_sub(1))
    };
    let mut resume = false;
    for signal in ["-INT", "-TERM"] {
        let mut args = vec![
            "train",
            "seg",
            "--data",
            s(data),
            "-o",
            s(w),
            "--no-progress",
            "--steps",
            "100000",
            "--val-every",
            "100000",
            "--ckpt-every",
            "100000",
        ];
        if resume {
            args.push("--resume");
        }
        let before = steps_done();
        let child = Command::new(env!("CARGO_BIN_EXE_cssc"))
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = interrupt_when(child, signal, || steps_done() > before)
            .unwrap_or_else(|| panic!("{signal}: train ended before its first step"));
        let err = String::from_utf8_lossy(&out.stderr);
        let state = read_json(&w.join("train_seg/state.json"));
        let step = state["step"].as_u64().unwrap() as usize;
        assert!(step > before, "{signal}: no checkpoint past step {before}");
        assert!(
            err.contains(&format!("interrupted at step {step} of 100000")),
            "{signal}: {err}"
        );
        // the weights and the resume checkpoint are whole files of that step
        assert!(!tensors(&w.join("seg.safetensors")).is_empty());
        let ck = std::fs::read(w.join("train_seg/seg.resume.safetensors")).unwrap();
        let (_, meta) = safetensors::SafeTensors::read_metadata(&ck).unwrap();
        let meta = meta.metadata().clone().unwrap_or_default();
        assert_eq!(
            meta.get("step").map(String::as_str),
            Some(step.to_string().as_str())
        );
        assert_eq!(
            steps_done(),
            step,
            "{signal}: train.csv and the checkpoint disagree"
        );
        resume = true;
    }
    // the resumed run goes on to its end from the checkpoint
    let step = read_json(&w.join("train_seg/state.json"))["step"]
        .as_u64()
        .unwrap() as usize;
    let target = (step + 1).to_string();
    train(data, w, "seg", &["--steps", &target, "--resume"]);
    assert_eq!(steps_done(), step + 1);
}
