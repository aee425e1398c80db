//! `pipescout calibrate` as a crew runs it: on OpenCV's own sample boards (opencv-doc) it
//! gives OpenCV's calibrateCamera result; on chessboards rendered here through a known
//! camera it recovers that camera; a set with no board is refused naming every image; and
//! `--write` changes only the profile's `[camera]` values, comments and other sections kept.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{Mat, Vector, CV_8UC1};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};

use common::BIN;

const OPENCV_DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn calibrate(args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("calibrate")
        .args(args)
        .output()
        .unwrap()
}

/// A `key = number` line of the command's report.
fn value(out: &str, key: &str) -> f64 {
    out.lines()
        .find_map(|l| l.strip_prefix(&format!("{key} = ")))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no `{key} = …` in:\n{out}"))
}

/// opencv-doc is installed by install.sh: absent under CI is a failure, locally a SKIP.
fn opencv_doc_missing() -> bool {
    if Path::new(OPENCV_DATA).join("left01.jpg").is_file() {
        return false;
    }
    if std::env::var_os("CI").is_some() {
        panic!("{OPENCV_DATA} is missing under CI: install.sh installs opencv-doc");
    }
    eprintln!("SKIP (not run): OpenCV's sample chessboards are not in {OPENCV_DATA} (apt-get install opencv-doc)");
    true
}

#[test]
fn opencv_sample_boards_give_opencvs_calibration() {
    if opencv_doc_missing() {
        return;
    }
    let pattern = format!("{OPENCV_DATA}/left[01][0-9].jpg");
    let res = calibrate(&["--images", &pattern, "--board", "9x6", "--square-mm", "25"]);
    let out = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    println!("{out}");
    // cv2.calibrateCamera on the same 13 boards (9x6, flags 0) gives these; the library test
    // (tests/geometry_calibration.rs) checks them against OpenCV's published left_intrinsics.
    for (key, want, tol) in [
        ("fx", 536.07, 0.02),
        ("fy", 536.02, 0.02),
        ("cx", 342.37, 0.02),
        ("cy", 235.54, 0.02),
        ("rms_px", 0.409, 0.001),
    ] {
        let got = value(&out, key);
        assert!(
            (got - want).abs() <= tol,
            "{key} = {got}, want {want}\n{out}"
        );
    }
    assert!(out.contains("calibrated from 13 of 13 images"), "{out}");
    let per_image = out
        .lines()
        .filter(|l| l.ends_with(" px") && l.contains(".jpg"))
        .count();
    assert_eq!(per_image, 13, "one error line per image:\n{out}");
}

/// The test camera: 640×480, not square pixels, principal point off centre.
const K: [f64; 4] = [520.0, 515.0, 322.0, 236.0];
const SQUARE_M: f64 = 0.025;

/// A 9×6-corner board (10×7 squares of 25 mm, a white margin of one square) seen by the
/// camera [`K`] from the pose (rotation x, y, z in degrees, board centre in metres), with
/// 4×4 supersampling and a little sensor noise.
fn render_board(rot_deg: [f64; 3], centre_m: [f64; 3], rng: &mut impl Rng) -> Mat {
    let (w, h) = (640, 480);
    let r = Rotation3::from_euler_angles(
        rot_deg[0].to_radians(),
        rot_deg[1].to_radians(),
        rot_deg[2].to_radians(),
    );
    let mid = Vector3::new(4.0 * SQUARE_M, 2.5 * SQUARE_M, 0.0);
    let t = Vector3::from(centre_m) - r * mid;
    let k = Matrix3::new(K[0], 0.0, K[2], 0.0, K[1], K[3], 0.0, 0.0, 1.0);
    let m = r.matrix();
    // Board plane (x, y, 0) to image: H = K [r1 r2 t]; its inverse takes pixels to the board.
    let hmat = k * Matrix3::from_columns(&[m.column(0).into(), m.column(1).into(), t]);
    let hinv = hmat
        .try_inverse()
        .expect("the board plane faces the camera");
    let shade = |u: f64, v: f64| -> f64 {
        let p = hinv * Vector3::new(u, v, 1.0);
        let (x, y) = (p.x / p.z / SQUARE_M, p.y / p.z / SQUARE_M);
        if !(-2.0..=10.0).contains(&x) || !(-2.0..=7.0).contains(&y) {
            return 90.0;
        }
        if !(-1.0..9.0).contains(&x) || !(-1.0..6.0).contains(&y) {
            return 235.0;
        }
        if (x.floor() as i64 + y.floor() as i64).rem_euclid(2) == 0 {
            25.0
        } else {
            235.0
        }
    };
    let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC1, 0.into()).unwrap();
    for v in 0..h {
        for u in 0..w {
            let mut sum = 0.0;
            for s in 0..16 {
                let (du, dv) = ((s % 4) as f64 + 0.5, (s / 4) as f64 + 0.5);
                sum += shade(u as f64 - 0.5 + du / 4.0, v as f64 - 0.5 + dv / 4.0);
            }
            let g = sum / 16.0 + rng.gen_range(-3.0..3.0);
            *img.at_2d_mut::<u8>(v, u).unwrap() = g.round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}

/// Twelve views of the board, tilted up to 30° every way, written as PNGs into `dir`.
fn synthetic_boards(dir: &Path, seed: u64) -> Vec<PathBuf> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut files = Vec::new();
    for i in 0..12 {
        let rot = [
            rng.gen_range(-30.0..30.0),
            rng.gen_range(-30.0..30.0),
            rng.gen_range(-15.0..15.0),
        ];
        let z = rng.gen_range(0.45..0.65);
        let centre = [rng.gen_range(-0.06..0.06), rng.gen_range(-0.04..0.04), z];
        let img = render_board(rot, centre, &mut rng);
        let f = dir.join(format!("board{i:02}.png"));
        opencv::imgcodecs::imwrite(&f.to_string_lossy(), &img, &Vector::new()).unwrap();
        files.push(f);
    }
    files
}

