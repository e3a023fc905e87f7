//! End-to-end progressive completion: on the held-out room (rendered by the independent ray
//! caster, never used for tuning) the method must raise completeness C_0.04 by at least 5
//! points over the back-projected input, keep accuracy A_0.04 at 75% or more, and lower the
//! chamfer distance; `cssc complete` writes complete results or none and refuses bad input.

mod common;
use common::*;

use cssc::complete::planner::PlannerKind;
use cssc::complete::{self, config::Config, stages::Stages, RunOptions, SceneCase};
use cssc::eval::{evaluate, Backend};
use cssc::formats::{ply, png};
use cssc::scene::analytic::{self, BoxScene};

#[test]
fn heldout_room_gains_completeness_and_keeps_accuracy() {
    let (scene, camera) = BoxScene::from_json(analytic::HELDOUT_ROOM, "heldout").unwrap();
    let cfg = Config::tiny();
    let SceneCase {
        input,
        labels,
        p0,
        gt,
    } = SceneCase::new(ctx(), &scene, camera, &cfg, 300_000, 11).unwrap();
    let mut plan = PlannerKind::Greedy.rule(0).unwrap();
    let stages = Stages::classical(Some(labels));
    let mut seen = vec![];
    let c = complete::complete(
        ctx(),
        &input,
        &stages,
        plan.as_mut(),
        &RunOptions {
            config: &cfg,
            max_views: cfg.max_views,
            ground_truth: Some(&gt),
            keep_images: true,
        },
        |r| seen.push(r.step),
    )
    .unwrap();
    assert_eq!(seen.len(), c.steps.len());
    assert!(!c.steps.is_empty() && c.cloud.len() > p0.len());
    // Views are distinct, area is non-increasing, rewards are finite.
    let mut views: Vec<usize> = c.steps.iter().map(|s| s.view).collect();
    views.sort();
    views.dedup();
    assert_eq!(views.len(), c.steps.len());
    let mut prev = c.area0;
    for s in &c.steps {
        assert!(s.area <= prev, "Area grew at step {}", s.step);
        prev = s.area;
        let r = s.rewards.unwrap();
        assert!(r.acc.is_finite() && r.pcacc >= 0.0 && r.pcacc <= 1.0 && r.total.is_finite());
    }
    let before = evaluate(&p0, &gt.cloud, None, Backend::Gpu(ctx())).unwrap();
    let after = evaluate(&c.cloud, &gt.cloud, None, Backend::Gpu(ctx())).unwrap();
    eprintln!("held-out: {}", after.change_from(&before));
    assert!(
        after.completeness[1] >= before.completeness[1] + 5.0,
        "completeness {} -> {}",
        before.completeness[1],
        after.completeness[1]
    );
    assert!(after.accuracy[1] >= 75.0, "accuracy {}", after.accuracy[1]);
    assert!(after.cd_l1 < before.cd_l1 && after.cd_l2sq < before.cd_l2sq);
}

