//! `pipescout synth` through the real binary: a seed fixes every byte of a run, different seeds
//! differ, and the run has the layout of CONTRACT section 1 (headers, one row per image,
//! an empty odometry column when there is no odometry).

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_pipescout");

/// Render the first half metre of the demo pipe at 5 frames a second (a dozen frames)
/// into `dir/name`; returns the run directory.
fn synth(dir: &Path, name: &str, seed: u64, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let res = Command::new(BIN)
        .args([
            "synth",
            "--max-length",
            "0.5",
            "--fps",
            "5",
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "synth failed: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    out
}

fn frame_names(run: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(run.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Header and rows of a CSV, split on commas (synth never quotes).
fn csv(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("").to_string();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn synth_is_deterministic_for_a_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let a = synth(tmp.path(), "a", 7, &[]);
    let b = synth(tmp.path(), "b", 7, &[]);
    for f in [
        "run.csv",
        "labels.csv",
        "truth.csv",
        "truth_joints.csv",
        "truth_defects.csv",
    ] {
        assert!(read(&a.join(f)) == read(&b.join(f)), "{f} differs");
    }
    let names = frame_names(&a);
    assert_eq!(names, frame_names(&b));
    assert!(names.len() >= 10, "only {} frames", names.len());
    for n in &names {
        let (fa, fb) = (
            read(&a.join("frames").join(n)),
            read(&b.join("frames").join(n)),
        );
        assert!(fa == fb, "frame {n} differs");
    }
}

#[test]
fn different_seeds_give_different_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let a = synth(tmp.path(), "a", 7, &[]);
    let b = synth(tmp.path(), "b", 8, &[]);
    assert!(read(&a.join("run.csv")) != read(&b.join("run.csv")));
    let first = "000000.jpg";
    assert!(
        read(&a.join("frames").join(first)) != read(&b.join("frames").join(first)),
        "the first frame is the same for seeds 7 and 8"
    );
}

#[test]
fn synth_run_has_contract_headers_and_one_row_per_image() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synth(tmp.path(), "run", 3, &[]);
    let images = frame_names(&run);
    let n = images.len();
    for (i, name) in images.iter().enumerate() {
        assert_eq!(name, &format!("{i:06}.jpg"), "frames sort in time order");
    }

    let (h, rows) = csv(&run.join("run.csv"));
    assert_eq!(h, "frame,t_s,odometry_m");
    assert_eq!(rows.len(), n, "run.csv rows vs images");
    let mut last_t = -1.0;
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 3, "run.csv row {i}: {r:?}");
        assert_eq!(r[0], i.to_string());
        let t: f64 = r[1].parse().unwrap();
        assert!(t > last_t, "t_s must increase: {t} after {last_t}");
        last_t = t;
        let _: f64 = r[2]
            .parse()
            .unwrap_or_else(|_| panic!("odometry {:?}", r[2]));
    }

    let (h, rows) = csv(&run.join("labels.csv"));
    assert_eq!(h, "frame,joint,manhole");
    assert_eq!(rows.len(), n, "labels.csv rows vs images");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i.to_string());
        assert!(["0", "1"].contains(&r[1].as_str()) && ["0", "1"].contains(&r[2].as_str()));
    }
    // The first half metre is in manhole MH1's chamber.
    assert_eq!(rows[0][2], "1", "frame 0 looks into the start manhole");

    let (h, rows) = csv(&run.join("truth.csv"));
    assert!(h.starts_with("frame,chainage_m"), "truth.csv header {h:?}");
    assert_eq!(rows.len(), n, "truth.csv rows vs images");
    let chainage: Vec<f64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
    assert_eq!(
        chainage[0], 0.0,
        "the demo survey starts at MH1, chainage 0"
    );
    assert!(
        chainage.windows(2).all(|w| w[1] >= w[0]),
        "the robot only goes forward"
    );
    assert!(
        *chainage.last().unwrap() <= 0.5,
        "--max-length 0.5 renders half a metre"
    );

    // The library reads what the binary wrote, image by image.
    use pipescout::source::FrameSource;
    let mut src = pipescout::source::RunDirSource::open(&run).unwrap();
    assert_eq!(src.len_hint(), Some(n as u64));
    let f = src.next_frame().unwrap().unwrap();
    let img = f.image.expect("frame 0 decodes");
    use opencv::prelude::*;
    assert_eq!((img.cols(), img.rows()), (320, 240), "demo camera size");
}

#[test]
fn odometry_none_leaves_the_column_empty() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synth(tmp.path(), "run", 3, &["--odometry", "none"]);
    let (h, rows) = csv(&run.join("run.csv"));
    assert_eq!(h, "frame,t_s,odometry_m");
    assert!(!rows.is_empty());
    for r in &rows {
        assert_eq!(r.len(), 3, "{r:?}: the column stays, empty");
        assert_eq!(r[2], "", "{r:?}");
    }
    let parsed = pipescout::source::read_run_csv(&run.join("run.csv")).unwrap();
    assert!(parsed.iter().all(|r| r.odometry_m.is_none()));
}

#[test]
fn exact_odometry_is_the_true_distance() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synth(tmp.path(), "run", 3, &["--odometry", "exact"]);
    let (_, rows) = csv(&run.join("run.csv"));
    let (_, truth) = csv(&run.join("truth.csv"));
    for (r, t) in rows.iter().zip(&truth) {
        let odo: f64 = r[2].parse().unwrap();
        let z: f64 = t[1].parse().unwrap();
        assert!(
            (odo - z).abs() < 1e-3,
            "frame {}: odometry {odo}, truth {z}",
            r[0]
        );
    }
}

#[test]
fn synth_refuses_to_overwrite_a_run() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synth(tmp.path(), "run", 3, &[]);
    let before = read(&run.join("run.csv"));
    let res = Command::new(BIN)
        .args([
            "synth",
            "--max-length",
            "0.5",
            "--fps",
            "5",
            "--seed",
            "4",
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        !res.status.success(),
        "second synth into the same dir succeeded"
    );
    assert!(stderr.contains(&run.display().to_string()), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(read(&run.join("run.csv")) == before, "run.csv was changed");
}
