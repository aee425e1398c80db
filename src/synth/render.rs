//! Per-pixel ray casting into the pipe: a forward camera inside a cylinder of radius R,
//! a lamp at the camera with inverse-square falloff (so the far pipe is dark), a faint wall
//! texture, joints, manhole chambers, water at the invert and defects. Output is an 8-bit
//! BGR image buffer; noise, blur and JPEG are applied by the caller.

use super::look::{JointLook, Look};

#[derive(Debug, Clone)]
pub struct SceneDefect {
    pub class: String,
    pub z_m: f64,
    /// Angle around the pipe, radians, 0 = top (12 o'clock), clockwise looking downstream.
    pub clock_rad: f64,
    pub size_m: f64,
    /// How light or dark this one is against its class's usual colour (1 = as usual).
    pub shade: f32,
}

/// A manhole chamber: from `z0_m` (the incoming pipe's mouth) to `z1_m` (the outgoing one).
#[derive(Debug, Clone)]
pub struct SceneChamber {
    pub z0_m: f64,
    pub z1_m: f64,
    pub half_width_m: f64,
    /// Brightness of a rim around the outgoing mouth on the far wall (None: no ring).
    pub out_rim_gain: Option<f32>,
}

/// A side connection: a dark hole in the wall.
#[derive(Debug, Clone)]
pub struct SceneLateral {
    pub z_m: f64,
    /// Clock angle, radians, 0 = top, as [`SceneDefect::clock_rad`].
    pub clock_rad: f64,
    pub hole_radius_m: f64,
    /// A lighter collar around the hole.
    pub collar: bool,
}

/// A patch of debris on the invert: a lumpy flat top at `height_m` above the invert.
#[derive(Debug, Clone)]
pub struct SceneDebris {
    pub z0_m: f64,
    pub z1_m: f64,
    pub height_m: f64,
    pub half_width_m: f64,
    pub albedo: [f32; 3],
}

/// Standing water at the invert.
#[derive(Debug, Clone)]
pub struct Water {
    /// Depth as a fraction of the radius.
    pub level_frac: f32,
    /// Relative change of the depth along the pipe (sags), and its phase.
    pub wobble: f32,
    pub phase: f32,
    pub albedo: [f32; 3],
    pub gloss: f32,
    /// How much of the wall above the water mirrors in it (0: none), and its ripple.
    pub reflect: f32,
    pub ripple: f32,
}

impl Water {
    /// The water of the renderer as it always was: flat, dark, a little gloss.
    pub fn plain(level_frac: f32) -> Water {
        Water {
            level_frac,
            wobble: 0.0,
            phase: 0.0,
            albedo: [0.12, 0.13, 0.12],
            gloss: 0.3,
            reflect: 0.0,
            ripple: 0.0,
        }
    }

    /// Depth below the axis of the water surface (y of the plane) at `z`, m.
    pub fn surface_y(&self, r: f64, z: f64) -> f64 {
        let w = self.level_frac as f64;
        let w = if self.wobble > 0.0 {
            w * (1.0 + self.wobble as f64 * (z * 0.9 + self.phase as f64).sin())
        } else {
            w
        };
        r * (1.0 - w)
    }
}

pub struct Scene {
    pub radius_m: f64,
    /// Rings drawn on the wall: the joints and the rims of pipe mouths, sorted by z.
    pub joints: Vec<(f64, JointLook)>,
    pub chambers: Vec<SceneChamber>,
    pub defects: Vec<SceneDefect>,
    /// Side connections, sorted by z.
    pub laterals: Vec<SceneLateral>,
    pub debris: Vec<SceneDebris>,
    pub water: Water,
    /// How much darker the invert is than the crown (0..1); the dark part is wet (glossy).
    pub invert_dark: f32,
    pub look: Look,
}

#[derive(Debug, Clone, Copy)]
pub struct CameraPose {
    pub z_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    /// Auto-gain of the camera (brightens in chambers).
    pub gain: f64,
}

pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// The profile camera's pinhole, at its own image size (distortion is not drawn).
    pub fn of(cam: &crate::profile::Camera) -> Intrinsics {
        Intrinsics {
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
            width: cam.width as usize,
            height: cam.height as usize,
        }
    }
}

fn hash3(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x1656_67b1);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xffff) as f32 / 65535.0
}

