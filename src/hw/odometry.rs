//! Wheel odometry: distance travelled along the pipe from the hub encoders. Counts are
//! unwrapped (the drivers' 32-bit counters roll over), turned into metres with the profile's
//! wheel diameter and counts per revolution, and combined with a median so one slipping wheel
//! does not carry the estimate away. It sees only counts; the drivers decode them.

/// Per-wheel calibration: metres per encoder count (π·D / counts_per_rev).
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    m_per_count: Vec<f64>,
    last: Vec<Option<i64>>,
    travelled_counts: Vec<i64>,
}

impl WheelOdometry {
    pub fn new(m_per_count: Vec<f64>) -> WheelOdometry {
        let n = m_per_count.len();
        WheelOdometry {
            m_per_count,
            last: vec![None; n],
            travelled_counts: vec![0; n],
        }
    }

    pub fn from_profile(hw: &crate::profile::hardware::HardwareConfig) -> WheelOdometry {
        let mut v = Vec::new();
        for h in &hw.hubs {
            let m = std::f64::consts::PI * h.wheel_diameter_mm / 1000.0 / h.counts_per_rev;
            v.push(m);
            v.push(m);
        }
        WheelOdometry::new(v)
    }

    /// Feed the latest counts (one per wheel, forward positive; `None` if not read this time).
    pub fn update(&mut self, counts: &[Option<i64>]) {
        for (i, c) in counts.iter().enumerate().take(self.last.len()) {
            let Some(c) = *c else { continue };
            if let Some(prev) = self.last[i] {
                // 32-bit counters: take the short way round.
                let mut d = c - prev;
                if d > i64::from(i32::MAX) {
                    d -= 1i64 << 32;
                } else if d < i64::from(i32::MIN) {
                    d += 1i64 << 32;
                }
                self.travelled_counts[i] += d;
            }
            self.last[i] = Some(c);
        }
    }

    /// Each wheel's distance since the start, metres.
    pub fn per_wheel_m(&self) -> Vec<f64> {
        self.travelled_counts
            .iter()
            .zip(&self.m_per_count)
            .map(|(c, m)| *c as f64 * m)
            .collect()
    }

    /// The robot's distance since the start: the median of the wheels (mean of the middle
    /// two for an even count), robust to one slipping or stuck wheel.
    pub fn odometry_m(&self) -> f64 {
        let mut d = self.per_wheel_m();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(f64::total_cmp);
        let n = d.len();
        if n % 2 == 1 {
            d[n / 2]
        } else {
            (d[n / 2 - 1] + d[n / 2]) / 2.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_slipping_wheel_barely_moves_the_estimate() {
        let mut o = WheelOdometry::new(vec![0.001; 4]);
        o.update(&[Some(0), Some(0), Some(0), Some(0)]);
        o.update(&[Some(1000), Some(1000), Some(1010), Some(5000)]);
        assert!((o.odometry_m() - 1.0).abs() < 0.01);
    }

    #[test]
    fn counter_rollover_is_unwrapped() {
        let mut o = WheelOdometry::new(vec![1.0]);
        o.update(&[Some(i64::from(i32::MAX) - 5)]);
        o.update(&[Some(i64::from(i32::MIN) + 4)]);
        assert_eq!(o.per_wheel_m(), vec![10.0]);
    }
}
