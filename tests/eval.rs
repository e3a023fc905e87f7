//! Evaluation: GPU nearest neighbours against the kd-tree and brute force, and `cssc eval --json`
//! against an independent implementation of SPEC.md's definitions.

mod common;
use common::*;
use cssc::cloud::PointCloud;
use cssc::eval::knn::{nearest_gpu, nearest_gpu_chunked};
use cssc::eval::knn_cpu;
use cssc::formats::ply;
use std::collections::HashMap;

fn brute(t: &[[f32; 3]], q: &[f32; 3]) -> f64 {
    t.iter()
        .map(|p| {
            (0..3)
                .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
                .sum::<f64>()
        })
        .fold(f64::INFINITY, f64::min)
}

fn room_like(rng: &mut Rng, n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| match i % 4 {
            0 => [rng.range(-2.0, 2.0), 0.0, rng.range(-2.0, 2.0)], // floor: many equal y
            1 => [rng.range(-2.0, 2.0), rng.range(0.0, 2.5), -2.0], // wall: many equal z
            2 => [(rng.below(50) as f32) * 0.02, 0.5, 0.25],        // duplicates
            _ => [
                rng.range(-1.0, 1.0),
                rng.range(0.0, 1.0),
                rng.range(-1.0, 1.0),
            ],
        })
        .collect()
}

#[test]
fn gpu_nearest_matches_kdtree_and_brute_force() {
    let mut rng = Rng::new(21);
    let targets = room_like(&mut rng, 20_000);
    let mut queries = room_like(&mut rng, 30_000);
    // Far outliers (beyond the GPU's shells) and queries outside the grid.
    queries.extend([
        [50.0, 50.0, 50.0],
        [-30.0, 0.0, 0.0],
        [0.0, -3.0, 0.0],
        [2.5, 2.5, 2.5],
    ]);
    let cpu = knn_cpu::nearest(&targets, &queries).unwrap();
    for gpu in [
        nearest_gpu(ctx(), &targets, &queries).unwrap(),
        nearest_gpu_chunked(ctx(), &targets, &queries, 3000).unwrap(),
    ] {
        for i in 0..queries.len() {
            let (g, c) = (gpu.d2[i] as f64, cpu.d2[i] as f64);
            assert!(
                (g - c).abs() <= 1e-5 * c.max(1e-6),
                "query {i}: gpu {g} cpu {c}"
            );
            let t = targets[gpu.index[i] as usize];
            let d = (0..3).map(|k| (t[k] - queries[i][k]).powi(2)).sum::<f32>() as f64;
            assert!(
                (d - g).abs() <= 1e-5 * g.max(1e-6),
                "query {i}: index does not give the distance"
            );
        }
    }
    for i in (0..queries.len())
        .step_by(97)
        .chain(queries.len() - 4..queries.len())
    {
        let b = brute(&targets, &queries[i]);
        assert!(
            (cpu.d2[i] as f64 - b).abs() <= 1e-5 * b.max(1e-6),
            "kd-tree query {i}: {} vs {b}",
            cpu.d2[i]
        );
    }
}

