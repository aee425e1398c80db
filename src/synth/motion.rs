//! How the synthetic robot moves from one frame to the next: its drive along the pipe
//! (cruise, stops, speed changes; in the world variation also short reversals after a stop
//! and wheel slips where the wheels turn and the robot does not), the odometer that counts
//! the wheels' travel (scale error, noise, over-counting slips), and the camera's sway on
//! its mount.
//!
//! Every random draw happens in the order `synthesize` always made it, from the same two
//! streams (`rng`, and `wrng` for what only the world variation adds), so a seed renders
//! the same run it did before these were split out of the frame loop.

use super::world::{self, Mount};
use crate::profile::WorldParams;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One frame's travel: what the robot moved, and what its wheels turned (more when stuck).
#[derive(Debug, Clone, Copy)]
pub struct Travel {
    pub dz_m: f64,
    pub wheel_dz_m: f64,
}

/// The drive: speed toward a target that changes now and then, stops of 1–4 s.
#[derive(Debug, Clone)]
pub struct Drive {
    cruise_m_s: f64,
    start_m: f64,
    is_world: bool,
    pub speed_m_s: f64,
    target_m_s: f64,
    stop_left_s: f64,
    /// Metres still to back up after a stop (world variation).
    reverse_left_m: f64,
    /// Seconds still stuck with the wheels spinning (world variation).
    stuck_left_s: f64,
}

impl Drive {
    pub fn new(cruise_m_s: f64, start_m: f64, is_world: bool) -> Drive {
        Drive {
            cruise_m_s,
            start_m,
            is_world,
            speed_m_s: 0.0,
            target_m_s: cruise_m_s,
            stop_left_s: 0.0,
            reverse_left_m: 0.0,
            stuck_left_s: 0.0,
        }
    }

    /// The wheels turn but the robot does not move.
    pub fn stuck(&self) -> bool {
        self.stuck_left_s > 0.0
    }

    /// Advance `dt` seconds from chainage `z_m`.
    pub fn step(
        &mut self,
        z_m: f64,
        dt: f64,
        fps: f64,
        wp: &WorldParams,
        rng: &mut ChaCha8Rng,
        wrng: &mut ChaCha8Rng,
    ) -> Travel {
        let was_stopped = self.stop_left_s > 0.0;
        if self.stop_left_s > 0.0 {
            self.stop_left_s -= dt;
            self.target_m_s = 0.0;
        } else if rng.gen_bool((0.02 / fps * 10.0).min(1.0)) {
            self.stop_left_s = rng.gen_range(1.0..4.0);
        } else if rng.gen_bool(0.02) {
            self.target_m_s = self.cruise_m_s * rng.gen_range(0.5..1.4);
        } else if self.target_m_s == 0.0 {
            self.target_m_s = self.cruise_m_s;
        }
        if self.is_world {
            // A stop ends, now and then, with the robot backing up a little.
            if was_stopped && self.stop_left_s <= 0.0 && wrng.gen_bool(wp.reversal_rate) {
                self.reverse_left_m = world::draw(wrng, wp.reversal_m);
            }
            if self.reverse_left_m > 0.0 {
                self.target_m_s = -0.4 * self.cruise_m_s;
            }
        }
        self.speed_m_s += (self.target_m_s - self.speed_m_s).clamp(-0.5 * dt, 0.3 * dt);
        let mut dz = if self.is_world {
            self.speed_m_s * dt
        } else {
            self.speed_m_s.max(0.0) * dt
        };
        if self.is_world {
            dz = self.world_travel(z_m, dz, wp, wrng);
        }
        let wheel_dz_m = dz;
        if self.stuck_left_s > 0.0 {
            self.stuck_left_s -= dt;
            dz = 0.0;
        }
        Travel {
            dz_m: dz,
            wheel_dz_m,
        }
    }

    /// The world variation's reversal bookkeeping and the start of a slip.
    fn world_travel(&mut self, z_m: f64, dz: f64, wp: &WorldParams, wrng: &mut ChaCha8Rng) -> f64 {
        if self.reverse_left_m > 0.0 && dz < 0.0 {
            self.reverse_left_m += dz;
            if self.reverse_left_m <= 0.0 {
                self.target_m_s = self.cruise_m_s;
            }
        }
        // Never back out of the start chamber.
        let dz = dz.max(self.start_m - z_m);
        if self.stuck_left_s <= 0.0
            && dz > 0.0
            && wrng.gen_bool((wp.slips_per_10m * dz / 10.0).min(1.0))
        {
            self.stuck_left_s = wrng.gen_range(0.5..2.0);
        }
        dz
    }
}

/// What the odometer counts: "exact", "none" (counted but not written) or drifting.
#[derive(Debug, Clone)]
pub struct Odometer {
    exact: bool,
    drifts: bool,
    scale: f64,
    /// Metres of wheel slip still to over-count.
    slip_left_m: f64,
    pub odometry_m: f64,
}

impl Odometer {
    pub fn new(mode: &str, scale: f64) -> Odometer {
        Odometer {
            exact: mode == "exact",
            drifts: mode == "drift",
            scale,
            slip_left_m: 0.0,
            odometry_m: 0.0,
        }
    }

    /// Count one frame's travel: a scale error, noise, and occasional wheel slip.
    pub fn count(&mut self, travel: Travel, dt: f64, rng: &mut ChaCha8Rng) {
        if self.slip_left_m <= 0.0 && self.drifts && rng.gen_bool(0.004) {
            self.slip_left_m = rng.gen_range(0.05..0.3);
        }
        let extra = if self.slip_left_m > 0.0 {
            let s = (0.2 * dt).min(self.slip_left_m);
            self.slip_left_m -= s;
            s
        } else {
            0.0
        };
        let wheel = travel.wheel_dz_m;
        self.odometry_m += if self.exact {
            travel.dz_m
        } else {
            wheel * self.scale
                + extra
                + if wheel != 0.0 {
                    rng.gen_range(-0.002..0.002) * wheel.abs()
                } else {
                    0.0
                }
        };
    }
}

/// The camera's pose on its mount: a random walk about the mount's pose, bounded.
#[derive(Debug, Clone, Copy)]
pub struct CameraSway {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
}

impl CameraSway {
    pub fn at(m: Mount) -> CameraSway {
        CameraSway {
            x_m: m.x_m,
            y_m: m.y_m,
            yaw_rad: m.yaw_rad,
            pitch_rad: m.pitch_rad,
        }
    }

    /// One frame's sway in a pipe of `radius_m`, about a centre a tenth of the radius
    /// below the mount (the robot rides low).
    pub fn step(&mut self, m: Mount, radius_m: f64, rng: &mut ChaCha8Rng) {
        let lim = radius_m * 0.15;
        let (bx, by) = (m.x_m, m.y_m - radius_m * 0.1);
        self.x_m = (self.x_m + rng.gen_range(-0.004..0.004) * radius_m).clamp(bx - lim, bx + lim);
        self.y_m = (self.y_m + rng.gen_range(-0.004..0.004) * radius_m)
            .clamp(by - lim * 0.5, by + lim * 1.5);
        self.yaw_rad =
            (self.yaw_rad + rng.gen_range(-0.003..0.003)).clamp(m.yaw_rad - 0.04, m.yaw_rad + 0.04);
        self.pitch_rad = (self.pitch_rad + rng.gen_range(-0.003..0.003))
            .clamp(m.pitch_rad - 0.04, m.pitch_rad + 0.04);
    }
}