#[test]
fn complete_cli_writes_results_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let f = write_demo_input(d);
    let out = d.join("result");
    let (ok, stdout, err) = cssc(
        &[
            &["complete"],
            &f.args()[..],
            &[
                "-o",
                s(&out),
                "--config",
                "tiny",
                "--planner",
                "u5",
                "--max-views",
                "3",
            ],
        ]
        .concat(),
    );
    assert!(ok, "{err}");
    assert!(
        stdout.contains("completed.ply") && err.contains("step  1: view c01"),
        "{stdout}\n{err}"
    );
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["chosen_views"], serde_json::json!([1, 5, 9]));
    assert_eq!(report["steps"].as_array().unwrap().len(), 3);
    assert!(report["stage_ms"]["splat"].as_f64().unwrap() > 0.0);
    let cloud = ply::read(&out.join("completed.ply")).unwrap();
    assert!(cloud.len() > report["input_points"].as_u64().unwrap() as usize);
    for f in [
        "montage.png",
        "step_01_splat.png",
        "step_03_guide_seg.png",
        "step_02_rgb.png",
        "step_02_depth.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // The output folder is taken: refused, nothing changed.
    let (ok, _, err) = cssc(&[&["complete"], &f.args()[..], &["-o", s(&out)]].concat());
    assert!(!ok && err.contains("not empty"), "{err}");
    // Bad input: one line, non-zero, no output folder.
    let zero = d.join("zero.png");
    let mut z = png::read_depth(&f.depth, 1000.0).unwrap();
    z.data.iter_mut().for_each(|v| *v = 0.0);
    png::write_depth(&zero, &z).unwrap();
    let far = d.join("far.png");
    z.data.iter_mut().for_each(|v| *v = 30.0);
    png::write_depth(&far, &z).unwrap();
    let small = d.join("small_label.png");
    png::write_label(
        &small,
        &cssc::formats::png::LabelImage {
            width: 4,
            height: 4,
            data: vec![0; 16],
        },
    )
    .unwrap();
    let o2 = d.join("o2");
    let good = ["--depth", s(&f.depth), "--label", s(&f.label)];
    for (args, needle) in [
        (
            vec!["--depth", s(&zero), "--label", s(&f.label)],
            "no valid pixel",
        ),
        (
            vec!["--depth", s(&f.depth), "--label", s(&small)],
            "label image is 4x4",
        ),
        (
            vec!["--depth", s(&f.depth), "--weights", "no-such-weights"],
            "--label",
        ),
        ([&good[..], &["--max-views", "0"]].concat(), "max-views"),
        (
            [&good[..], &["--planner", "ppo"]].concat(),
            "invalid value 'ppo' for '--planner",
        ),
    ] {
        let mut a = vec![
            "complete",
            "--rgb",
            s(&f.rgb),
            "--camera",
            s(&f.camera),
            "-o",
            s(&o2),
            "--config",
            "tiny",
        ];
        a.extend(args);
        let (ok, _, err) = cssc(&a);
        assert!(!ok, "{a:?} should fail");
        assert_eq!(
            err.trim()
                .lines()
                .filter(|l| l.starts_with("error"))
                .count(),
            1,
            "{err}"
        );
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!o2.exists(), "{a:?} left an output folder");
    }
    assert!(std::fs::read_dir(d).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("partial")));
}

#[test]
fn demo_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let demo = |views: &str| {
        cssc(&[
            "demo",
            "-o",
            s(&out),
            "--config",
            "tiny",
            "--max-views",
            views,
        ])
    };
    let (ok, stdout, err) = demo("4");
    assert!(ok, "{err}");
    assert!(
        stdout.contains("| CD (l2sq) |") && err.contains("time per stage"),
        "{stdout}\n{err}"
    );
    let ev = read_json(&out.join("eval.json"));
    let c = |k: &str| ev[k]["completeness"]["0.04"].as_f64().unwrap();
    assert!(c("completed") > c("input"), "{ev}");
    for f in [
        "completed.ply",
        "report.json",
        "montage.png",
        "input_rgb.png",
        "gt.ply",
        "eval.md",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The montage explains itself: a band of column titles, then per step a title band and
    // six half-resolution tiles (tiny: 160x120), text in black.
    let steps = read_json(&out.join("report.json"))["steps"]
        .as_array()
        .unwrap()
        .len() as u32;
    let m = image::open(out.join("montage.png")).unwrap().to_rgb8();
    assert_eq!(m.dimensions(), (6 * 160, 16 + steps * (16 + 120)));
    let ink = |y0: u32| {
        (y0..y0 + 16)
            .flat_map(|y| (0..m.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| m.get_pixel(x, y).0 == [0, 0, 0])
            .count()
    };
    assert!(ink(0) > 6 * 30, "every column has a title");
    for k in 0..steps {
        assert!(ink(16 + k * (16 + 120)) > 100, "step {} has a title", k + 1);
    }
    // A second run replaces the previous results.
    let (ok, _, err) = demo("1");
    assert!(ok, "{err}");
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["steps"].as_array().unwrap().len(), 1);
}
