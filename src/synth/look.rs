//! Pipe looks for the synthetic renderer: wall colour, texture, gloss, joint styles and
//! lighting, drawn at random within a family so no two runs look alike. A detector that
//! is trained on some looks and tested on others is not tuned to one picture.

use rand::Rng;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    Concrete,
    Clay,
    Plastic,
    Brick,
}

impl Family {
    pub fn parse(name: &str) -> Option<Family> {
        Some(match name {
            "concrete" => Family::Concrete,
            "clay" => Family::Clay,
            "plastic" => Family::Plastic,
            "brick" => Family::Brick,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone)]
pub struct Look {
    pub family: Family,
    /// Wall albedo in B, G, R, 0..1.
    pub albedo: [f32; 3],
    /// Amplitude and scale (cycles per metre) of the low-contrast wall texture.
    pub texture_amp: f32,
    pub texture_freq: f32,
    /// Fine speckle (aggregate, grit).
    pub speckle_amp: f32,
    /// Specular gloss (plastic) strength and exponent.
    pub gloss: f32,
    pub gloss_exp: i32,
    /// Lamp power relative to the default; a per-run gain.
    pub lamp: f32,
    /// Height of standing water at the invert, as a fraction of the radius.
    pub water_frac: f32,
    /// Sensor noise (σ, in 0..255 units), blur on or off.
    pub noise_sigma: f32,
    pub blur: bool,
    /// Brick courses (brick family): length and height of a brick, m.
    pub brick: Option<(f32, f32)>,
}

/// How one joint looks: every joint differs a little.
#[derive(Debug, Clone)]
pub struct JointLook {
    /// Width of the dark gap, m.
    pub gap_m: f32,
    /// How dark the gap is (0 = black, 1 = like the wall).
    pub gap_albedo: f32,
    /// A band of mortar / sealing ring beside the gap: width m and brightness factor.
    pub band_m: f32,
    pub band_gain: f32,
    /// Fraction of the circumference where the joint is visible (debris, wear hide the rest).
    pub coverage: f32,
    /// Where the hidden arc starts, radians.
    pub hidden_start: f32,
}

impl JointLook {
    /// Whether the ring shows at the wall angle `atan2(y, x)` (radians; y points down).
    pub fn covers(&self, atan2_yx: f32) -> bool {
        let ang =
            (atan2_yx + std::f32::consts::PI - self.hidden_start).rem_euclid(std::f32::consts::TAU);
        ang / std::f32::consts::TAU <= self.coverage
    }

    /// Show the ring over `visible_deg` only, the hidden arc centred on the invert.
    pub fn hide_bottom(&mut self, visible_deg: f32) {
        use std::f32::consts::{PI, TAU};
        self.coverage = (visible_deg / 360.0).clamp(0.0, 1.0);
        // The invert is at atan2 = π/2; the hidden arc's middle sits at (1 + coverage)/2 turns.
        let mid = (1.0 + self.coverage) / 2.0 * TAU;
        self.hidden_start = (PI / 2.0 + PI - mid).rem_euclid(TAU);
    }
}

fn jitter(rng: &mut impl Rng, v: f32, rel: f32) -> f32 {
    v * (1.0 + rng.gen_range(-rel..rel))
}

impl Look {
    pub fn random(family: Family, rng: &mut impl Rng) -> Look {
        let base = Look {
            family,
            albedo: [0.55, 0.57, 0.58],
            texture_amp: 0.10,
            texture_freq: 6.0,
            speckle_amp: 0.06,
            gloss: 0.0,
            gloss_exp: 8,
            lamp: 1.0,
            water_frac: 0.12,
            noise_sigma: 2.5,
            blur: false,
            brick: None,
        };
        let mut l = match family {
            Family::Concrete => Look {
                albedo: [0.50, 0.53, 0.55],
                texture_amp: rng.gen_range(0.06..0.16),
                speckle_amp: rng.gen_range(0.04..0.12),
                ..base
            },
            Family::Clay => Look {
                albedo: [0.30, 0.42, 0.62],
                texture_amp: rng.gen_range(0.04..0.10),
                texture_freq: 3.0,
                speckle_amp: rng.gen_range(0.02..0.05),
                gloss: rng.gen_range(0.0..0.15),
                ..base
            },
            Family::Plastic => Look {
                albedo: [0.62, 0.60, 0.55],
                texture_amp: rng.gen_range(0.005..0.02),
                texture_freq: 2.0,
                speckle_amp: rng.gen_range(0.002..0.01),
                gloss: rng.gen_range(0.25..0.6),
                gloss_exp: rng.gen_range(6..20),
                ..base
            },
            Family::Brick => Look {
                albedo: [0.28, 0.32, 0.50],
                texture_amp: rng.gen_range(0.10..0.20),
                texture_freq: 8.0,
                speckle_amp: rng.gen_range(0.06..0.14),
                brick: Some((rng.gen_range(0.20..0.25), rng.gen_range(0.06..0.08))),
                ..base
            },
        };
        for a in &mut l.albedo {
            *a = jitter(rng, *a, 0.15).clamp(0.05, 0.95);
        }
        l.texture_freq = jitter(rng, l.texture_freq, 0.3);
        l.lamp = rng.gen_range(0.6..1.5);
        l.water_frac = rng.gen_range(0.0..0.3);
        l.noise_sigma = rng.gen_range(1.0..5.0);
        l.blur = rng.gen_bool(0.4);
        l
    }

    pub fn joint(&self, rng: &mut impl Rng) -> JointLook {
        let (gap, band) = match self.family {
            Family::Plastic => (rng.gen_range(0.003..0.010), rng.gen_range(0.0..0.02)),
            Family::Clay => (rng.gen_range(0.008..0.025), rng.gen_range(0.01..0.05)),
            Family::Concrete => (rng.gen_range(0.006..0.025), rng.gen_range(0.0..0.06)),
            Family::Brick => (rng.gen_range(0.01..0.03), rng.gen_range(0.0..0.04)),
        };
        JointLook {
            gap_m: gap,
            gap_albedo: rng.gen_range(0.15..0.6),
            band_m: band,
            band_gain: rng.gen_range(0.8..1.5),
            coverage: if rng.gen_bool(0.7) {
                1.0
            } else {
                rng.gen_range(0.6..0.95)
            },
            hidden_start: rng.gen_range(0.0..std::f32::consts::TAU),
        }
    }
}