/// Independent implementation of SPEC.md's metrics (f64, brute force, hash maps).
fn reference(pred: &PointCloud, gt: &PointCloud) -> serde_json::Value {
    let dp: Vec<f64> = pred
        .positions
        .iter()
        .map(|p| brute(&gt.positions, p))
        .collect();
    let dg: Vec<f64> = gt
        .positions
        .iter()
        .map(|q| brute(&pred.positions, q))
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sq: Vec<f64> = dp.iter().map(|d| d.sqrt()).collect();
    let sg: Vec<f64> = dg.iter().map(|d| d.sqrt()).collect();
    let mut comp = serde_json::Map::new();
    let mut acc = serde_json::Map::new();
    for r in [0.02, 0.04, 0.06, 0.08, 0.10] {
        comp.insert(
            format!("{r:.2}"),
            (100.0 * sg.iter().filter(|&&d| d < r).count() as f64 / sg.len() as f64).into(),
        );
        acc.insert(
            format!("{r:.2}"),
            (100.0 * sq.iter().filter(|&&d| d < r).count() as f64 / sq.len() as f64).into(),
        );
    }
    let label_cells = |c: &PointCloud, e: f64| {
        let mut m: HashMap<[i64; 3], Vec<(u8, f64)>> = HashMap::new();
        for (p, &l) in c.positions.iter().zip(&c.labels) {
            let t: Vec<f64> = p.iter().map(|&v| v as f64 / e).collect();
            let cell = [
                t[0].floor() as i64,
                t[1].floor() as i64,
                t[2].floor() as i64,
            ];
            let corner = (0..3)
                .map(|k| ((t[k] - t[k].floor()) * e).powi(2))
                .sum::<f64>();
            m.entry(cell).or_default().push((l, corner));
        }
        m.into_iter()
            .map(|(k, pts)| {
                let mut count = [0usize; 12];
                for (l, _) in &pts {
                    count[*l as usize] += 1;
                }
                let top = *count.iter().max().unwrap();
                let best = pts
                    .iter()
                    .filter(|(l, _)| count[*l as usize] == top)
                    .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap().then(a.0.cmp(&b.0)))
                    .unwrap()
                    .0;
                (k, best)
            })
            .collect::<HashMap<_, _>>()
    };
    let mut iou = serde_json::Map::new();
    for e in [0.01, 0.02, 0.04, 0.06, 0.08] {
        let (a, b) = (label_cells(pred, e), label_cells(gt, e));
        let keys: std::collections::HashSet<_> = a.keys().chain(b.keys()).collect();
        let both = keys
            .iter()
            .filter(|k| a.contains_key(**k) && b.contains_key(**k))
            .count();
        let mut per = vec![];
        for l in 1..=11u8 {
            let i = keys
                .iter()
                .filter(|k| a.get(**k) == Some(&l) && b.get(**k) == Some(&l))
                .count();
            let u = keys
                .iter()
                .filter(|k| a.get(**k) == Some(&l) || b.get(**k) == Some(&l))
                .count();
            per.push(if u == 0 {
                None
            } else {
                Some(100.0 * i as f64 / u as f64)
            });
        }
        let present: Vec<f64> = per.iter().flatten().copied().collect();
        let m = if present.is_empty() {
            None
        } else {
            Some(present.iter().sum::<f64>() / present.len() as f64)
        };
        iou.insert(format!("{e:.2}"), serde_json::json!({"per_class": per, "mean": m, "completion": 100.0 * both as f64 / keys.len() as f64}));
    }
    serde_json::json!({"cd_l2sq": mean(&dp) + mean(&dg), "cd_l1": mean(&sq) + mean(&sg), "completeness": comp, "accuracy": acc, "iou": iou})
}

fn close(a: &serde_json::Value, b: &serde_json::Value, path: &str) {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(_)) => {
            for (k, v) in x {
                close(v, &b[k], &format!("{path}.{k}"));
            }
        }
        (serde_json::Value::Array(x), serde_json::Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                close(u, v, &format!("{path}[{i}]"));
            }
        }
        (serde_json::Value::Number(x), serde_json::Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-3 * y.abs().max(1e-9),
                "{path}: {x} vs {y}"
            );
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

fn scene_pair(rng: &mut Rng) -> (PointCloud, PointCloud) {
    let mut gt = PointCloud::with_capacity(3000);
    let mut pred = PointCloud::with_capacity(2500);
    for i in 0..3000 {
        let p = [
            rng.range(0.0, 1.0),
            rng.range(0.0, 0.5),
            rng.range(0.0, 1.0),
        ];
        gt.push(p, [0; 3], (1 + i % 11) as u8);
        if i % 6 != 0 {
            let q = [
                p[0] + rng.range(-0.03, 0.03),
                p[1] + rng.range(-0.03, 0.03),
                p[2] + rng.range(-0.03, 0.03),
            ];
            pred.push(q, [0; 3], if i % 5 == 0 { 3 } else { (1 + i % 11) as u8 });
        }
    }
    // Far extra points and a cell with a two-way label tie.
    for _ in 0..40 {
        pred.push([rng.range(1.3, 1.6), 0.2, 0.2], [0; 3], 7);
    }
    pred.push([3.0101, 3.0101, 3.0101], [0; 3], 4);
    pred.push([3.0199, 3.0199, 3.0199], [0; 3], 5);
    (pred, gt)
}

