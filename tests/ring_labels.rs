//! Joint rings as boxes (CONTRACT section 1's `boxes/`), through the real binary: `synth`
//! boxes every joint ring in view; `train` learns from boxes alone (no labels.csv) and keeps
//! the ring prior in its model; `detect-eval` scores the ring detector against the boxes;
//! `inspect` reports circles in the image's own pixels whatever the working size.

mod common;

use common::{accuracy_profile as profile, run_ok};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The first 5 m of the accuracy pipe (several joints), rendered once for the tests here.
fn render(dir: &Path) -> PathBuf {
    let run = dir.join("run");
    let p = profile();
    run_ok(&[
        "synth",
        "--profile",
        p.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--seed",
        "21",
        "--max-length",
        "5",
    ]);
    run
}

#[test]
fn synth_boxes_joints_train_learns_from_boxes_and_detect_eval_scores_them() {
    let tmp = tempfile::tempdir().unwrap();
    let run = render(tmp.path());
    let frames = std::fs::read_dir(run.join("frames")).unwrap().count();
    let boxes: Vec<String> = (0..frames)
        .map(|i| std::fs::read_to_string(run.join(format!("boxes/{i:06}.txt"))).unwrap())
        .collect();
    let boxed = boxes.iter().filter(|b| !b.trim().is_empty()).count();
    assert!(boxed > frames / 3, "{boxed} of {frames} frames box a ring");
    for line in boxes.iter().flat_map(|b| b.lines()) {
        let f: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
        assert_eq!(f.len(), 5, "{line}");
        assert_eq!(f[0], 0.0, "class 0 = joint ring: {line}");
        assert!(f[1..].iter().all(|v| (0.0..=1.0).contains(v)), "{line}");
    }

    // Train from boxes alone: the run without its labels.csv.
    std::fs::remove_file(run.join("labels.csv")).unwrap();
    let model = tmp.path().join("model.json");
    let p = profile();
    let said = run_ok(&[
        "train",
        "--profile",
        p.to_str().unwrap(),
        "--run",
        run.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ])
    .all();
    assert!(said.contains("joints labelled from boxes/"), "{said}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let prior = &m["ring_prior"];
    let lo = prior["radius_frac"][0].as_f64().expect("a ring prior");
    let hi = prior["radius_frac"][1].as_f64().unwrap();
    assert!(
        (0.15..0.45).contains(&lo) && hi > 0.6 && hi < 1.6,
        "{prior}"
    );

    let table = run_ok(&[
        "detect-eval",
        "--profile",
        p.to_str().unwrap(),
        "--run",
        run.to_str().unwrap(),
    ])
    .all();
    let json = &table[table.find('{').expect("a ring score")..];
    let json = &json[..=json.find("\n}").unwrap() + 1];
    let score: Value = serde_json::from_str(json).unwrap();
    assert_eq!(score["frames_labelled"].as_u64().unwrap() as usize, frames);
    assert!(score["rings_in_band"].as_u64().unwrap() > 0, "{score}");
    // This render measured recall 0.94, precision 0.98: a guard against getting worse.
    assert!(score["recall"].as_f64().unwrap() >= 0.9, "{score}");
    assert!(score["precision"].as_f64().unwrap() >= 0.95, "{score}");
}

#[test]
fn inspect_reports_circles_in_the_images_own_pixels() {
    let tmp = tempfile::tempdir().unwrap();
    let run = render(tmp.path());
    // The frame with the biggest whole ring boxed, and the same frame at twice the size.
    let mut best: Option<(usize, f64)> = None;
    for i in 0.. {
        let Ok(b) = std::fs::read_to_string(run.join(format!("boxes/{i:06}.txt"))) else {
            break;
        };
        for l in b.lines() {
            let f: Vec<f64> = l.split(' ').map(|v| v.parse().unwrap()).collect();
            let whole = f[1] - f[3] / 2.0 > 0.01
                && f[1] + f[3] / 2.0 < 0.99
                && f[2] - f[4] / 2.0 > 0.01
                && f[2] + f[4] / 2.0 < 0.99;
            if whole && f[4] > 0.5 && best.is_none_or(|(_, h)| f[4] > h) {
                best = Some((i, f[4]));
            }
        }
    }
    let (frame, _) = best.expect("a whole ring in the band");
    let small = run.join(format!("frames/{frame:06}.jpg"));
    let img = opencv::imgcodecs::imread(small.to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR)
        .unwrap();
    let mut big = opencv::core::Mat::default();
    opencv::imgproc::resize(
        &img,
        &mut big,
        opencv::core::Size::new(640, 480),
        0.0,
        0.0,
        opencv::imgproc::INTER_LINEAR,
    )
    .unwrap();
    let big_path = tmp.path().join("big.png");
    opencv::imgcodecs::imwrite(
        big_path.to_str().unwrap(),
        &big,
        &opencv::core::Vector::new(),
    )
    .unwrap();
    let p = profile();
    let out = run_ok(&[
        "inspect",
        "--profile",
        p.to_str().unwrap(),
        small.to_str().unwrap(),
        big_path.to_str().unwrap(),
    ])
    .all();
    let lines: Vec<Value> = out
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let c = |v: &Value, k: &str| {
        v["circle"][k]
            .as_f64()
            .unwrap_or_else(|| panic!("a circle: {v}"))
    };
    for k in ["cx", "cy", "r"] {
        let (a, b) = (c(&lines[0], k), c(&lines[1], k));
        assert!(
            (b / a - 2.0).abs() < 0.06,
            "{k}: {a} at 320×240, {b} at 640×480"
        );
    }
}
