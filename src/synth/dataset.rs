//! `pipescout synth --defect-images N`: a defect detector's training set. Each image is its
//! own pipe (a random look, water, lamp and camera mount from the seed) with zero to three
//! defects of the six classes placed ahead of the camera at random distances, clock
//! positions, sizes and shades, written as JPEG with a YOLO label file (`class cx cy w h`,
//! normalised). A defect's box is where the image changes when that defect alone is taken
//! out of the scene, so water, debris and the image edge occlude it as they really do.
//!
//! What a camera in a real pipe sees that is *not* a defect is in the set too, unlabelled,
//! as negatives and as context: joints of every look (sockets, grooves, bright sealing
//! rings, partial rings, rings at a high water line), joints close ahead with no defect
//! near, side connections (the world's laterals), and views into a chamber from 0–3 m
//! before its mouth (the chamber, its benching, the far pipe's mouth), where defects lie only
//! in the pipe before the mouth. A detector that never saw these takes them for defects.
//! Deterministic for a seed; the training script and the detector's tests both use it.

use super::look::JointLook;
use super::render::{CameraPose, Intrinsics, Scene, SceneDefect};
use super::{finish_image, world, world_rng, Variation};
use crate::profile::{Profile, DEFECT_CLASSES};
use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::Path;

/// A pixel belongs to a defect when taking the defect out changes it by more than this (of
/// 255): the renderer is exact before noise, so anything above rounding is the defect.
pub(super) const CHANGE_LEVELS: i32 = 4;
/// A defect showing fewer pixels than this is not labelled (a few pixels at the image edge
/// or behind water are not something a detector should be asked to find).
pub(super) const MIN_PIXELS: usize = 12;
/// The pipe sizes the set is drawn in, mm.
const PIPE_DIAMETERS_MM: [f64; 5] = [225.0, 300.0, 450.0, 600.0, 900.0];
/// How far ahead of the camera defects are placed, m.
const AHEAD_M: (f64, f64) = (0.4, 2.6);
/// Joint spacings the set is drawn with, m (short pipes show several joints ahead).
const JOINT_SPACING_M: (f64, f64) = (1.0, 3.0);
/// How far before a chamber's incoming mouth a chamber view's camera stands, m.
const CHAMBER_VIEW_M: (f64, f64) = (0.0, 3.0);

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

/// What an image looks at besides its defects (drawn per image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Plain pipe ahead, defects anywhere in 0.4–2.6 m.
    Pipe,
    /// A joint 0.3–1.6 m ahead; half of these hold no defect at all.
    Joint,
    /// The camera 0–3 m before a chamber's incoming mouth; defects only in the pipe before it.
    Chamber,
}

impl View {
    fn draw(rng: &mut impl Rng) -> View {
        match rng.gen_range(0..20) {
            0..=4 => View::Chamber,
            5..=7 => View::Joint,
            _ => View::Pipe,
        }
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
    Ok(render_defect_view(profile, seed, index, look)?.0)
}

/// [`render_defect_image`] and the [`View`] it was drawn with.
pub fn render_defect_view(
    profile: &Profile,
    seed: u64,
    index: u64,
    look: Option<&str>,
) -> Result<(DefectImage, View)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1000 + index);
    // Pipes of every common size: the same camera sees a defect larger in a narrow pipe.
    let mut profile = profile.clone();
    profile.pipe.diameter_mm = PIPE_DIAMETERS_MM[rng.gen_range(0..PIPE_DIAMETERS_MM.len())];
    // Pipes of every common length, so one image may show several joints ahead.
    profile.pipe.joint_spacing_m = Some(rng.gen_range(JOINT_SPACING_M.0..JOINT_SPACING_M.1));
    for s in &mut profile.segments {
        s.joint_spacing_m = None;
    }
    let view = View::draw(&mut rng);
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
    restyle_rings(&mut world.scene.joints, &mut rng);
    // Now and then a high water line, under which the lower part of every ring is lost.
    if rng.gen_bool(0.15) {
        world.scene.water.level_frac = rng.gen_range(0.35..0.5);
    }
    let (z_cam, ahead_max_m) = match view {
        View::Chamber => chamber_view(&world, &mut rng)?,
        View::Joint => joint_view(profile, &world, &mut rng)?,
        View::Pipe => (camera_chainage(profile, &world, &mut rng)?, AHEAD_M.1),
    };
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
    let negative = view == View::Joint && rng.gen_bool(0.5);
    world.scene.defects = if negative {
        Vec::new()
    } else {
        place_defects(z_cam, ahead_max_m, &mut rng)
    };
    // World debris is a deposit in all but name: left in, it would be an unlabelled one.
    world.scene.debris.clear();
    let k = Intrinsics::of(&profile.camera);
    let mut full = Vec::new();
    world.scene.render(&pose, &k, &mut full);
    let boxes = truth_boxes(&mut world.scene, &pose, &k, &full, z_cam);
    let quality = params.jpeg_quality as i32;
    let jpeg = finish_image(&full, &k, &world.scene.look, quality, &mut rng)?;
    let img = DefectImage {
        jpeg,
        boxes,
        width: k.width as u32,
        height: k.height as u32,
    };
    Ok((img, view))
}