#[test]
fn boards_rendered_through_a_known_camera_give_that_camera_back() {
    for seed in [1, 2] {
        let dir = tempfile::tempdir().unwrap();
        synthetic_boards(dir.path(), seed);
        let pattern = format!("{}/board*.png", dir.path().display());
        let res = calibrate(&["--images", &pattern, "--board", "9x6", "--square-mm", "25"]);
        let out = String::from_utf8_lossy(&res.stdout);
        assert!(
            res.status.success(),
            "seed {seed}: {out}\n{}",
            String::from_utf8_lossy(&res.stderr)
        );
        println!("seed {seed}:\n{out}");
        // Stated tolerance: focal lengths within 0.5 %, principal point within 2 px.
        for (key, want) in [("fx", K[0]), ("fy", K[1])] {
            let got = value(&out, key);
            assert!(
                (got / want - 1.0).abs() < 0.005,
                "seed {seed}: {key} {got} vs {want}\n{out}"
            );
        }
        for (key, want) in [("cx", K[2]), ("cy", K[3])] {
            let got = value(&out, key);
            assert!(
                (got - want).abs() < 2.0,
                "seed {seed}: {key} {got} vs {want}\n{out}"
            );
        }
        assert!(value(&out, "rms_px") < 0.3, "{out}");
    }
}

#[test]
fn images_without_a_board_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut names = Vec::new();
    for i in 0..4 {
        let mut img = Mat::new_rows_cols_with_default(240, 320, CV_8UC1, 0.into()).unwrap();
        for v in 0..240 {
            for u in 0..320 {
                *img.at_2d_mut::<u8>(v, u).unwrap() = rng.gen();
            }
        }
        let f = dir.path().join(format!("wall{i}.png"));
        opencv::imgcodecs::imwrite(&f.to_string_lossy(), &img, &Vector::new()).unwrap();
        names.push(f);
    }
    // Not an image at all, though named like one.
    let broken = dir.path().join("broken.png");
    std::fs::write(&broken, b"not a png").unwrap();
    names.push(broken);
    let pattern = format!("{}/*.png", dir.path().display());
    let res = calibrate(&["--images", &pattern, "--board", "9x6", "--square-mm", "25"]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(!res.status.success(), "{err}");
    assert!(err.contains("the board was found in 0 image(s)"), "{err}");
    for n in &names {
        assert!(
            err.contains(&n.display().to_string()),
            "{} not named:\n{err}",
            n.display()
        );
    }
    assert!(err.contains("not an image OpenCV can read"), "{err}");
    // A pattern that matches nothing says so.
    let none = format!("{}/*.jpg", dir.path().display());
    let res = calibrate(&["--images", &none, "--board", "9x6", "--square-mm", "25"]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        !res.status.success() && err.contains("matches no file"),
        "{err}"
    );
}

/// The text of `[section]` up to the next table header, and everything else.
fn split_section(text: &str, header: &str) -> (String, String) {
    let start = text.find(header).unwrap();
    let rest = &text[start + header.len()..];
    let end = rest
        .find("\n[")
        .map_or(text.len(), |e| start + header.len() + e + 1);
    (
        text[start..end].to_string(),
        format!("{}{}", &text[..start], &text[end..]),
    )
}

#[test]
fn write_changes_only_the_camera_values_and_keeps_comments() {
    let dir = tempfile::tempdir().unwrap();
    let boards = dir.path().join("boards");
    std::fs::create_dir(&boards).unwrap();
    synthetic_boards(&boards, 3);
    let original = std::fs::read_to_string(common::demo_profile())
        .unwrap()
        .replace(
            "[camera]\nfx = 230.0\n",
            "[camera]\n# Calibrated on the bench, 2026-03.\nfx = 230.0   # pixels\n",
        );
    assert!(original.contains("# Calibrated on the bench"));
    let profile = dir.path().join("pipe.toml");
    std::fs::write(&profile, &original).unwrap();
    let pattern = format!("{}/board*.png", boards.display());
    let res = calibrate(&[
        "--images",
        &pattern,
        "--board",
        "9x6",
        "--square-mm",
        "25",
        "--write",
        &profile.to_string_lossy(),
    ]);
    let out = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let written = std::fs::read_to_string(&profile).unwrap();
    let (cam_before, rest_before) = split_section(&original, "[camera]\n");
    let (cam_after, rest_after) = split_section(&written, "[camera]\n");
    assert_eq!(
        rest_before, rest_after,
        "outside [camera] must be byte-identical"
    );
    assert!(
        cam_after.contains("# Calibrated on the bench, 2026-03.\n"),
        "{cam_after}"
    );
    let fx = value(&out, "fx");
    assert!(
        cam_after.contains(&format!("fx = {fx}   # pixels\n")),
        "{cam_before}\n→\n{cam_after}"
    );
    assert!(cam_after.contains("width = 640\n") && cam_after.contains("height = 480\n"));
    let check = Command::new(BIN)
        .args(["profile", "check"])
        .arg(&profile)
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let p = pipescout::profile::Profile::load(&profile).unwrap();
    assert!((p.camera.fx / K[0] - 1.0).abs() < 0.005, "{:?}", p.camera);
}