/// Trilinear value noise in 0..1.
fn value_noise(x: f64, y: f64, z: f64, seed: u32) -> f32 {
    let (xi, yi, zi) = (x.floor(), y.floor(), z.floor());
    let (fx, fy, fz) = ((x - xi) as f32, (y - yi) as f32, (z - zi) as f32);
    let s = |t: f32| t * t * (3.0 - 2.0 * t);
    let (sx, sy, sz) = (s(fx), s(fy), s(fz));
    let (xi, yi, zi) = (xi as i32, yi as i32, zi as i32);
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { sx } else { 1.0 - sx })
                    * (if dy == 1 { sy } else { 1.0 - sy })
                    * (if dz == 1 { sz } else { 1.0 - sz });
                acc += w * hash3(xi + dx, yi + dy, zi + dz, seed);
            }
        }
    }
    acc
}

/// Angle (radians, 0..π) between the wall point (x, y) and a clock position.
fn clock_distance(x: f64, y: f64, clock_rad: f64) -> f64 {
    let clock = (x.atan2(-y)).rem_euclid(std::f64::consts::TAU);
    let dang = (clock - clock_rad).abs();
    if dang > std::f64::consts::PI {
        std::f64::consts::TAU - dang
    } else {
        dang
    }
}

/// 0 on the upper wall, rising to 1 at the invert (`y_frac` = y / R, +1 at the invert).
fn invert_weight(y_frac: f64) -> f32 {
    let t = ((y_frac - 0.05) / 0.8).clamp(0.0, 1.0) as f32;
    t * t * (3.0 - 2.0 * t)
}

fn fbm(x: f64, y: f64, z: f64, freq: f64, seed: u32) -> f32 {
    let mut a = 0.0;
    let mut amp = 0.5;
    let mut f = freq;
    for o in 0..3 {
        a += amp * (value_noise(x * f, y * f, z * f, seed + o) - 0.5);
        amp *= 0.5;
        f *= 2.1;
    }
    a
}

struct Hit {
    /// Lambertian albedo per channel.
    albedo: [f32; 3],
    dist: f64,
    cos_in: f64,
    gloss: f32,
}

impl Scene {
    fn wall_albedo(&self, x: f64, y: f64, z: f64) -> [f32; 3] {
        let look = &self.look;
        let r = self.radius_m;
        let tex = fbm(x, y, z, look.texture_freq as f64, 11) * 2.0 * look.texture_amp;
        let speck =
            (value_noise(x * 180.0, y * 180.0, z * 180.0, 7) - 0.5) * 2.0 * look.speckle_amp;
        let mut g = 1.0 + tex + speck;
        if let Some((bl, bh)) = look.brick {
            let arc = (y.atan2(x) + std::f64::consts::PI) * r;
            let row = (arc / bh as f64).floor();
            let off = if row as i64 % 2 == 0 {
                0.0
            } else {
                bl as f64 / 2.0
            };
            let u = ((z + off) / bl as f64).fract();
            let v = (arc / bh as f64).fract();
            let mortar = 0.012;
            if u < mortar / bl as f64 || v < mortar / bh as f64 {
                g *= 0.65;
            } else {
                g *= 0.85 + 0.3 * hash3(((z + off) / bl as f64).floor() as i32, row as i32, 3, 5);
            }
        }
        // Joints: a dark gap and a band, with the look of that joint.
        let idx = self.joints.partition_point(|(jz, _)| *jz < z);
        for j in [idx.wrapping_sub(1), idx] {
            if let Some((jz, jl)) = self.joints.get(j) {
                let d = (z - jz).abs() as f32;
                if jl.covers(y.atan2(x) as f32) {
                    if d < jl.gap_m / 2.0 {
                        g *= jl.gap_albedo;
                    } else if d < jl.gap_m / 2.0 + jl.band_m {
                        g *= jl.band_gain;
                    }
                }
            }
        }
        if self.invert_dark > 0.0 {
            g *= 1.0 - self.invert_dark * invert_weight(y / r);
        }
        if !self.laterals.is_empty() {
            if let Some(lg) = self.lateral_gain(x, y, z) {
                g = lg;
            }
        }
        let mut alb = [look.albedo[0] * g, look.albedo[1] * g, look.albedo[2] * g];
        for d in &self.defects {
            self.paint_defect(d, x, y, z, &mut alb);
        }
        alb
    }

