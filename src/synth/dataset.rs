//! `pipescout synth --defect-images N`: a defect detector's training set. Each image is its
//! own pipe (a random look, water, lamp and camera mount from the seed) with zero to three
//! defects of the six classes placed ahead of the camera at random distances, clock
//! positions, sizes and shades, written as JPEG with a YOLO label file (`class cx cy w h`,
//! normalised). A defect's box is where the image changes when that defect alone is taken
//! out of the scene, so water, debris and the image edge occlude it as they really do.
//! Deterministic for a seed; the training script and the detector's tests both use it.

use super::render::{CameraPose, Intrinsics, SceneDefect};
use super::{finish_image, world, world_rng, Variation};
use crate::profile::{Profile, DEFECT_CLASSES};
use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::Path;

/// A pixel belongs to a defect when taking the defect out changes it by more than this (of
/// 255): the renderer is exact before noise, so anything above rounding is the defect.
const CHANGE_LEVELS: i32 = 4;
/// A defect showing fewer pixels than this is not labelled (a few pixels at the image edge
/// or behind water are not something a detector should be asked to find).
const MIN_PIXELS: usize = 12;
/// The pipe sizes the set is drawn in, mm.
const PIPE_DIAMETERS_MM: [f64; 5] = [225.0, 300.0, 450.0, 600.0, 900.0];
/// How far ahead of the camera defects are placed, m.
const AHEAD_M: (f64, f64) = (0.4, 2.6);

/// One labelled defect in an image: its class index (into [`DEFECT_CLASSES`]) and box,
/// pixels, `x1`/`y1` exclusive.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthBox {
    pub class_id: usize,
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    /// Pixels of the image the defect shows in.
    pub pixels: usize,
    /// Distance from the camera along the pipe to the defect's middle, m.
    pub ahead_m: f64,
}

impl TruthBox {
    /// The YOLO label line: class, centre and size normalised by the image size.
    pub fn yolo_line(&self, width: u32, height: u32) -> String {
        let (w, h) = (width as f64, height as f64);
        let cx = (self.x0 + self.x1) as f64 / 2.0 / w;
        let cy = (self.y0 + self.y1) as f64 / 2.0 / h;
        let bw = (self.x1 - self.x0) as f64 / w;
        let bh = (self.y1 - self.y0) as f64 / h;
        format!("{} {cx:.6} {cy:.6} {bw:.6} {bh:.6}", self.class_id)
    }
}

/// One rendered image of the set: the JPEG bytes, its boxes, its size.
pub struct DefectImage {
    pub jpeg: Vec<u8>,
    pub boxes: Vec<TruthBox>,
    pub width: u32,
    pub height: u32,
}

/// Sizes (the renderer's `size_m`) each class is drawn at: (min, max).
fn size_range(class: &str) -> (f64, f64) {
    match class {
        "crack" => (0.3, 1.0),
        "settled_deposit" => (0.4, 1.0),
        "obstacle" => (0.3, 0.9),
        "intruding_connection" => (0.2, 0.6),
        _ => (0.3, 0.8),
    }
}