/// The box of each defect of `scene` as seen from `pose`: where the image (`full`, as
/// rendered) changes when that defect alone is taken out.
fn truth_boxes(
    scene: &mut Scene,
    pose: &CameraPose,
    k: &Intrinsics,
    full: &[u8],
    z_cam: f64,
) -> Vec<TruthBox> {
    // The boxes are of the defect itself, not of its mirror image in the water: both
    // renders they are found from leave the mirror out.
    let reflect = std::mem::replace(&mut scene.water.reflect, 0.0);
    let mut direct = Vec::new();
    if reflect > 0.0 {
        scene.render(pose, k, &mut direct);
    } else {
        direct.extend_from_slice(full);
    }
    let all = scene.defects.clone();
    let mut boxes = Vec::new();
    let mut without = Vec::new();
    for (i, d) in all.iter().enumerate() {
        scene.defects = all_but(&all, i);
        scene.render(pose, k, &mut without);
        if let Some(mut b) = changed_box(&direct, &without, k.width, k.height) {
            b.class_id = DEFECT_CLASSES
                .iter()
                .position(|(c, _)| *c == d.class)
                .unwrap_or(0);
            b.ahead_m = d.z_m - z_cam;
            boxes.push(b);
        }
    }
    scene.defects = all;
    scene.water.reflect = reflect;
    boxes
}

/// Give the rings of one image a look the world's joints rarely have: one style per pipe
/// (its joints are alike), each joint jittered, some only partly visible at any angle.
fn restyle_rings(rings: &mut [(f64, JointLook)], rng: &mut impl Rng) {
    let style = rng.gen_range(0..5);
    for (_, jl) in rings.iter_mut() {
        let s = if style == 4 {
            rng.gen_range(1..4)
        } else {
            style
        };
        match s {
            // A bright sealing ring or mortar band beside the gap.
            1 => {
                jl.band_m = rng.gen_range(0.02..0.07);
                jl.band_gain = rng.gen_range(1.5..2.3);
            }
            // A socket: a wide, deep, dark gap.
            2 => {
                jl.gap_m = rng.gen_range(0.025..0.06);
                jl.gap_albedo = rng.gen_range(0.05..0.3);
                jl.band_m = rng.gen_range(0.0..0.03);
            }
            // A groove: a fine gap in a darker band.
            3 => {
                jl.gap_m = rng.gen_range(0.004..0.012);
                jl.gap_albedo = rng.gen_range(0.3..0.7);
                jl.band_m = rng.gen_range(0.01..0.04);
                jl.band_gain = rng.gen_range(0.55..0.85);
            }
            // As the world drew it.
            _ => {}
        }
        if rng.gen_bool(0.3) {
            jl.coverage = rng.gen_range(0.3..0.9);
            jl.hidden_start = rng.gen_range(0.0..std::f32::consts::TAU);
        }
    }
}

/// The camera 0–3 m before the incoming mouth of a chamber (one with a pipe upstream of it)
/// and how far ahead defects may lie: in the pipe, short of the mouth.
fn chamber_view(world: &world::World, rng: &mut impl Rng) -> Result<(f64, f64)> {
    let n = world.chambers.len();
    anyhow::ensure!(
        n >= 2,
        "the profile has {n} manholes: a chamber view needs a pipe between two"
    );
    let c = &world.chambers[rng.gen_range(1..n)];
    let before_m = rng.gen_range(CHAMBER_VIEW_M.0..CHAMBER_VIEW_M.1);
    let z_cam = c.z0_m - before_m;
    Ok((z_cam, (before_m - 0.25).min(AHEAD_M.1)))
}

/// The camera with a joint 0.3–1.6 m ahead and plain pipe up to the defects' range.
fn joint_view(profile: &Profile, world: &world::World, rng: &mut impl Rng) -> Result<(f64, f64)> {
    let joints = world.joint_chainages();
    for _ in 0..50 {
        let Some(j) = joints.get(rng.gen_range(0..joints.len().max(1))) else {
            break;
        };
        let z = j - rng.gen_range(0.3..1.6);
        if clear_ahead(world, z) {
            return Ok((z, AHEAD_M.1));
        }
    }
    Ok((camera_chainage(profile, world, rng)?, AHEAD_M.1))
}

