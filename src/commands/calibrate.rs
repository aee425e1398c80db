//! `pipescout calibrate --images GLOB --board COLSxROWS --square-mm S [--write PROFILE]`:
//! chessboard calibration of the survey camera from a set of photos of a printed board.
//! Prints K, the distortion, the RMS and per-image reprojection errors and every image
//! refused (board not found, unreadable, another size); with `--write` it rewrites only the
//! profile's `[camera]` values in place (toml_edit keeps comments, order and every other
//! section byte for byte) and refuses to write a result the profile check would reject.
//! The calibration itself is `perception::geometry::calibration`.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::perception::geometry::calibration::{calibrate, read_grey, Board, Calibration, Refusal};
use crate::profile::Profile;

/// The command's arguments, as parsed by `main.rs`.
#[derive(Debug, Clone)]
pub struct CalibrateArgs {
    /// A glob pattern (`shots/*.jpg`), expanded here (quoted, the shell leaves it alone).
    pub images: String,
    /// `COLSxROWS` inner corners.
    pub board: String,
    pub square_mm: f64,
    /// Profile whose `[camera]` section is rewritten with the result.
    pub write: Option<PathBuf>,
}

/// Run the calibration and print its report on `out`.
pub fn run(args: &CalibrateArgs, out: &mut impl Write) -> Result<Calibration> {
    let board = Board::parse(&args.board, args.square_mm).map_err(anyhow::Error::msg)?;
    let files = expand(&args.images)?;
    let (images, unreadable) = read_all(&files)?;
    let mut cal = calibrate(&images, &board).map_err(|e| {
        let mut msg = format!("calibrate {}: {e}", args.images);
        for r in &unreadable {
            msg.push_str(&format!("\n  refused {}: {}", r.name, r.reason));
        }
        anyhow::anyhow!(msg)
    })?;
    cal.refused.extend(unreadable);
    write_report(&cal, &board, files.len(), out)?;
    if let Some(profile) = &args.write {
        write_camera(profile, &cal)?;
        writeln!(out, "wrote [camera] of {}", profile.display())?;
    }
    Ok(cal)
}

/// The files the pattern names, sorted; an error when it names none.
fn expand(pattern: &str) -> Result<Vec<PathBuf>> {
    let paths = glob::glob(pattern).with_context(|| format!("--images {pattern:?}"))?;
    let mut files = Vec::new();
    for p in paths {
        let p = p.with_context(|| format!("--images {pattern:?}"))?;
        if p.is_file() {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        bail!("--images {pattern:?} matches no file");
    }
    Ok(files)
}

type Named = Vec<(String, opencv::core::Mat)>;

/// Every file as a grey image, and the files OpenCV could not read as one.
fn read_all(files: &[PathBuf]) -> Result<(Named, Vec<Refusal>)> {
    let mut images = Vec::new();
    let mut refused = Vec::new();
    for f in files {
        let name = f.display().to_string();
        match read_grey(f).with_context(|| format!("reading {name}"))? {
            Some(m) => images.push((name, m)),
            None => refused.push(Refusal {
                name,
                reason: "not an image OpenCV can read".into(),
            }),
        }
    }
    Ok((images, refused))
}

fn write_report(
    cal: &Calibration,
    board: &Board,
    files: usize,
    out: &mut impl Write,
) -> Result<()> {
    writeln!(
        out,
        "calibrated from {} of {files} images ({}x{} inner corners, {} mm squares), {}×{} px",
        cal.per_image.len(),
        board.cols,
        board.rows,
        board.square_mm,
        cal.width,
        cal.height
    )?;
    writeln!(out, "fx = {:.4}", cal.fx)?;
    writeln!(out, "fy = {:.4}", cal.fy)?;
    writeln!(out, "cx = {:.4}", cal.cx)?;
    writeln!(out, "cy = {:.4}", cal.cy)?;
    let d = cal.dist.map(|v| format!("{v:.6}")).join(", ");
    writeln!(out, "dist = [{d}]   # k1 k2 p1 p2 k3")?;
    writeln!(out, "rms_px = {:.4}", cal.rms_px)?;
    writeln!(out, "per image (RMS reprojection error):")?;
    for e in &cal.per_image {
        writeln!(out, "  {}  {:.3} px", e.name, e.rms_px)?;
    }
    if !cal.refused.is_empty() {
        writeln!(out, "refused ({}, not used):", cal.refused.len())?;
        for r in &cal.refused {
            writeln!(out, "  {}: {}", r.name, r.reason)?;
        }
    }
    Ok(())
}

/// Replace the profile's `[camera]` values with the calibration's, keeping everything else
/// of the file as it was; the result must pass the profile check before it is written.
pub fn write_camera(path: &Path, cal: &Calibration) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let updated = with_camera(&text, cal).with_context(|| format!("{}", path.display()))?;
    Profile::from_toml_str(&updated, &path.display().to_string()).with_context(|| {
        format!(
            "{} would not pass the profile check with this calibration; not written",
            path.display()
        )
    })?;
    // Written beside and renamed over, so a crash never leaves half a profile.
    let tmp = path.with_extension("toml.calibrate-tmp");
    std::fs::write(&tmp, &updated).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("replacing {}", path.display()))?;
    Ok(())
}

/// The profile text with `[camera]`'s fx fy cx cy dist width height set (the section is
/// added when missing). Each value keeps the comment that followed it on its line.
pub fn with_camera(text: &str, cal: &Calibration) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = text.parse().context("not valid TOML")?;
    let camera = doc
        .entry("camera")
        .or_insert_with(|| toml_edit::Item::Table(toml_edit::Table::new()))
        .as_table_like_mut()
        .context("`camera` is not a table")?;
    let round = |v: f64, places: i32| {
        let s = 10f64.powi(places);
        (v * s).round() / s
    };
    let mut dist = toml_edit::Array::new();
    for d in cal.dist {
        dist.push(round(d, 6));
    }
    let values: [(&str, toml_edit::Value); 7] = [
        ("fx", round(cal.fx, 4).into()),
        ("fy", round(cal.fy, 4).into()),
        ("cx", round(cal.cx, 4).into()),
        ("cy", round(cal.cy, 4).into()),
        ("dist", dist.into()),
        ("width", i64::from(cal.width).into()),
        ("height", i64::from(cal.height).into()),
    ];
    for (key, mut value) in values {
        match camera.get_mut(key).and_then(|i| i.as_value_mut()) {
            Some(old) => {
                // The new value in the old one's place, with its spacing and comment.
                *value.decor_mut() = old.decor().clone();
                *old = value;
            }
            None => {
                camera.insert(key, toml_edit::Item::Value(value));
            }
        }
    }
    Ok(doc.to_string())
}
