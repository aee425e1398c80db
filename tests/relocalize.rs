//! `pipescout relocalize` through the real binary: a survey log is re-estimated from the log
//! alone into a new log (same records, smoothed chainages, a `smoothed` line), a log made
//! under another profile is refused with the frame named, and an existing output is never
//! overwritten.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_pipescout");

fn pipescout(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

/// Run pipescout and insist it succeeds.
fn pipescout_ok(args: &[&str]) -> Output {
    let out = pipescout(args);
    assert!(
        out.status.success(),
        "pipescout {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A surveyed 6 m of the demo pipe: (run, log) paths inside `dir`.
fn surveyed(dir: &Path) -> (String, String) {
    let run = dir.join("run").display().to_string();
    let log = dir.join("live.jsonl").display().to_string();
    pipescout_ok(&["synth", "--out", &run, "--seed", "3", "--max-length", "6"]);
    pipescout_ok(&[
        "survey",
        "--headless",
        "--profile",
        &demo(),
        "--source",
        &run,
        "--log",
        &log,
    ]);
    (run, log)
}

fn demo() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("profiles/demo.toml")
        .display()
        .to_string()
}

#[test]
fn a_log_is_smoothed_into_a_new_log_with_the_same_records() {
    let dir = tempfile::tempdir().unwrap();
    let (_, live) = surveyed(dir.path());
    let out = dir.path().join("smoothed.jsonl");
    let o = out.display().to_string();
    pipescout_ok(&[
        "relocalize",
        "--profile",
        &demo(),
        "--log",
        &live,
        "--out",
        &o,
    ]);
    let (a, b) = (lines(Path::new(&live)), lines(&out));
    assert_eq!(b[0]["type"], "header");
    assert_eq!(b[1]["type"], "smoothed");
    assert_eq!(b[1]["method"], "ffbsm");
    let kinds = |v: &[Value]| -> Vec<String> {
        v.iter()
            .filter(|r| r["type"] != "smoothed")
            .map(|r| r["type"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(kinds(&a), kinds(&b), "every record kept, in order");
    let poses = |v: &[Value]| -> Vec<(u64, f64, f64)> {
        v.iter()
            .filter(|r| r["type"] == "pose")
            .map(|r| {
                let f = |k: &str| r[k].as_f64().unwrap();
                (r["frame"].as_u64().unwrap(), f("chainage_m"), f("sigma_m"))
            })
            .collect()
    };
    let (pa, pb) = (poses(&a), poses(&b));
    assert_eq!(pa.len(), pb.len());
    assert!(pa.iter().zip(&pb).all(|(x, y)| x.0 == y.0));
    let moved = pa
        .iter()
        .zip(&pb)
        .filter(|(x, y)| (x.1 - y.1).abs() > 1e-6)
        .count();
    assert!(moved > 0, "smoothing moved no pose");
    let worst = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x.1 - y.1).abs())
        .fold(0.0, f64::max);
    assert!(worst < 2.0, "a smoothed pose moved {worst} m");
    // Never overwritten.
    let again = pipescout(&[
        "relocalize",
        "--profile",
        &demo(),
        "--log",
        &live,
        "--out",
        &o,
    ]);
    assert!(!again.status.success());
}

#[test]
fn a_log_made_under_another_profile_is_refused_naming_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (_, live) = surveyed(dir.path());
    let other = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("profiles/pipe2-300mm-50m.toml")
        .display()
        .to_string();
    let o = dir.path().join("x.jsonl").display().to_string();
    let res = pipescout(&[
        "relocalize",
        "--profile",
        &other,
        "--log",
        &live,
        "--out",
        &o,
    ]);
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        err.contains("live.jsonl") && err.contains("frame") && err.contains("another profile"),
        "{err}"
    );
    assert!(!Path::new(&o).exists(), "nothing written when refused");
}

/// The demo profile with a 640×480 camera: `sized` keeps the size, otherwise it is left
/// out (the frames' own size is adopted).
fn vga_demo(dir: &Path, sized: bool) -> String {
    let text = std::fs::read_to_string(demo()).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let line = match line.split(" = ").next().unwrap_or("") {
            "fx" | "fy" => line.replace("230.0", "460.0"),
            "cx" => "cx = 320.0".into(),
            "cy" => "cy = 240.0".into(),
            "width" if !sized => continue,
            "height" if !sized => continue,
            "width" => "width = 640".into(),
            "height" => "height = 480".into(),
            _ => line.to_string(),
        };
        out += &line;
        out += "\n";
    }
    let path = dir.join(if sized {
        "vga.toml"
    } else {
        "vga-unsized.toml"
    });
    std::fs::write(&path, out).unwrap();
    path.display().to_string()
}

#[test]
fn a_log_whose_camera_size_came_from_the_frames_relocalizes() {
    let dir = tempfile::tempdir().unwrap();
    let (sized, sizeless) = (vga_demo(dir.path(), true), vga_demo(dir.path(), false));
    let run = dir.path().join("run").display().to_string();
    let log = dir.path().join("live.jsonl").display().to_string();
    pipescout_ok(&[
        "synth",
        "--profile",
        &sized,
        "--out",
        &run,
        "--seed",
        "3",
        "--max-length",
        "6",
    ]);
    pipescout_ok(&[
        "survey",
        "--headless",
        "--no-defects",
        "--profile",
        &sizeless,
        "--source",
        &run,
        "--log",
        &log,
    ]);
    let live = lines(Path::new(&log));
    assert_eq!(live[0]["frame_size"], serde_json::json!([640, 480]));
    let out = dir.path().join("smoothed.jsonl").display().to_string();
    pipescout_ok(&[
        "relocalize",
        "--profile",
        &sizeless,
        "--log",
        &log,
        "--out",
        &out,
    ]);
    // Without the header's size the estimator is re-run at the profile's default size
    // (320 × 240): its counting band is elsewhere and the log is refused.
    let stripped = dir.path().join("stripped.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    let (head, rest) = text.split_once('\n').unwrap();
    let mut h: Value = serde_json::from_str(head).unwrap();
    h.as_object_mut().unwrap().remove("frame_size");
    std::fs::write(&stripped, format!("{h}\n{rest}")).unwrap();
    let out2 = dir.path().join("smoothed2.jsonl").display().to_string();
    let res = pipescout(&[
        "relocalize",
        "--profile",
        &sizeless,
        "--log",
        stripped.to_str().unwrap(),
        "--out",
        &out2,
    ]);
    assert!(
        !res.status.success(),
        "the stripped log must not replay under the default size"
    );
}