/// Image `index` of the set with `seed`: the same pair always renders the same image.
/// `look` forces a wall family ("concrete", …); None draws one per image.
pub fn render_defect_image(
    profile: &Profile,
    seed: u64,
    index: u64,
    look: Option<&str>,
) -> Result<DefectImage> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1000 + index);
    // Pipes of every common size: the same camera sees a defect larger in a narrow pipe.
    let mut profile = profile.clone();
    profile.pipe.diameter_mm = PIPE_DIAMETERS_MM[rng.gen_range(0..PIPE_DIAMETERS_MM.len())];
    let profile = &profile;
    let mut wrng = world_rng(seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let mut params = profile.synth.clone().unwrap_or_default();
    params.defects.clear();
    let family = world::pick_family(look.unwrap_or("random"), &mut rng)
        .with_context(|| format!("unknown look {look:?}"))?;
    let mut world = world::build(
        profile,
        &params,
        Variation::World,
        family,
        &mut rng,
        &mut wrng,
    );
    let z_cam = camera_chainage(profile, &world, &mut rng)?;
    let r = world.scene.radius_m;
    let m = world.mount;
    let pose = CameraPose {
        z_m: z_cam,
        x_m: m.x_m + rng.gen_range(-0.1..0.1) * r,
        y_m: m.y_m + rng.gen_range(-0.1..0.1) * r,
        yaw_rad: m.yaw_rad + rng.gen_range(-0.04..0.04),
        pitch_rad: m.pitch_rad + rng.gen_range(-0.04..0.04),
        // The lamp's power is in the look; this is the camera's gain on top.
        gain: rng.gen_range(0.7..1.4),
    };
    world.scene.defects = place_defects(z_cam, &mut rng);
    // World debris is a deposit in all but name: left in, it would be an unlabelled one.
    world.scene.debris.clear();
    let k = Intrinsics::of(&profile.camera);
    let mut full = Vec::new();
    world.scene.render(&pose, &k, &mut full);
    // The boxes are of the defect itself, not of its mirror image in the water: both
    // renders they are found from leave the mirror out.
    let reflect = std::mem::replace(&mut world.scene.water.reflect, 0.0);
    let mut direct = Vec::new();
    if reflect > 0.0 {
        world.scene.render(&pose, &k, &mut direct);
    } else {
        direct.clone_from(&full);
    }
    let all = world.scene.defects.clone();
    let mut boxes = Vec::new();
    let mut without = Vec::new();
    for (i, d) in all.iter().enumerate() {
        world.scene.defects = all
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, d)| d.clone())
            .collect();
        world.scene.render(&pose, &k, &mut without);
        if let Some(mut b) = changed_box(&direct, &without, k.width, k.height) {
            b.class_id = DEFECT_CLASSES
                .iter()
                .position(|(c, _)| *c == d.class)
                .unwrap_or(0);
            b.ahead_m = d.z_m - z_cam;
            boxes.push(b);
        }
    }
    let quality = params.jpeg_quality as i32;
    let jpeg = finish_image(&full, &k, &world.scene.look, quality, &mut rng)?;
    Ok(DefectImage {
        jpeg,
        boxes,
        width: k.width as u32,
        height: k.height as u32,
    })
}

/// A chainage for the camera with 4 m of plain pipe ahead (no chamber in view).
fn camera_chainage(profile: &Profile, world: &world::World, rng: &mut impl Rng) -> Result<f64> {
    let start = profile.start_chainage_m();
    let end = profile
        .manholes
        .last()
        .map_or(start + profile.pipe.length_m, |m| m.chainage_m);
    let clear = |z: f64| {
        world
            .chambers
            .iter()
            .all(|c| c.z1_m < z - 0.3 || c.z0_m > z + AHEAD_M.1 + 1.0)
    };
    for _ in 0..200 {
        let z = rng.gen_range(start..end.max(start + 1.0));
        if clear(z) {
            return Ok(z);
        }
    }
    anyhow::bail!(
        "pipe {:?} has no {:.0} m of plain pipe between its chambers to place defects in",
        profile.pipe.name,
        AHEAD_M.1 + 1.3
    )
}

/// Zero to three defects ahead of the camera, apart from each other along the pipe.
fn place_defects(z_cam: f64, rng: &mut impl Rng) -> Vec<SceneDefect> {
    let n = match rng.gen_range(0..20) {
        0..=1 => 0,
        2..=9 => 1,
        10..=16 => 2,
        _ => 3,
    };
    let mut out: Vec<SceneDefect> = Vec::new();
    for _ in 0..n * 4 {
        if out.len() == n {
            break;
        }
        let class = DEFECT_CLASSES[rng.gen_range(0..DEFECT_CLASSES.len())].0;
        let (lo, hi) = size_range(class);
        let size_m = rng.gen_range(lo..hi);
        let z_m = z_cam + rng.gen_range(AHEAD_M.0..AHEAD_M.1);
        let clock = rng.gen_range(0.0..12.0f64);
        let apart = out
            .iter()
            .all(|o| (o.z_m - z_m).abs() > 0.5 * (o.size_m + size_m) + 0.1);
        if apart {
            out.push(SceneDefect {
                class: class.to_string(),
                z_m,
                clock_rad: clock / 12.0 * std::f64::consts::TAU,
                size_m,
                shade: rng.gen_range(0.7..1.3),
            });
        }
    }
    out
}

