//! `cssc benchmark`: tables with every requested row (missing ones listed), numbers that agree
//! with `cssc eval` on the row's own outputs, the pictures, resumption; `cssc view` strips.

mod common;
use common::{cssc, fresh, read_json, s};
use std::path::Path;

fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(&b[1..4], b"PNG");
    let be = |o: usize| u32::from_be_bytes(b[o..o + 4].try_into().unwrap());
    (be(16), be(20))
}

/// table1.csv as (row, column -> cell).
fn csv(p: &Path) -> Vec<(String, Vec<(String, String)>)> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), head.len(), "{l}");
            (
                cells[0].to_string(),
                head.iter()
                    .cloned()
                    .zip(cells.iter().map(|c| c.to_string()))
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn benchmark_tables_agree_with_eval_and_resume() {
    let data = common::small_rooms("benchmark_rooms");
    let out = fresh("benchmark_out");
    let args = common::benchmark_args(&data, &out, "input,classical,u5,a3c-no-hole");
    let (ok, stdout, err) = cssc(&args);
    assert!(ok, "{err}");
    assert!(stdout.contains("Table 1 over 2 test scenes"), "{stdout}");
    let t1 = csv(&out.join("table1.csv"));
    let header = "row,cd_l2sq,cd_l1,C_0.02,A_0.02,C_0.04,A_0.04,C_0.06,A_0.06,C_0.08,A_0.08,C_0.10,A_0.10,views,seconds";
    let text = std::fs::read_to_string(out.join("table1.csv")).unwrap();
    assert_eq!(text.lines().next().unwrap(), header);
    let names: Vec<&str> = t1.iter().map(|r| r.0.as_str()).collect();
    assert_eq!(names, ["input", "classical", "u5", "a3c-no-hole"]);
    // no weights of that ablation are shipped: listed, empty, with the reason in the Markdown.
    assert!(
        t1[3].1[1..].iter().all(|(_, v)| v.is_empty()),
        "{:?}",
        t1[3]
    );
    let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(
        md.contains("| a3c-no-hole |") && md.contains("missing: no agent_a3c_no_hole weights"),
        "{md}"
    );
    let get = |row: &str, col: &str| -> f64 {
        let r = t1.iter().find(|r| r.0 == row).unwrap();
        r.1.iter().find(|c| c.0 == col).unwrap().1.parse().unwrap()
    };
    // u5 takes at most its 5 views (the 7% stop may end a run sooner): the mean of the scenes'
    assert_eq!(get("input", "views"), 0.0);
    let views: Vec<f64> = ["scene_0000", "scene_0001"]
        .iter()
        .map(|sc| {
            let r = read_json(&out.join("scenes").join(sc).join("u5").join("result.json"));
            r["views"].as_f64().unwrap()
        })
        .collect();
    assert!(views.iter().all(|&v| (1.0..=5.0).contains(&v)), "{views:?}");
    assert!((get("u5", "views") - (views[0] + views[1]) / 2.0).abs() < 1e-9);
    // u5's numbers are the mean of `cssc eval` over its own outputs.
    let scenes = ["scene_0000", "scene_0001"];
    let (mut cd, mut c2, mut a4) = (0.0, 0.0, 0.0);
    for sc in scenes {
        let pred = out.join("scenes").join(sc).join("u5").join("completed.ply");
        let gt = data.join(sc).join("gt.ply");
        let (ok, stdout, err) = cssc(&["eval", s(&pred), s(&gt), "--json"]);
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        cd += v["cd_l1"].as_f64().unwrap() / 2.0;
        c2 += v["completeness"]["0.02"].as_f64().unwrap() / 2.0;
        a4 += v["accuracy"]["0.04"].as_f64().unwrap() / 2.0;
        assert!(out.join("scenes").join(sc).join("strip.png").is_file());
    }
    assert!(
        (get("u5", "cd_l1") - cd).abs() <= 1e-4 * cd,
        "{} vs {cd}",
        get("u5", "cd_l1")
    );
    assert!(
        (get("u5", "C_0.02") - c2).abs() < 1e-3,
        "{} vs {c2}",
        get("u5", "C_0.02")
    );
    assert!(
        (get("u5", "A_0.04") - a4).abs() < 1e-3,
        "{} vs {a4}",
        get("u5", "A_0.04")
    );
    // Completion changes the cloud: u5 is not the input.
    assert_ne!(get("u5", "cd_l1"), get("input", "cd_l1"));
    let t2 = std::fs::read_to_string(out.join("table2.csv")).unwrap();
    assert!(t2.starts_with("row,e,completion,ceiling,floor,wall,window,chair,bed,sofa,table,tvs,furniture,objects,mean\n"));
    assert_eq!(t2.lines().count(), 1 + 4 * 5);
    assert!(t2.contains("\nu5,0.08,"), "{t2}");
    let (w, h) = png_size(&out.join("plot_views.png"));
    assert!(w > 400 && h > 100);
    let (w, h) = png_size(&out.join("scenes/scene_0000/strip.png"));
    // the strip's title and the columns' azimuths, then per cloud a title band and its tiles
    assert_eq!((w, h), (8 * 160, 2 * 16 + 3 * (16 + 120)));
    assert!(out.join("table_stages.md").is_file());
    let summary = read_json(&out.join("benchmark.json"));
    assert_eq!(summary["rows"][3]["row"], "a3c-no-hole");
    assert!(summary["rows"][3]["missing"].is_string());
    // A second run refuses the folder, --resume redoes nothing.
    let (ok, _, err) = cssc(&args);
    assert!(!ok && err.contains("--resume"), "{err}");
    let result = out.join("scenes/scene_0001/u5/result.json");
    let before = std::fs::metadata(&result).unwrap().modified().unwrap();
    let mut again = args.to_vec();
    again.push("--resume");
    let (ok, _, err) = cssc(&again);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::metadata(&result).unwrap().modified().unwrap(),
        before
    );
    assert_eq!(csv(&out.join("table1.csv")), t1);
    let (ok, _, err) = cssc(&common::benchmark_args(&data, &fresh("bm_bad"), "u7"));
    assert!(
        !ok && err.contains("invalid value 'u7' for '--rows") && err.contains("a3c-no-label"),
        "{err}"
    );
}