    /// Inside a lateral's hole (near black) or its collar: the albedo factor there.
    fn lateral_gain(&self, x: f64, y: f64, z: f64) -> Option<f32> {
        let r = self.radius_m;
        let first = self
            .laterals
            .partition_point(|l| l.z_m < z - 2.0 * l.hole_radius_m.max(r));
        for l in &self.laterals[first..] {
            let dz = z - l.z_m;
            if dz < -1.3 * l.hole_radius_m {
                break;
            }
            if dz.abs() > 1.3 * l.hole_radius_m {
                continue;
            }
            let arc = clock_distance(x, y, l.clock_rad) * r;
            let rr = (arc * arc + dz * dz).sqrt();
            if rr < l.hole_radius_m {
                // Looking into the connection: darker toward its middle.
                return Some(0.02 + 0.08 * (rr / l.hole_radius_m) as f32);
            }
            if l.collar && rr < l.hole_radius_m * 1.2 {
                return Some(1.3);
            }
        }
        None
    }

    fn paint_defect(&self, d: &SceneDefect, x: f64, y: f64, z: f64, alb: &mut [f32; 3]) {
        let r = self.radius_m;
        let dz = z - d.z_m;
        if dz.abs() > d.size_m {
            return;
        }
        let arc = clock_distance(x, y, d.clock_rad) * r;
        let k = d.shade;
        match d.class.as_str() {
            "crack" => {
                let wob = (value_noise(z * 12.0, 1.0, 2.0, 9) as f64 - 0.5) * 0.08 * r;
                if dz.abs() < d.size_m / 2.0 && (arc - wob.abs()).abs() < 0.004 + 0.002 * r {
                    for a in alb.iter_mut() {
                        *a *= (0.25 * k).min(0.6);
                    }
                }
            }
            "roots" if arc < 0.35 * d.size_m && dz.abs() < 0.5 * d.size_m => {
                let strands = value_noise(x * 60.0, y * 60.0, z * 15.0, 21);
                if strands > 0.45 {
                    *alb = [0.10 * k, 0.18 * k, 0.28 * k];
                }
            }
            "attached_deposit" if arc < 0.3 * d.size_m && dz.abs() < 0.5 * d.size_m => {
                let n = value_noise(x * 40.0, y * 40.0, z * 40.0, 31);
                *alb = [
                    (0.45 + 0.3 * n) * k,
                    (0.60 + 0.3 * n) * k,
                    (0.66 + 0.3 * n) * k,
                ];
            }
            "intruding_connection" => {
                let hole = 0.35 * d.size_m * r.max(0.1);
                let rr = (arc * arc + dz * dz).sqrt();
                if rr < hole {
                    *alb = [0.03, 0.03, 0.03];
                } else if rr < hole * 1.25 {
                    *alb = [0.75 * k, 0.75 * k, 0.72 * k];
                }
            }
            _ => {}
        }
    }

    /// How far from `o` along unit `d` the ray meets the pipe's wall (None: never, ahead).
    fn wall_distance(&self, o: [f64; 3], d: [f64; 3]) -> Option<f64> {
        let r = self.radius_m;
        let a = d[0] * d[0] + d[1] * d[1];
        if a < 1e-12 {
            return None;
        }
        let b = 2.0 * (o[0] * d[0] + o[1] * d[1]);
        let c = o[0] * o[0] + o[1] * o[1] - r * r;
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        let t = (-b + disc.sqrt()) / (2.0 * a);
        (t > 0.0).then_some(t)
    }

    /// Cast one ray from `o` along unit `d`.
    fn cast(&self, o: [f64; 3], d: [f64; 3]) -> Option<Hit> {
        let t = self.wall_distance(o, d)?;
        // Does the ray reach a manhole chamber before the pipe wall?
        let z_hit = o[2] + t * d[2];
        for ch in &self.chambers {
            let enters = if o[2] < ch.z0_m {
                z_hit > ch.z0_m
            } else {
                o[2] < ch.z1_m
            };
            if !enters || d[2] <= 0.0 {
                continue;
            }
            let t0 = ((ch.z0_m - o[2]) / d[2]).max(0.0);
            return self.cast_chamber(o, d, t0, ch);
        }
        // Flat surfaces at the invert: water, settled deposit, obstacle boxes.
        let p = [o[0] + t * d[0], o[1] + t * d[1], z_hit];
        if let Some(h) = self.invert_surfaces(o, d, t) {
            return Some(h);
        }
        Some(self.wall_hit(p, d, t))
    }