/// The box of the pixels that differ between two renders, if enough do.
fn changed_box(a: &[u8], b: &[u8], width: usize, height: usize) -> Option<TruthBox> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    let mut pixels = 0;
    for y in 0..height {
        for x in 0..width {
            let i = (y * width + x) * 3;
            let changed = (0..3).any(|c| (a[i + c] as i32 - b[i + c] as i32).abs() > CHANGE_LEVELS);
            if changed {
                pixels += 1;
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
            }
        }
    }
    (pixels >= MIN_PIXELS && x1 - x0 >= 2 && y1 - y0 >= 2).then_some(TruthBox {
        class_id: 0,
        x0: x0 as u32,
        y0: y0 as u32,
        x1: x1 as u32,
        y1: y1 as u32,
        pixels,
        ahead_m: 0.0,
    })
}

#[derive(Debug, Clone)]
pub struct DatasetSummary {
    pub images: u64,
    pub boxes: u64,
    pub seconds: f64,
}

/// Write `images` images of the set with `seed` into `out` (`images/`, `labels/`,
/// `classes.txt`, `boxes.csv`). `out` must not already hold a set.
pub fn write_defect_dataset(
    profile: &Profile,
    out: &Path,
    seed: u64,
    images: u64,
    look: Option<&str>,
) -> Result<DatasetSummary> {
    let started = std::time::Instant::now();
    if out.join("classes.txt").exists() {
        anyhow::bail!(
            "{}: already holds a defect set; choose an empty directory",
            out.display()
        );
    }
    for sub in ["images", "labels"] {
        std::fs::create_dir_all(out.join(sub))
            .with_context(|| format!("{}: cannot create", out.join(sub).display()))?;
    }
    let names: Vec<&str> = DEFECT_CLASSES.iter().map(|(c, _)| *c).collect();
    std::fs::write(out.join("classes.txt"), names.join("\n") + "\n")?;
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("boxes.csv"))?);
    writeln!(csv, "image,class,x0,y0,x1,y1,pixels,ahead_m")?;
    let mut n_boxes = 0;
    for i in 0..images {
        let img = render_defect_image(profile, seed, i, look)?;
        let stem = format!("{i:06}");
        std::fs::write(out.join("images").join(format!("{stem}.jpg")), &img.jpeg)?;
        let mut label = String::new();
        for b in &img.boxes {
            label += &b.yolo_line(img.width, img.height);
            label.push('\n');
            writeln!(
                csv,
                "{stem},{},{},{},{},{},{},{:.3}",
                names[b.class_id], b.x0, b.y0, b.x1, b.y1, b.pixels, b.ahead_m
            )?;
        }
        n_boxes += img.boxes.len() as u64;
        std::fs::write(out.join("labels").join(format!("{stem}.txt")), label)?;
    }
    csv.flush()?;
    Ok(DatasetSummary {
        images,
        boxes: n_boxes,
        seconds: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_and_index_render_the_same_image_and_boxes() {
        let p = Profile::demo();
        let a = render_defect_image(&p, 5, 3, None).expect("renders");
        let b = render_defect_image(&p, 5, 3, None).expect("renders");
        assert_eq!(a.jpeg, b.jpeg);
        assert_eq!(a.boxes, b.boxes);
    }

    #[test]
    fn boxes_lie_inside_the_image_and_label_lines_are_normalised() {
        let p = Profile::demo();
        let mut seen = 0;
        for i in 0..12 {
            let img = render_defect_image(&p, 11, i, None).expect("renders");
            for b in &img.boxes {
                seen += 1;
                assert!(b.x1 <= img.width && b.y1 <= img.height && b.x0 < b.x1 && b.y0 < b.y1);
                let line = b.yolo_line(img.width, img.height);
                let v: Vec<f64> = line
                    .split(' ')
                    .skip(1)
                    .map(|t| t.parse().expect("number"))
                    .collect();
                assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{line}");
            }
        }
        assert!(seen >= 6, "12 images should hold several visible defects");
    }

    #[test]
    fn a_box_is_where_the_image_changes() {
        let w = 10;
        let a = vec![100u8; w * w * 3];
        let mut b = a.clone();
        for y in 2..5 {
            for x in 3..8 {
                b[(y * w + x) * 3 + 1] = 20;
            }
        }
        let bx = changed_box(&a, &b, w, w).expect("15 pixels changed");
        assert_eq!((bx.x0, bx.y0, bx.x1, bx.y1, bx.pixels), (3, 2, 8, 5, 15));
        assert!(changed_box(&a, &a, w, w).is_none());
    }
}