#[test]
fn view_writes_an_eight_tile_strip() {
    let dir = fresh("view");
    std::fs::create_dir_all(&dir).unwrap();
    let cloud = dir.join("c.ply");
    let mut rng = common::Rng::new(3);
    let pts: Vec<[f32; 3]> = (0..5000)
        .map(|_| {
            [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(2.0, 3.0),
            ]
        })
        .collect();
    let n = pts.len();
    let pc = cssc::cloud::PointCloud {
        positions: pts,
        colors: vec![[200, 10, 10]; n],
        labels: vec![5; n],
        has_labels: true,
        ..Default::default()
    };
    cssc::formats::ply::write(&cloud, &pc).unwrap();
    let strip = dir.join("strip.png");
    let (ok, stdout, err) = cssc(&["view", s(&cloud), "-o", s(&strip), "--tile", "64x48"]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("1 clouds, 5000 points from 8 azimuths"),
        "{stdout}"
    );
    // a band of column titles (the azimuths), then the row's title band and its tiles
    assert_eq!(png_size(&strip), (8 * 64, 16 + 16 + 48));
    let img = image::open(&strip).unwrap().to_rgb8();
    let red = img.pixels().filter(|p| p.0 == [200, 10, 10]).count();
    assert!(red > 8 * 64 * 48 / 20, "the cloud covers {red} pixels");
    let ink = |y0: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == [0, 0, 0])
            .count()
    };
    assert!(ink(0, 16) > 8 * 20, "every column has its title");
    assert!(ink(16, 32) > 20, "the row has its title");
    // two clouds and a title: one row each, all from the same cameras
    let (ok, stdout, err) = cssc(&[
        "view",
        s(&cloud),
        s(&cloud),
        "--title",
        "twice",
        "-o",
        s(&strip),
        "--tile",
        "64x48",
    ]);
    assert!(
        ok && stdout.contains("2 clouds, 10000 points"),
        "{err}{stdout}"
    );
    assert_eq!(png_size(&strip), (8 * 64, 16 + 16 + 2 * (16 + 48)));
    let empty = dir.join("empty.ply");
    cssc::formats::ply::write(&empty, &cssc::cloud::PointCloud::default()).unwrap();
    let (ok, _, err) = cssc(&["view", s(&empty), "-o", s(&dir.join("e.png"))]);
    assert!(!ok && err.contains("no points"), "{err}");
}
