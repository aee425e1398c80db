//! The shipped defect detector on synthetic frames it was not trained on: precision and
//! recall against the renderer's truth boxes on a held-out seed; a short synthetic survey
//! logs exactly one `defect` line per true defect, each near its true chainage; `inspect`
//! prints CONTRACT section 4's `defects` list. Uses the committed ONNX only (no torch).

mod common;

use pipescout::perception::defects::decode::BoxPx;
use pipescout::perception::defects::DefectDetector;
use pipescout::profile::{Profile, SynthDefect};
use pipescout::source::decode_image;
use pipescout::synth::dataset::{render_defect_image, render_defect_view, View};
use std::process::Command;

/// Run the binary with `args`; its stdout, after asserting it succeeded.
fn pipescout(args: &[&std::ffi::OsStr]) -> String {
    let res = Command::new(common::BIN).args(args).output().unwrap();
    let what = args
        .first()
        .map(|a| a.to_string_lossy())
        .unwrap_or_default();
    assert!(
        res.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    String::from_utf8(res.stdout).unwrap()
}

/// Training used seed 1, validation seed 2 (docs/defects.md): this one is neither. It was
/// looked at while the detector and its training set were developed.
const DEV_SEED: u64 = 9001;
/// Chosen before the s10 model was trained (the s9 held-out seed 9101 measured the s6 model
/// and is now looked at), and run once to measure it (docs/defects.md):
/// `cargo test --release --test defects -- --ignored`.
const HELD_OUT_SEED: u64 = 9201;

#[test]
fn the_detector_finds_held_out_synthetic_defects_with_precision_and_recall() {
    precision_and_recall(DEV_SEED);
}

#[test]
#[ignore = "the held-out seed, run once per model (docs/defects.md)"]
fn the_detector_finds_defects_of_the_held_out_seed_with_precision_and_recall() {
    precision_and_recall(HELD_OUT_SEED);
}

/// 120 images of `seed` through the Rust path at the survey's threshold: a found box is
/// true when it overlaps a truth box of its class by IoU 0.5. Images with no defect (joint
/// close-ups) and views into chambers are among them, so precision counts what the
/// detector takes for a defect there.
fn precision_and_recall(seed: u64) {
    let profile = Profile::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/pipe1-600mm-90m.toml"
    )))
    .expect("profile");
    let mut det = DefectDetector::shipped().expect("shipped model");
    let (mut tp, mut fp, mut truth) = (0usize, 0usize, 0usize);
    let mut fp_without_defect = 0usize;
    for i in 0..120 {
        let img = render_defect_image(&profile, seed, i, None).expect("render");
        let mat = decode_image(&img.jpeg).expect("decode");
        let found = det.detect(&mat).expect("detect");
        truth += img.boxes.len();
        let mut used = vec![false; img.boxes.len()];
        for f in &found {
            let hit = img.boxes.iter().enumerate().position(|(j, b)| {
                let tb = BoxPx {
                    x0: b.x0 as f32,
                    y0: b.y0 as f32,
                    x1: b.x1 as f32,
                    y1: b.y1 as f32,
                };
                !used[j] && b.class_id == f.class_id && tb.iou(&f.bbox) >= 0.5
            });
            match hit {
                Some(j) => {
                    used[j] = true;
                    tp += 1;
                }
                None => {
                    fp += 1;
                    fp_without_defect += img.boxes.is_empty() as usize;
                }
            }
        }
    }
    let precision = tp as f64 / (tp + fp).max(1) as f64;
    let recall = tp as f64 / truth.max(1) as f64;
    eprintln!(
        "seed {seed}: {truth} true boxes, {tp} found, {fp} false ({fp_without_defect} in images \
         without a defect): P {precision:.3} R {recall:.3}"
    );
    assert!(
        truth > 60,
        "the held-out images hold too few defects: {truth}"
    );
    // Measured P and R are in docs/defects.md; these bounds sit below them so a worse
    // model, a broken letterbox or decoder fails here.
    assert!(precision >= MIN_PRECISION, "precision {precision:.3}");
    assert!(recall >= MIN_RECALL, "recall {recall:.3}");
}

// Measured on DEV_SEED with the s10 model (the s6 model fine-tuned on the s9 set, chamber
// and joint views in it): P 0.915, R 0.489; the s6 model measured P 0.710, R 0.500
// (docs/defects.md).
const MIN_PRECISION: f64 = 0.80;
const MIN_RECALL: f64 = 0.42;

/// Defects of the seed-21 survey that must carry a range (within tolerance of the truth).
const MIN_RANGED: usize = 5;

/// The demo pipe with six defects, one of each class, in its first 20 m.
fn profile_with_six_defects() -> Profile {
    let mut p = Profile::demo();
    let synth = p.synth.get_or_insert_with(Default::default);
    synth.defects = [
        ("roots", 3.5, 2.0, 0.5),
        ("crack", 6.3, 11.0, 0.6),
        ("attached_deposit", 9.0, 9.0, 0.5),
        ("settled_deposit", 11.8, 6.0, 0.7),
        ("obstacle", 14.6, 6.0, 0.5),
        ("intruding_connection", 17.1, 3.0, 0.4),
    ]
    .into_iter()
    .map(|(class, chainage_m, clock, size)| SynthDefect {
        class: class.into(),
        chainage_m,
        clock,
        size,
    })
    .collect();
    p
}

