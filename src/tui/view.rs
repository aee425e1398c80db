//! View models: the plain data the console draws, kept apart from the types that produce
//! it. The robot's state arrives as a [`RobotView`] (an adapter turns the hardware layer's
//! state into it), the camera as a small RGB [`CameraFrame`] with the joint circle and the
//! defect boxes in image pixels. Nothing here knows ratatui, OpenCV or a bus.

/// How well the console can talk to one device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkHealth {
    /// Answering every request.
    Ok,
    /// Answering, but some requests failed or timed out recently.
    Degraded,
    /// No answer: the device is off the bus or its bus is down.
    Lost,
}

impl LinkHealth {
    pub fn word(self) -> &'static str {
        match self {
            LinkHealth::Ok => "ok",
            LinkHealth::Degraded => "degraded",
            LinkHealth::Lost => "LOST",
        }
    }
}

/// One device on a bus: its link and its active faults, in crew words.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceView {
    /// Device name as in the profile (`hub-left`, `press`, `roll`).
    pub name: String,
    /// Bus and address (`rs485 /dev/ttyUSB0 #1`, `can0 0x141`).
    pub bus: String,
    pub link: LinkHealth,
    /// Active faults; empty when healthy.
    pub faults: Vec<String>,
}

/// The cutter's state. Arming needs a confirmation on the console; the gate refuses to
/// run a cutter that is not armed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CutterState {
    #[default]
    Safe,
    Armed,
    Running,
}

impl CutterState {
    pub fn word(self) -> &'static str {
        match self {
            CutterState::Safe => "safe",
            CutterState::Armed => "ARMED",
            CutterState::Running => "RUNNING",
        }
    }
}

pub use crate::hw::intent::Tool;

/// One linear actuator (pressing mechanism legs).
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorView {
    pub name: String,
    pub stroke_mm: f64,
    pub max_stroke_mm: f64,
    pub current_a: f64,
}

/// Everything the drives-and-actuators panel shows, as the hardware last reported it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotView {
    pub left_wheel_rpm: f64,
    pub right_wheel_rpm: f64,
    /// Ground speed the drives report, m/s (positive downstream).
    pub speed_m_s: f64,
    pub actuators: Vec<ActuatorView>,
    /// Arm joint angles, in order from the base (`("slew", 12.0)`).
    pub arm_joints_deg: Vec<(String, f64)>,
    pub roll_angle_deg: f64,
    pub roll_temperature_c: f64,
    pub roll_current_a: f64,
    pub cutter: CutterState,
    pub cutter_speed_rpm: f64,
    pub gimbal_tilt_deg: f64,
    pub tool: Tool,
    /// The safety gate's e-stop latch (true = motion is cut).
    pub estop_engaged: bool,
    pub devices: Vec<DeviceView>,
}

impl RobotView {
    /// A robot at rest with every link healthy: the default hardware's press and arm
    /// (named as the profile names them), joints parked at 0° as the simulator starts.
    pub fn at_rest() -> RobotView {
        let hw = crate::profile::hardware::HardwareConfig::default();
        let dev = |name: &str, bus: &str| DeviceView {
            name: name.into(),
            bus: bus.into(),
            link: LinkHealth::Ok,
            faults: Vec::new(),
        };
        RobotView {
            left_wheel_rpm: 0.0,
            right_wheel_rpm: 0.0,
            speed_m_s: 0.0,
            actuators: std::iter::once(&hw.press)
                .chain(hw.arm_pitch.iter().map(|j| &j.actuator))
                .map(|a| ActuatorView {
                    name: a.name.clone(),
                    stroke_mm: 0.0,
                    max_stroke_mm: a.max_stroke_mm,
                    current_a: 0.0,
                })
                .collect(),
            arm_joints_deg: (0..hw.arm_pitch.len())
                .map(|i| (hw.arm_joint_name(i), 0.0))
                .collect(),
            roll_angle_deg: 0.0,
            roll_temperature_c: 24.0,
            roll_current_a: 0.0,
            cutter: CutterState::Safe,
            cutter_speed_rpm: 0.0,
            gimbal_tilt_deg: 0.0,
            tool: Tool::Camera,
            estop_engaged: false,
            devices: vec![
                dev("hub-left", "rs485 #1"),
                dev("hub-right", "rs485 #2"),
                dev("press", "rs485 #3"),
                dev("gimbal", "rs485 #4"),
                dev("cutter", "rs485 #5"),
                dev("roll", "can 0x141"),
            ],
        }
    }

    /// Devices that have a fault or a lost link.
    pub fn faulty_devices(&self) -> impl Iterator<Item = &DeviceView> {
        self.devices
            .iter()
            .filter(|d| !d.faults.is_empty() || d.link == LinkHealth::Lost)
    }
}

/// The joint circle found in a frame, image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub cx: f64,
    pub cy: f64,
    pub r: f64,
}

/// A defect's box in a frame, image pixels, with its code for the label.
#[derive(Debug, Clone, PartialEq)]
pub struct DefectBox {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
    pub code: String,
}

/// A small RGB image (row-major, 3 bytes a pixel) with its overlays. Producers downscale
/// off the UI thread (see [`CameraFrame::from_bgr`]) so drawing never touches a large image.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub circle: Option<Circle>,
    pub boxes: Vec<DefectBox>,
    /// The frame index it came from (shown under the picture).
    pub frame: u64,
}

impl CameraFrame {
    /// Build from a BGR buffer of `width`×`height`, keeping at most `max_width` pixels
    /// across (nearest-neighbour, integer step); overlays are rescaled to match.
    pub fn from_bgr(
        bgr: &[u8],
        width: usize,
        height: usize,
        max_width: usize,
        circle: Option<Circle>,
        boxes: Vec<DefectBox>,
        frame: u64,
    ) -> CameraFrame {
        let step = width.div_ceil(max_width.max(1)).max(1);
        let (w, h) = (width / step, height / step);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let i = ((y * step) * width + x * step) * 3;
                match bgr.get(i..i + 3) {
                    Some(p) => rgb.extend_from_slice(&[p[2], p[1], p[0]]),
                    None => rgb.extend_from_slice(&[0, 0, 0]),
                }
            }
        }
        let s = step as f64;
        CameraFrame {
            width: w,
            height: h,
            rgb,
            circle: circle.map(|c| Circle {
                cx: c.cx / s,
                cy: c.cy / s,
                r: c.r / s,
            }),
            boxes: boxes
                .into_iter()
                .map(|b| DefectBox {
                    x: b.x / s,
                    y: b.y / s,
                    w: b.w / s,
                    h: b.h / s,
                    code: b.code,
                })
                .collect(),
            frame,
        }
    }

    /// The pixel at (x, y) as RGB; black outside the image.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        if x >= self.width || y >= self.height {
            return [0, 0, 0];
        }
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}
