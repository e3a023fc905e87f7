//! The HTML pages, opened in Debian's headless Chromium (WebGL through SwiftShader): the demo's
//! `report.html` loads without a console error, its viewer draws the cloud and an orbit
//! changes the picture, it shows the PLY's points and a legend of the classes present, it works
//! in a phone-sized window; run strings (scene names, titles, file names) show as text and never
//! become markup; the benchmark's `index.html` links resolve and its scene pages draw.
//! Without chromium the tests say so and pass, unless `CSSC_REQUIRE_CHROMIUM=1` (CI).

mod common;
use common::{chromium, chromium_dom, cssc, fresh, s, selftest};
use std::path::Path;

/// The class names present among a PLY's labels, in id order.
fn classes_of(ply: &Path) -> Vec<String> {
    let c = cssc::formats::ply::read(ply).unwrap();
    let mut seen = [false; 12];
    for &l in &c.labels {
        seen[(l as usize).min(11)] = true;
    }
    (0..12)
        .filter(|&k| seen[k])
        .map(|k| cssc::labels::NAMES[k].to_string())
        .collect()
}

/// A selftest's findings: no error, the viewer drew `share` of the canvas at least and an
/// orbit changed `changed` of it at least.
fn drew(t: &serde_json::Value, share: f64, changed: f64) {
    assert_eq!(t["errors"], serde_json::json!([]), "{t}");
    assert_eq!(t["webgl"], true, "{t}");
    let got = t["share"].as_f64().unwrap();
    assert!(got > share, "the cloud covers {got} of the canvas: {t}");
    let moved = t["changed"].as_f64().unwrap();
    assert!(
        moved > changed,
        "an orbit changed {moved} of the canvas: {t}"
    );
}

#[test]
fn the_demo_report_opens_draws_and_reports_its_points() {
    if chromium().is_none() {
        return;
    }
    let dir = fresh("report_demo");
    let (ok, _, err) = cssc(&[
        "demo",
        "-o",
        s(&dir),
        "--config",
        "tiny",
        "--max-views",
        "3",
    ]);
    assert!(ok, "{err}");
    let page = dir.join("report.html");
    let bytes = std::fs::metadata(&page).unwrap().len();
    assert!(bytes < 25 << 20, "report.html is {bytes} bytes");
    let t = selftest(&page, (1280, 900)).unwrap();
    drew(&t, 0.05, 0.02);
    // the completed cloud's points, all of them (below the cap), and the ground truth's
    let completed = cssc::formats::ply::read(&dir.join("completed.ply")).unwrap();
    let gt = cssc::formats::ply::read(&dir.join("gt.ply")).unwrap();
    let layers = t["layers"].as_array().unwrap();
    assert_eq!(layers[0]["name"], "completed");
    assert_eq!(layers[0]["shown"], completed.len() as u64);
    assert_eq!(layers[0]["points"], completed.len() as u64);
    assert_eq!(layers[2]["name"], "ground truth");
    assert_eq!(layers[2]["points"], gt.len() as u64);
    assert!(
        t["stats"].as_str().unwrap().contains(&format!(
            "showing {} points",
            fmt_thousands(completed.len())
        )),
        "{t}"
    );
    // the legend lists exactly the classes the completed cloud has
    let legend: Vec<String> = t["legend"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(legend, classes_of(&dir.join("completed.ply")));
    // the step table, the metrics and the step pictures are there
    let text = t["text"].as_str().unwrap();
    assert!(text.contains("Steps (Area(P_0)"), "{text}");
    assert!(text.contains("completeness / accuracy"), "{text}");
    assert!(t["images"].as_array().unwrap().len() >= 3, "{t}");
    // a phone-sized window works too
    let phone = selftest(&page, (390, 844)).unwrap();
    drew(&phone, 0.02, 0.01);
    // the README's screenshot, taken here
    let shot = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/report_screenshot.png");
    common::chromium_run(
        &format!("file://{}", page.display()),
        (1280, 900),
        &[&format!("--screenshot={}", shot.display())],
    )
    .unwrap();
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
}

fn fmt_thousands(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[test]
fn run_strings_show_as_text_and_never_as_markup() {
    if chromium().is_none() {
        return;
    }
    let dir = fresh("report_hostile");
    std::fs::create_dir_all(&dir).unwrap();
    // a cloud whose file name and the page's title are markup
    let name = "\"><img src=x onerror=alert(1)>.ply";
    let cloud = dir.join(name);
    let mut rng = common::Rng::new(5);
    cssc::formats::ply::write(&cloud, &common::random_cloud(&mut rng, 2000)).unwrap();
    let page = dir.join("view.html");
    let title = "<script>alert(1)</script>";
    let (ok, stdout, err) = cssc(&["view", s(&cloud), "--title", title, "--html", s(&page)]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("2000 points in the viewer page"),
        "{stdout}"
    );
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(
        !html.contains(title) && !html.contains("<img src=x"),
        "markup in the file"
    );
    let t = selftest(&page, (1000, 700)).unwrap();
    drew(&t, 0.001, 0.0);
    let text = t["text"].as_str().unwrap();
    assert!(text.contains(title), "the title shows as text: {text}");
    assert_eq!(t["layers"][0]["name"], name);
    let dom = chromium_dom(&format!("file://{}", page.display()), (800, 600)).unwrap();
    assert!(!dom.contains("<img src=\"x\""), "an injected element");
    assert!(
        dom.contains("&lt;script&gt;alert(1)&lt;/script&gt;"),
        "{dom}"
    );
}

#[test]
fn the_benchmark_index_links_resolve_and_its_scene_pages_draw() {
    if chromium().is_none() {
        return;
    }
    let data = common::small_rooms("report_rooms");
    // a scene whose name is markup (the benchmark takes any scene_* folder)
    let evil = "scene_\"><img src=x onerror=alert(1)>";
    std::fs::rename(data.join("scene_0001"), data.join(evil)).unwrap();
    let out = fresh("report_bench");
    let (ok, _, err) = cssc(&common::benchmark_args(&data, &out, "input,classical,u5"));
    assert!(ok, "{err}");
    let t = selftest(&out.join("index.html"), (1200, 900)).unwrap();
    assert_eq!(t["errors"], serde_json::json!([]), "{t}");
    let links: Vec<String> = t["links"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap().to_string())
        .collect();
    // per scene its viewer page and each row's completed.ply
    assert_eq!(links.len(), 2 * 4, "{links:?}");
    for l in &links {
        let path = out.join(percent_decode(l));
        assert!(path.is_file(), "{l} does not resolve ({})", path.display());
    }
    let text = t["text"].as_str().unwrap();
    assert!(text.contains(evil), "the scene's name shows as text");
    assert!(text.contains("Table 1"), "{text}");
    let dom = chromium_dom(
        &format!("file://{}", out.join("index.html").display()),
        (800, 600),
    )
    .unwrap();
    assert!(!dom.contains("<img src=\"x\""), "an injected element");
    // the evil scene's viewer: input, the two rows' added points, ground truth
    let scene = selftest(
        &out.join("scenes").join(evil).join("view.html"),
        (1000, 700),
    )
    .unwrap();
    drew(&scene, 0.01, 0.005);
    let names: Vec<&str> = scene["layers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 4, "{names:?}");
    assert!(names[1].starts_with("classical: added points"), "{names:?}");
}

/// `%XX` escapes undone (the page percent-encodes each path segment).
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let Ok(v) = u8::from_str_radix(&s[i + 1..i + 3], 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8(out).unwrap()
}