#[test]
fn a_short_survey_logs_one_defect_line_per_true_defect_near_its_chainage() {
    let dir = tempfile::tempdir().unwrap();
    let profile_path = dir.path().join("six.toml");
    let profile = profile_with_six_defects();
    std::fs::write(&profile_path, profile.to_toml_string()).unwrap();
    let run = dir.path().join("run");
    let pp = profile_path.as_os_str();
    pipescout(&[
        "synth".as_ref(),
        "--max-length".as_ref(),
        "19".as_ref(),
        "--seed".as_ref(),
        "21".as_ref(),
        "--profile".as_ref(),
        pp,
        "--out".as_ref(),
        run.as_os_str(),
    ]);
    let log = dir.path().join("survey.jsonl");
    pipescout(&[
        "survey".as_ref(),
        "--headless".as_ref(),
        "--profile".as_ref(),
        pp,
        "--source".as_ref(),
        run.as_os_str(),
        "--log".as_ref(),
        log.as_os_str(),
    ]);
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let defects: Vec<&serde_json::Value> = lines.iter().filter(|l| l["type"] == "defect").collect();
    let summary = lines
        .iter()
        .find(|l| l["type"] == "summary")
        .expect("summary");
    assert_eq!(summary["defects"], defects.len());
    let l_m = profile.pipe.joint_spacing_m.unwrap_or(2.0);
    let truth = &profile.synth.as_ref().unwrap().defects;
    let mut report = String::new();
    for d in &defects {
        report += &format!(
            "{} {} at {} (clock {}, conf {})\n",
            d["class"], d["code"], d["chainage_m"], d["clock"], d["confidence"]
        );
    }
    eprintln!("logged:\n{report}");
    assert_eq!(defects.len(), truth.len(), "logged:\n{report}");
    for t in truth {
        let near = defects.iter().any(|d| {
            d["class"] == t.class.as_str()
                && (d["chainage_m"].as_f64().unwrap() - t.chainage_m).abs() <= l_m
        });
        assert!(
            near,
            "no {} within {l_m} m of {}; logged:\n{report}",
            t.class, t.chainage_m
        );
    }
    let mut ranged = Vec::new();
    for d in &defects {
        // CONTRACT section 3's fields, the range from two views (or why not), and the
        // best view's snapshot beside the log.
        for k in [
            "frame",
            "t_s",
            "class",
            "confidence",
            "chainage_m",
            "code",
            "pacp",
            "box",
        ] {
            assert!(!d[k].is_null(), "{k} missing in {d}");
        }
        check_range(d, &run, &profile, &mut ranged);
        assert!(d["views"].as_array().is_some_and(|v| v.len() >= 2), "{d}");
        let snap = d["snapshot"].as_str().expect("snapshot");
        assert!(dir.path().join(snap).is_file(), "{snap}");
    }
    eprintln!("ranged {} of {}: {ranged:?}", ranged.len(), defects.len());
    assert_eq!(summary["defects_ranged"], ranged.len(), "{summary}");
    // Measured on this run (seed 21): 1 of 6 ranged with the first pair that passed, 2 of 6
    // with every pair's median and the pipe ruler (docs/defects-geometry.md).
    assert!(
        ranged.len() >= MIN_RANGED,
        "ranged {}:\n{text}",
        ranged.len()
    );
    let crack = defects.iter().find(|d| d["class"] == "crack").unwrap();
    let (s, f) = (
        crack["start_chainage_m"]
            .as_f64()
            .expect("a crack has a start"),
        crack["finish_chainage_m"].as_f64().expect("and a finish"),
    );
    assert!(s <= crack["chainage_m"].as_f64().unwrap() && f >= s);
    // `eval` scores the same lines against the run's truth: all six are in view on this
    // run (synth's defect sight), all six found, none spurious.
    let scored: serde_json::Value = serde_json::from_str(&pipescout(&[
        "eval".as_ref(),
        "--json".as_ref(),
        "--profile".as_ref(),
        pp,
        "--run".as_ref(),
        run.as_os_str(),
        "--log".as_ref(),
        log.as_os_str(),
    ]))
    .unwrap();
    let d = &scored["defects"];
    assert_eq!(
        (&d["true_seen"], &d["found"], &d["true_hidden"]),
        (&6.into(), &6.into(), &0.into()),
        "{d}"
    );
    assert_eq!(d["spurious"], serde_json::json!([]), "{d}");
}