#[test]
fn eval_json_matches_independent_implementation() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(4);
    let (pred, gt) = scene_pair(&mut rng);
    let (pp, gp) = (dir.path().join("pred.ply"), dir.path().join("gt.ply"));
    ply::write(&pp, &pred).unwrap();
    ply::write(&gp, &gt).unwrap();
    let want = reference(&pred, &gt);
    for extra in [None, Some("--cpu"), Some("--gpu")] {
        let mut args = vec!["eval", pp.to_str().unwrap(), gp.to_str().unwrap(), "--json"];
        args.extend(extra);
        let (ok, stdout, err) = cssc(&args);
        assert!(ok, "{err}");
        let got: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        close(&want, &got, "");
        assert_eq!(got["labels"], true);
    }
    // The tie cell at e = 0.01: labels 4 and 5 once each; 4's point is nearer the corner.
    let (_, text, _) = cssc(&["eval", s(&pp), s(&gp)]);
    assert!(
        text.contains("| CD (l2sq) |") && text.contains("| 0.01 |"),
        "{text}"
    );
}

#[test]
fn unlabeled_clouds_report_occupancy_only() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(8);
    let (pred, gt) = scene_pair(&mut rng);
    let pp = dir.path().join("pred.ply");
    std::fs::write(&pp, {
        let mut s = format!("ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n", pred.len());
        for p in &pred.positions {
            s += &format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]);
        }
        s
    })
    .unwrap();
    let gp = dir.path().join("gt.ply");
    ply::write(&gp, &gt).unwrap();
    let (ok, stdout, _) = cssc(&["eval", s(&pp), s(&gp), "--json"]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["labels"], false);
    assert!(v["iou"]["0.02"]["per_class"]
        .as_array()
        .unwrap()
        .iter()
        .all(|x| x.is_null()));
    assert!(v["iou"]["0.02"]["mean"].is_null());
    assert!(v["iou"]["0.02"]["completion"].as_f64().unwrap() > 0.0);
    let (_, text, _) = cssc(&["eval", s(&pp), s(&gp)]);
    assert!(text.contains("occupancy only"), "{text}");
    assert!(!text.contains("NaN") && !text.contains("nan"), "{text}");
}

#[test]
fn bad_eval_input_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(9);
    let (pred, gt) = scene_pair(&mut rng);
    let (pp, gp) = (dir.path().join("pred.ply"), dir.path().join("gt.ply"));
    ply::write(&pp, &pred).unwrap();
    ply::write(&gp, &gt).unwrap();
    let empty = dir.path().join("empty.ply");
    ply::write(&empty, &PointCloud::default()).unwrap();
    let run = |args: &[&str]| {
        let (ok, _, err) = cssc(args);
        assert!(!ok, "{args:?} should fail");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        err
    };
    let (p, g, e) = (
        pp.to_str().unwrap(),
        gp.to_str().unwrap(),
        empty.to_str().unwrap(),
    );
    assert!(run(&["eval", e, g]).contains("prediction has no points"));
    assert!(run(&["eval", p, e]).contains("ground truth has no points"));
    assert!(run(&["eval", p, g, "--region", "5,5,5,6,6,6"]).contains("inside --region"));
    assert!(run(&["eval", p, g, "--region", "1,2,3"]).contains("six"));
    assert!(run(&["eval", p, "missing.ply"]).contains("missing.ply"));
}

#[test]
fn batch_averages_scenes_and_writes_tables() {
    let dir = tempfile::tempdir().unwrap();
    let mut singles = vec![];
    for s in 0..3u64 {
        let sub = dir.path().join(format!("scene{s}"));
        std::fs::create_dir(&sub).unwrap();
        let (pred, gt) = scene_pair(&mut Rng::new(100 + s));
        ply::write(&sub.join("completed.ply"), &pred).unwrap();
        ply::write(&sub.join("gt.ply"), &gt).unwrap();
        singles.push(cssc::eval::evaluate(&pred, &gt, None, cssc::eval::Backend::Cpu).unwrap());
    }
    std::fs::create_dir(dir.path().join("broken")).unwrap();
    let (ok, _, err) = cssc(&["eval", "--batch", s(dir.path())]);
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(dir.path().join("eval.csv")).unwrap();
    let md = std::fs::read_to_string(dir.path().join("eval.md")).unwrap();
    assert!(
        md.contains("Mean over 3 scenes (1 skipped)") && md.contains("skipped broken"),
        "{md}"
    );
    let mean_row: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    assert_eq!(mean_row[0], "mean");
    let want = singles.iter().map(|m| m.cd_l1).sum::<f64>() / 3.0;
    let got: f64 = mean_row[2].parse().unwrap();
    assert!((got - want).abs() < 1e-3 * want, "{got} vs {want}");
    assert_eq!(csv.lines().count(), 5);
}