    fn wall_hit(&self, p: [f64; 3], d: [f64; 3], t: f64) -> Hit {
        let r = self.radius_m;
        let n = [-p[0] / r, -p[1] / r, 0.0];
        let cos_in = -(d[0] * n[0] + d[1] * n[1]);
        let wet = if self.invert_dark > 0.0 {
            0.5 * self.invert_dark * invert_weight(p[1] / r)
        } else {
            0.0
        };
        Hit {
            albedo: self.wall_albedo(p[0], p[1], p[2]),
            dist: t,
            cos_in: cos_in.max(0.02),
            gloss: self.look.gloss + wet,
        }
    }

    /// The pipe wall seen in the water's mirror from `o` along `d` (no chambers, no invert).
    fn mirrored_wall(&self, o: [f64; 3], d: [f64; 3]) -> Option<Hit> {
        let t = self.wall_distance(o, d)?;
        Some(self.wall_hit([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]], d, t))
    }

    /// Water at the invert: its own dark colour, plus (when it mirrors) the wall above.
    fn water_hit(&self, o: [f64; 3], d: [f64; 3], t_wall: f64) -> Option<Hit> {
        let r = self.radius_m;
        let w = &self.water;
        if w.level_frac <= 0.01 || d[1] <= 1e-9 {
            return None;
        }
        let mut t = (w.surface_y(r, o[2]) - o[1]) / d[1];
        if w.wobble > 0.0 {
            // One fixed-point step onto the sagging surface.
            t = (w.surface_y(r, o[2] + t * d[2]) - o[1]) / d[1];
        }
        if t <= 0.0 || t >= t_wall {
            return None;
        }
        let mut albedo = w.albedo;
        if w.reflect > 0.0 {
            let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
            let n = value_noise(p[0] * 25.0, p[2] * 6.0, 0.5, 41) as f64 - 0.5;
            let rd = [d[0] + n * w.ripple as f64, -d[1], d[2]];
            let len = (rd[0] * rd[0] + rd[1] * rd[1] + rd[2] * rd[2]).sqrt();
            let rd = [rd[0] / len, rd[1] / len, rd[2] / len];
            if let Some(m) = self.mirrored_wall(p, rd) {
                // Fainter with the longer path: the lamp lights the mirrored wall from afar.
                let k = w.reflect * (t / (t + m.dist)) as f32 * (m.cos_in as f32).sqrt();
                for (a, ma) in albedo.iter_mut().zip(m.albedo) {
                    *a += k * ma;
                }
            }
        }
        Some(Hit {
            albedo,
            dist: t,
            cos_in: d[1].max(0.02),
            gloss: w.gloss,
        })
    }

    fn invert_surfaces(&self, o: [f64; 3], d: [f64; 3], t_wall: f64) -> Option<Hit> {
        let r = self.radius_m;
        let mut best: Option<Hit> = None;
        let consider = |plane_y: f64,
                        albedo: [f32; 3],
                        gloss: f32,
                        zr: Option<(f64, f64)>,
                        best: &mut Option<Hit>| {
            if d[1] <= 1e-9 {
                return;
            }
            let t = (plane_y - o[1]) / d[1];
            if t <= 0.0 || t >= t_wall || best.as_ref().is_some_and(|b| b.dist <= t) {
                return;
            }
            let z = o[2] + t * d[2];
            if let Some((za, zb)) = zr {
                if z < za || z > zb {
                    return;
                }
            }
            *best = Some(Hit {
                albedo,
                dist: t,
                cos_in: d[1].max(0.02),
                gloss,
            });
        };
        if let Some(h) = self.water_hit(o, d, t_wall) {
            best = Some(h);
        }
        for db in &self.debris {
            if d[1] <= 1e-9 {
                break;
            }
            // Its front face first (a lump seen end on), then its top.
            if d[2] > 1e-9 && o[2] < db.z0_m {
                let t = (db.z0_m - o[2]) / d[2];
                let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
                if t < t_wall
                    && y > r - db.height_m
                    && x.abs() < db.half_width_m
                    && best.as_ref().is_none_or(|b| b.dist > t)
                {
                    let g = 0.5 + 0.6 * value_noise(x * 30.0, y * 30.0, 2.5, 53);
                    best = Some(Hit {
                        albedo: [db.albedo[0] * g, db.albedo[1] * g, db.albedo[2] * g],
                        dist: t,
                        cos_in: d[2],
                        gloss: 0.0,
                    });
                }
            }
            let t = (r - db.height_m - o[1]) / d[1];
            if t <= 0.0 || t >= t_wall || best.as_ref().is_some_and(|b| b.dist <= t) {
                continue;
            }
            let (x, z) = (o[0] + t * d[0], o[2] + t * d[2]);
            if z < db.z0_m || z > db.z1_m || x.abs() > db.half_width_m {
                continue;
            }
            // Lumpy: the noise both shades it and frays its edges.
            let n = value_noise(x * 30.0, z * 30.0, 1.5, 51);
            let edge = (db.half_width_m - x.abs())
                .min(z - db.z0_m)
                .min(db.z1_m - z);
            if edge < 0.04 * r * n as f64 * 2.0 {
                continue;
            }
            let g = 0.6 + 0.8 * n;
            best = Some(Hit {
                albedo: [db.albedo[0] * g, db.albedo[1] * g, db.albedo[2] * g],
                dist: t,
                cos_in: d[1].max(0.02),
                gloss: 0.0,
            });
        }
        for df in &self.defects {
            match df.class.as_str() {
                "settled_deposit" => consider(
                    r * (1.0 - 0.35 * df.size_m.min(1.0)),
                    [0.42 * df.shade, 0.55 * df.shade, 0.62 * df.shade],
                    0.0,
                    Some((df.z_m - df.size_m / 2.0, df.z_m + df.size_m / 2.0)),
                    &mut best,
                ),
                "obstacle" => {
                    // A block on the invert: its top face and front face.
                    let h = 0.5 * r * df.size_m.min(1.0);
                    let (za, zb) = (df.z_m - 0.08, df.z_m + 0.08);
                    let k = df.shade;
                    let top = [0.35 * k, 0.30 * k, 0.25 * k];
                    consider(r - h, top, 0.0, Some((za, zb)), &mut best);
                    if d[2] > 1e-9 && o[2] < za {
                        let t = (za - o[2]) / d[2];
                        let y = o[1] + t * d[1];
                        let x = o[0] + t * d[0];
                        if t > 0.0
                            && t < t_wall
                            && y > r - h
                            && x.abs() < 0.4 * r
                            && best.as_ref().is_none_or(|b| b.dist > t)
                        {
                            best = Some(Hit {
                                albedo: [0.30 * k, 0.26 * k, 0.22 * k],
                                dist: t,
                                cos_in: d[2],
                                gloss: 0.0,
                            });
                        }
                    }
                }
                _ => {}
            }
        }
        best
    }

    fn cast_chamber(&self, o: [f64; 3], d: [f64; 3], t0: f64, ch: &SceneChamber) -> Option<Hit> {
        let r = self.radius_m;
        let (z1, half_w) = (ch.z1_m, ch.half_width_m);
        // Chamber: side walls at x = ±half_w, floor (benching) at y = r, a shaft upward to
        // y = -3 m, far wall at z1 with the outgoing pipe's hole of radius r.
        let mut best_t = f64::INFINITY;
        let mut kind = 0;
        let mut try_t = |t: f64, k: i32| {
            if t > t0 && t < best_t {
                best_t = t;
                kind = k;
            }
        };
        if d[0].abs() > 1e-9 {
            try_t((half_w.copysign(d[0]) - o[0]) / d[0], 1);
        }
        if d[1] > 1e-9 {
            try_t((r - o[1]) / d[1], 2);
        } else if d[1] < -1e-9 {
            try_t((-3.0 - o[1]) / d[1], 3);
        }
        if d[2] > 1e-9 {
            try_t((z1 - o[2]) / d[2], 4);
        }
        if !best_t.is_finite() {
            return None;
        }
        let p = [
            o[0] + best_t * d[0],
            o[1] + best_t * d[1],
            o[2] + best_t * d[2],
        ];
        let brick = |a: f64, b: f64| -> f32 {
            let (bl, bh) = (0.215, 0.075);
            let row = (b / bh).floor();
            let off = if row as i64 % 2 == 0 { 0.0 } else { bl / 2.0 };
            let u = ((a + off) / bl).fract();
            let v = (b / bh).fract();
            if u < 0.05 || v < 0.13 {
                0.45
            } else {
                0.8 + 0.35 * hash3(((a + off) / bl).floor() as i32, row as i32, 1, 2)
            }
        };
        let base = [0.30f32, 0.36, 0.52];
        let (g, cos_in) = match kind {
            1 => (brick(p[2], p[1]), d[0].abs()),
            2 => (
                0.9 + 0.2 * value_noise(p[0] * 20.0, p[2] * 20.0, 0.0, 4),
                d[1].abs(),
            ),
            3 => {
                // Up the shaft: ladder rungs every 0.3 m, daylight far above is beyond the lamp.
                (0.3, d[1].abs())
            }
            _ => {
                let rr2 = p[0] * p[0] + p[1] * p[1];
                if rr2 < r * r {
                    // Through the outgoing pipe's mouth: continue into the next pipe.
                    let o2 = [p[0], p[1], p[2] + 1e-4];
                    let inner = Scene {
                        radius_m: r,
                        joints: Vec::new(),
                        chambers: Vec::new(),
                        defects: Vec::new(),
                        laterals: Vec::new(),
                        debris: Vec::new(),
                        water: self.water.clone(),
                        invert_dark: self.invert_dark,
                        look: self.look.clone(),
                    };
                    return inner.cast(o2, d).map(|mut h| {
                        h.dist += best_t;
                        h
                    });
                }
                match ch.out_rim_gain {
                    // The mouth's rim: a collar or a dark seal around the hole.
                    Some(gain) if rr2 < (1.15 * r) * (1.15 * r) => (0.8 * gain, d[2].abs()),
                    _ => (brick(p[0], p[1]), d[2].abs()),
                }
            }
        };
        let alb = if kind == 2 {
            [0.35 * g, 0.38 * g, 0.40 * g]
        } else {
            [base[0] * g, base[1] * g, base[2] * g]
        };
        Some(Hit {
            albedo: alb,
            dist: best_t,
            cos_in: cos_in.max(0.05),
            gloss: 0.0,
        })
    }

    /// Render one frame into a BGR buffer (row-major, 3 bytes a pixel).
    pub fn render(&self, cam: &CameraPose, k: &Intrinsics, out: &mut Vec<u8>) {
        out.clear();
        out.resize(k.width * k.height * 3, 0);
        let (sy, cy_) = cam.yaw_rad.sin_cos();
        let (sp, cp) = cam.pitch_rad.sin_cos();
        let o = [cam.x_m, cam.y_m, cam.z_m];
        // Exposure scales with R² so pipes of any size come out alike (the camera's AGC).
        let power = 5.0
            * self.look.lamp as f64
            * cam.gain
            * (self.radius_m * self.radius_m).max(0.004)
            * 1.6;
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(8);
        let rows_per = k.height.div_ceil(threads);
        std::thread::scope(|scope| {
            for (chunk_i, chunk) in out.chunks_mut(rows_per * k.width * 3).enumerate() {
                let v0 = chunk_i * rows_per;
                scope.spawn(move || self.render_rows(chunk, v0, o, (sy, cy_, sp, cp), power, k));
            }
        });
    }

    fn render_rows(
        &self,
        out: &mut [u8],
        v0: usize,
        o: [f64; 3],
        rot: (f64, f64, f64, f64),
        power: f64,
        k: &Intrinsics,
    ) {
        let (sy, cy_, sp, cp) = rot;
        let rows = out.len() / (k.width * 3);
        for vi in 0..rows {
            let v = v0 + vi;
            for u in 0..k.width {
                let dx = (u as f64 + 0.5 - k.cx) / k.fx;
                let dy = (v as f64 + 0.5 - k.cy) / k.fy;
                // Pitch about x, then yaw about y.
                let (y1, z1) = (dy * cp - sp, dy * sp + cp);
                let (x2, z2) = (dx * cy_ + z1 * sy, -dx * sy + z1 * cy_);
                let n = (x2 * x2 + y1 * y1 + z2 * z2).sqrt();
                let d = [x2 / n, y1 / n, z2 / n];
                let px = (vi * k.width + u) * 3;
                if let Some(h) = self.cast(o, d) {
                    let fall = power / (h.dist * h.dist + 0.02 * self.radius_m);
                    let spec = if h.gloss > 0.0 {
                        h.gloss as f64 * h.cos_in.powi(self.look.gloss_exp)
                    } else {
                        0.0
                    };
                    for ch in 0..3 {
                        let lin = fall * (h.albedo[ch] as f64 * h.cos_in.sqrt() + spec);
                        let val = 255.0 * (lin / (1.0 + lin)).powf(0.8);
                        out[px + ch] = val.clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
}

/// Where a point of the pipe (x, y, z in metres; y down) appears in the image of a camera at
/// `cam`: the inverse of the ray each pixel casts in [`Scene::render`]. None behind the camera.
pub fn project(cam: &CameraPose, k: &Intrinsics, p: [f64; 3]) -> Option<(f64, f64)> {
    let (sy, cy_) = cam.yaw_rad.sin_cos();
    let (sp, cp) = cam.pitch_rad.sin_cos();
    let (x2, y1, z2) = (p[0] - cam.x_m, p[1] - cam.y_m, p[2] - cam.z_m);
    // Undo the yaw, then the pitch.
    let (x, z1) = (x2 * cy_ - z2 * sy, x2 * sy + z2 * cy_);
    let (y, z) = (y1 * cp + z1 * sp, -y1 * sp + z1 * cp);
    (z > 1e-3).then(|| (k.cx + k.fx * x / z, k.cy + k.fy * y / z))
}

/// A ring of the pipe's wall at `z_m` as the camera sees it: its centre (the mean of its
/// projected points) and mean radius, pixels. None when any of it is behind the camera.
pub fn ring_in_image(
    cam: &CameraPose,
    k: &Intrinsics,
    radius_m: f64,
    z_m: f64,
) -> Option<RingImage> {
    const N: usize = 24;
    let mut pts = [(0.0, 0.0); N];
    for (i, pt) in pts.iter_mut().enumerate() {
        let a = i as f64 / N as f64 * std::f64::consts::TAU;
        *pt = project(cam, k, [radius_m * a.cos(), radius_m * a.sin(), z_m])?;
    }
    let cx = pts.iter().map(|p| p.0).sum::<f64>() / N as f64;
    let cy = pts.iter().map(|p| p.1).sum::<f64>() / N as f64;
    let r = pts
        .iter()
        .map(|p| ((p.0 - cx).powi(2) + (p.1 - cy).powi(2)).sqrt())
        .sum::<f64>()
        / N as f64;
    Some(RingImage { cx, cy, r })
}

/// The image box of the ring at `z_m`, as a YOLO joint label (class 0, normalised, clipped
/// to the image); None when it is behind the camera, smaller than `min_r_px` or off the
/// picture.
pub fn ring_box(
    cam: &CameraPose,
    k: &Intrinsics,
    radius_m: f64,
    z_m: f64,
    min_r_px: f64,
) -> Option<crate::source::boxes::YoloBox> {
    let ring = ring_in_image(cam, k, radius_m, z_m)?;
    if ring.r < min_r_px {
        return None;
    }
    const N: usize = 72;
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for i in 0..N {
        let a = i as f64 / N as f64 * std::f64::consts::TAU;
        let (x, y) = project(cam, k, [radius_m * a.cos(), radius_m * a.sin(), z_m])?;
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    let (w, h) = (k.width as f64, k.height as f64);
    let (x0, y0, x1, y1) = (x0.max(0.0), y0.max(0.0), x1.min(w), y1.min(h));
    (x1 - x0 >= 2.0 && y1 - y0 >= 2.0).then(|| crate::source::boxes::YoloBox {
        class: crate::source::boxes::JOINT_CLASS,
        cx: (x0 + x1) / 2.0 / w,
        cy: (y0 + y1) / 2.0 / h,
        w: (x1 - x0) / w,
        h: (y1 - y0) / h,
    })
}

#[derive(Debug, Clone, Copy)]
pub struct RingImage {
    pub cx: f64,
    pub cy: f64,
    pub r: f64,
}

impl Scene {
    /// How many degrees of the ring at `z` (with look `jl`) a camera can see: the ring's own
    /// coverage, less what the water and debris at that place cover.
    pub fn ring_visible_deg(&self, z: f64, jl: &JointLook) -> f64 {
        let r = self.radius_m;
        let water_y = if self.water.level_frac > 0.01 {
            self.water.surface_y(r, z)
        } else {
            f64::INFINITY
        };
        let seen = (0..360)
            .filter(|i| {
                let a = (*i as f64 + 0.5).to_radians();
                let (x, y) = (r * a.cos(), r * a.sin());
                jl.covers(y.atan2(x) as f32)
                    && y < water_y
                    && !self.debris.iter().any(|d| {
                        z >= d.z0_m
                            && z <= d.z1_m
                            && x.abs() <= d.half_width_m
                            && y > r - d.height_m
                    })
            })
            .count();
        seen as f64
    }
}