#[test]
fn inspect_prints_each_images_defects_in_its_own_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let profile = Profile::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/pipe1-600mm-90m.toml"
    )))
    .unwrap();
    // Held-out images of plain pipe with a large defect (five: on the s9 set the s6 model
    // misses some very close ones; this test is of inspect's output, the model's recall is
    // the test above), and one with none.
    let mut paths = Vec::new();
    let mut want = Vec::new();
    for i in 0..60 {
        let (img, view) = render_defect_view(&profile, DEV_SEED, i, None).unwrap();
        let big = view == View::Pipe && img.boxes.iter().any(|b| b.pixels > 1500);
        if (big && want.iter().filter(|w| **w).count() < 5)
            || (img.boxes.is_empty() && !want.contains(&false))
        {
            let p = dir.path().join(format!("{i}.jpg"));
            std::fs::write(&p, &img.jpeg).unwrap();
            paths.push(p);
            want.push(big);
        }
    }
    let profile_arg = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/pipe1-600mm-90m.toml");
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "inspect".as_ref(),
        "--profile".as_ref(),
        profile_arg.as_ref(),
    ];
    args.extend(paths.iter().map(|p| p.as_os_str()));
    let out = pipescout(&args);
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), paths.len());
    let mut found_big = 0;
    for (l, big) in lines.iter().zip(&want) {
        let list = l["defects"]
            .as_array()
            .expect("a defects list on every line");
        for d in list {
            assert!(d["class"].is_string() && d["code"].is_string() && d["confidence"].is_f64());
            let b: Vec<f64> = d["box"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(b.len(), 4);
            assert!(
                b[0] < b[2] && b[1] < b[3] && b[2] <= 320.0 && b[3] <= 240.0,
                "{b:?}"
            );
        }
        if *big && !list.is_empty() {
            found_big += 1;
        }
    }
    assert!(found_big >= 2, "{out}");
}

/// How far the synthetic defect reaches into the bore, % of the diameter, as
/// `src/synth/render.rs` draws it: a settled deposit is a flat surface 0.35·size·R above the
/// invert, an obstacle a block 0.5·size·R high; the other classes are painted on the wall.
fn true_intrusion_pct(t: &SynthDefect) -> f64 {
    let reach_of_radius = match t.class.as_str() {
        "settled_deposit" => 0.35 * t.size.min(1.0),
        "obstacle" => 0.5 * t.size.min(1.0),
        _ => 0.0,
    };
    // R / D = ½.
    50.0 * reach_of_radius
}

/// Measured range within 15 % of the true distance from the range frame's camera to some
/// part of the defect (its patch spans `size` along the pipe, so "the" range spans that
/// much), intrusion within 10 % of the diameter of the truth ([`true_intrusion_pct`]): the stated tolerances of the survey's ranging. A defect not ranged
/// must say why, typed.
fn check_range(
    d: &serde_json::Value,
    run: &std::path::Path,
    profile: &Profile,
    ranged: &mut Vec<(String, f64, f64, f64)>,
) {
    let Some(range_m) = d["depth_m"].as_f64() else {
        let why = &d["range_failure"];
        assert!(
            why["kind"].is_string() && why["message"].is_string(),
            "not ranged and no reason: {d}"
        );
        assert!(
            d["position_m"].is_null() && d["intrusion_pct"].is_null(),
            "{d}"
        );
        eprintln!("{} not ranged: {}", d["class"], why);
        return;
    };
    let frame = d["range_frame"].as_u64().expect("range_frame");
    let truth = std::fs::read_to_string(run.join("truth.csv")).unwrap();
    let camera_m: f64 = truth
        .lines()
        .skip(1)
        .find(|l| l.split(',').next() == Some(&frame.to_string()))
        .and_then(|l| l.split(',').nth(1))
        .and_then(|v| v.parse().ok())
        .expect("the range frame in truth.csv");
    let truth_defect = profile
        .synth
        .as_ref()
        .unwrap()
        .defects
        .iter()
        .filter(|t| d["class"] == t.class.as_str())
        .min_by(|a, b| {
            let c = d["chainage_m"].as_f64().unwrap();
            (a.chainage_m - c)
                .abs()
                .total_cmp(&(b.chainage_m - c).abs())
        })
        .expect("a true defect of the class");
    let r = profile.pipe.diameter_mm / 2000.0;
    let ahead = truth_defect.chainage_m - camera_m;
    let half = truth_defect.size / 2.0;
    let near = r.hypot((ahead - half).max(0.0));
    let far = r.hypot(ahead + half);
    let true_range = r.hypot(ahead);
    let intr = d["intrusion_pct"].as_f64().unwrap_or(f64::NAN);
    eprintln!(
        "{} from {camera_m:.2} m: range {range_m} m, true {near:.3}–{far:.3} m (centre {true_range:.3}), intrusion {intr} %",
        d["class"]
    );
    assert!(
        range_m >= near * 0.85 && range_m <= far * 1.15,
        "range {range_m} vs {near}–{far}: {d}"
    );
    let true_intr = true_intrusion_pct(truth_defect);
    assert!(
        (intr - true_intr).abs() <= 10.0,
        "intrusion {intr} against {true_intr:.1}: {d}"
    );
    ranged.push((d["class"].to_string(), range_m, true_range, intr));
}