/// No chamber from 0.3 m behind the camera to 1 m beyond the defects' range.
fn clear_ahead(world: &world::World, z: f64) -> bool {
    world
        .chambers
        .iter()
        .all(|c| c.z1_m < z - 0.3 || c.z0_m > z + AHEAD_M.1 + 1.0)
}

/// A chainage for the camera with 4 m of plain pipe ahead (no chamber in view).
fn camera_chainage(profile: &Profile, world: &world::World, rng: &mut impl Rng) -> Result<f64> {
    let start = profile.start_chainage_m();
    let end = profile
        .manholes
        .last()
        .map_or(start + profile.pipe.length_m, |m| m.chainage_m);
    for _ in 0..200 {
        let z = rng.gen_range(start..end.max(start + 1.0));
        if clear_ahead(world, z) {
            return Ok(z);
        }
    }
    anyhow::bail!(
        "pipe {:?} has no {:.0} m of plain pipe between its chambers to place defects in",
        profile.pipe.name,
        AHEAD_M.1 + 1.3
    )
}

/// Zero to three defects from 0.4 m to `ahead_max_m` ahead of the camera, apart from each
/// other along the pipe (none when that range is too short to hold one).
fn place_defects(z_cam: f64, ahead_max_m: f64, rng: &mut impl Rng) -> Vec<SceneDefect> {
    let n = match rng.gen_range(0..20) {
        0..=1 => 0,
        2..=9 => 1,
        10..=16 => 2,
        _ => 3,
    };
    let mut out: Vec<SceneDefect> = Vec::new();
    if ahead_max_m < AHEAD_M.0 + 0.2 {
        return out;
    }
    for _ in 0..n * 4 {
        if out.len() == n {
            break;
        }
        let class = DEFECT_CLASSES[rng.gen_range(0..DEFECT_CLASSES.len())].0;
        let (lo, hi) = size_range(class);
        // Near a chamber mouth a defect must end before it.
        let size_m = rng.gen_range(lo..hi).min(ahead_max_m - AHEAD_M.0);
        let z_m = z_cam + rng.gen_range(AHEAD_M.0..ahead_max_m - 0.5 * size_m);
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

/// The defects without the `i`-th: the scene a defect's pixels are found against.
pub(super) fn all_but(defects: &[SceneDefect], i: usize) -> Vec<SceneDefect> {
    let others = defects.iter().enumerate().filter(|(j, _)| *j != i);
    others.map(|(_, d)| d.clone()).collect()
}

/// The box of the pixels that differ between two renders, if enough do.
pub(super) fn changed_box(a: &[u8], b: &[u8], width: usize, height: usize) -> Option<TruthBox> {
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
    let mut views = std::io::BufWriter::new(std::fs::File::create(out.join("views.csv"))?);
    writeln!(views, "image,view,boxes")?;
    let mut n_boxes = 0;
    for i in 0..images {
        let (img, view) = render_defect_view(profile, seed, i, look)?;
        let stem = format!("{i:06}");
        writeln!(views, "{stem},{view:?},{}", img.boxes.len())?;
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
    views.flush()?;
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
    fn the_set_shows_chambers_and_joints_and_keeps_defects_out_of_chambers() {
        let p = Profile::demo();
        let mut seen = std::collections::BTreeMap::new();
        let mut empty = 0;
        for i in 0..60 {
            let (img, view) = render_defect_view(&p, 13, i, None).expect("renders");
            *seen.entry(format!("{view:?}")).or_insert(0) += 1;
            empty += img.boxes.is_empty() as usize;
            if view == View::Chamber {
                // The camera stands at most 3 m before the mouth: nothing labelled lies
                // beyond it.
                assert!(img.boxes.iter().all(|b| b.ahead_m < 3.0), "image {i}");
            }
        }
        assert_eq!(seen.len(), 3, "{seen:?}");
        assert!(empty >= 6, "{empty} of 60 images are negatives");
    }

    #[test]
    fn a_chamber_view_stands_before_a_mouth_and_keeps_defects_short_of_it() {
        let p = Profile::demo();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut wrng = world_rng(3);
        let params = p.synth.clone().unwrap_or_default();
        let w = world::build(
            &p,
            &params,
            Variation::World,
            world::pick_family("concrete", &mut rng).unwrap(),
            &mut rng,
            &mut wrng,
        );
        for _ in 0..50 {
            let (z, ahead) = chamber_view(&w, &mut rng).expect("a view");
            let mouth = w
                .chambers
                .iter()
                .find(|c| c.z0_m >= z)
                .expect("a mouth ahead");
            assert!(mouth.z0_m - z <= 3.0 + 1e-9);
            for d in place_defects(z, ahead, &mut rng) {
                assert!(
                    d.z_m + d.size_m / 2.0 <= mouth.z0_m,
                    "{d:?} at mouth {}",
                    mouth.z0_m
                );
            }
        }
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
