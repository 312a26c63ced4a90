//! The project's vocabulary: the types every other module speaks in (plants, muscle groups,
//! levels, intensities, what a controller sees and what reaches a muscle). Nothing here depends
//! on another module of the crate, so everything can depend on it.

use serde::{Deserialize, Serialize};

mod tracking;
pub use tracking::{DEG_S_PER_RPM, RAD_S_PER_RPM, Tracking};

/// Control period of every loop, s (the paper's 100 ms, covering the muscle's delayed response).
pub const CONTROL_PERIOD_S: f64 = 0.1;

/// Which limb and posture is simulated or stimulated.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Plant {
    /// Upper arm vertical, forearm lifted against gravity; the biceps group is stimulated.
    VerticalArm,
    /// Arm on a table (gravity compensated); biceps and triceps groups are stimulated.
    HorizontalArm,
    /// Both legs on a bike's crank; rectus femoris, gluteus maximus and hamstrings of each leg
    /// are stimulated to pedal at a cadence.
    Cycling,
}

impl Plant {
    pub fn name(self) -> &'static str {
        match self {
            Plant::VerticalArm => "vertical-arm",
            Plant::HorizontalArm => "horizontal-arm",
            Plant::Cycling => "cycling",
        }
    }

    /// What a controller of this plant makes follow its target.
    pub fn tracking(self) -> Tracking {
        match self {
            Plant::VerticalArm | Plant::HorizontalArm => Tracking::ElbowAngle,
            Plant::Cycling => Tracking::Cadence,
        }
    }

    /// Muscle group driven by each stimulation channel, in channel order.
    pub fn channels(self) -> &'static [MuscleGroup] {
        match self {
            Plant::VerticalArm => &[MuscleGroup::Biceps],
            Plant::HorizontalArm => &[MuscleGroup::Biceps, MuscleGroup::Triceps],
            Plant::Cycling => &MuscleGroup::LEGS,
        }
    }
}

impl std::fmt::Display for Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The muscle groups a surface electrode pair can reach: the arm's two, and the three of each
/// leg the cycling plant stimulates (`_r` right, `_l` left).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MuscleGroup {
    Biceps,
    Triceps,
    RectFemR,
    GlutMaxR,
    HamstringsR,
    RectFemL,
    GlutMaxL,
    HamstringsL,
}

impl MuscleGroup {
    /// The cycling plant's channels, in channel order (the order of the simulator's excitation
    /// columns).
    pub const LEGS: [MuscleGroup; 6] = [
        MuscleGroup::RectFemR,
        MuscleGroup::GlutMaxR,
        MuscleGroup::HamstringsR,
        MuscleGroup::RectFemL,
        MuscleGroup::GlutMaxL,
        MuscleGroup::HamstringsL,
    ];

    /// The name in files (profiles, CSV columns, recordings).
    pub fn name(self) -> &'static str {
        match self {
            MuscleGroup::Biceps => "biceps",
            MuscleGroup::Triceps => "triceps",
            MuscleGroup::RectFemR => "rect_fem_r",
            MuscleGroup::GlutMaxR => "glut_max_r",
            MuscleGroup::HamstringsR => "hamstrings_r",
            MuscleGroup::RectFemL => "rect_fem_l",
            MuscleGroup::GlutMaxL => "glut_max_l",
            MuscleGroup::HamstringsL => "hamstrings_l",
        }
    }
}

/// Which controller to run.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The PID baseline with the tuned gains for the plant.
    #[default]
    Pid,
    /// A GRU + SAC policy (a folder from `stimloop train`).
    Rl,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
            ControllerKind::Rl => "rl",
        }
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Gains of the PID, for angles in rad and time in s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain, stimulation per rad.
    pub kp: f64,
    /// Integral gain, stimulation per rad s.
    pub ki: f64,
    /// Derivative gain, stimulation per rad/s.
    pub kd: f64,
    /// How far ahead the PID tracks the target, s: its error is the target `lead_s` from now
    /// (read off the target's preview, linear between its points) minus the angle, so it starts
    /// moving before a step or a ramp arrives. 0..=0.6 (the preview's reach), default 0: no
    /// lead, as gains written before it read.
    #[serde(default)]
    pub lead_s: f64,
}

impl PidGains {
    /// Gains tuned on the simulator with `stimloop tune-pid` on continuous stimulation: the best
    /// mean RMSE over random-target episodes on sampled patients. A profile may hold its own,
    /// tuned through its table (`stimloop tune-pid --profile`). Each is the search's best with
    /// its lead, the fair baseline for a learned controller that sees the preview too (the
    /// arms' without a lead were kp 0.8, ki 2.4, kd 0.1 and kp 0.6, ki 1.2, kd 0.1: 1.2..1.4
    /// times the RMSE, docs/RL.md).
    pub fn tuned(plant: Plant) -> Self {
        match plant {
            Plant::VerticalArm => Self {
                kp: 0.6,
                ki: 2.4,
                kd: 0.07,
                lead_s: 0.1,
            },
            Plant::HorizontalArm => Self {
                kp: 0.45,
                ki: 1.2,
                kd: 0.07,
                lead_s: 0.1,
            },
            // Per rad/s of cadence error: the pattern PID's (`control::pattern`), with the lead
            // the search chose: the fair baseline for a policy that sees the preview too.
            Plant::Cycling => Self {
                kp: 1.5,
                ki: 0.003,
                kd: 0.0,
                lead_s: 0.45,
            },
        }
    }
}

/// What a controller sees: the elbow's angle and velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Time since the start of the episode, s.
    pub time_s: f64,
    pub angle_rad: f64,
    pub velocity_rad_s: f64,
}

/// Levels in every intensity table (level 0, off, is implicit).
pub const LEVELS: usize = 20;

/// One of a profile's stimulation levels: 0 (off) or 1..=[`LEVELS`], a row of the patient's
/// intensity table. Checked on construction, so no other value exists.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(try_from = "u8", into = "u8")]
pub struct Level(u8);

impl Level {
    pub const OFF: Level = Level(0);
    pub const MAX: Level = Level(LEVELS as u8);

    /// None outside 0..=[`LEVELS`].
    pub const fn new(level: u8) -> Option<Level> {
        if level as usize <= LEVELS {
            Some(Level(level))
        } else {
            None
        }
    }

    /// The nearest level to a controller's output `u` (0..1 of the table; NaN is off).
    pub fn nearest(u: f64) -> Level {
        if u.is_nan() {
            return Level::OFF;
        }
        Level((u.clamp(0.0, 1.0) * LEVELS as f64).round() as u8)
    }

    pub const fn get(self) -> u8 {
        self.0
    }

    pub const fn is_off(self) -> bool {
        self.0 == 0
    }

    /// The level as a fraction of the table, 0..1 (level / [`LEVELS`]).
    pub fn fraction(self) -> f64 {
        f64::from(self.0) / LEVELS as f64
    }

    /// Row of the intensity table (level 1 is row 0); None for off.
    pub fn row(self) -> Option<usize> {
        (self.0 > 0).then(|| usize::from(self.0) - 1)
    }

    /// `n` levels higher, at most [`Level::MAX`].
    pub fn raised(self, n: u8) -> Level {
        Level(self.0.saturating_add(n).min(LEVELS as u8))
    }
}

impl TryFrom<u8> for Level {
    type Error = String;
    fn try_from(level: u8) -> Result<Self, Self::Error> {
        Level::new(level).ok_or_else(|| format!("level {level} is not 0..={LEVELS}"))
    }
}

impl PartialEq<u8> for Level {
    fn eq(&self, other: &u8) -> bool {
        self.0 == *other
    }
}

impl From<Level> for u8 {
    fn from(level: Level) -> u8 {
        level.0
    }
}

impl std::fmt::Display for Level {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// One stimulation intensity: a (current, pulse width) pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Intensity {
    pub current_ma: u8,
    pub pulse_width_us: u16,
}

impl Intensity {
    /// Charge per pulse, nC (what recruits motor units).
    pub fn charge_nc(self) -> u32 {
        u32::from(self.current_ma) * u32::from(self.pulse_width_us)
    }
}

/// The stimulator's current range: even milliamperes, 0..=126 (2 mA resolution).
pub fn device_current_ok(ma: u8) -> bool {
    ma <= 126 && ma.is_multiple_of(2)
}

/// The stimulator's pulse-width range: 0 (no pulse) or 20..=500 us.
pub fn device_pulse_width_ok(us: u16) -> bool {
    us == 0 || (20..=500).contains(&us)
}

/// What reaches one channel's muscle for one control period: the safety gate's decision, the
/// only input of a rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stimulus {
    Off,
    /// A pulse of the profile's table: `level`'s own pulse, or (a profile with
    /// `resolution = "pulse-width"`) `level`'s current with a longer pulse, whose charge lies
    /// between `level`'s and the next level's.
    Pulse {
        /// The level whose current the pulse has (the lower of the two around its charge).
        level: Level,
        /// The pulse sent.
        intensity: Intensity,
        /// Where the pulse's charge lies between `level`'s (0) and the next level's (1), by
        /// charge: 0 for a level's own pulse, always below 1.
        sublevel: f64,
    },
    /// The paper's continuous stimulation, 0..1 of full recruitment: simulation only (no
    /// stimulator takes it; a hardware rig refuses it).
    Continuous(f64),
}

impl Stimulus {
    /// A level's own pulse (no sub-level).
    pub fn level_pulse(level: Level, intensity: Intensity) -> Self {
        Stimulus::Pulse {
            level,
            intensity,
            sublevel: 0.0,
        }
    }

    /// Stimulation as a fraction of the most there is, 0..1: the delivered (fractional) level's
    /// fraction of the table ((level + sublevel) / [`LEVELS`]), or the continuous value. The
    /// "stimulation" of every metric.
    pub fn fraction(self) -> f64 {
        match self {
            Stimulus::Off => 0.0,
            Stimulus::Pulse { .. } => self.position() / LEVELS as f64,
            Stimulus::Continuous(u) => u,
        }
    }

    /// The delivered level, fractional: level + sublevel (0 when off or continuous).
    pub fn position(self) -> f64 {
        match self {
            Stimulus::Pulse {
                level, sublevel, ..
            } => f64::from(level.get()) + sublevel,
            _ => 0.0,
        }
    }

    /// The level sent (off for continuous stimulation, which has none).
    pub fn level(self) -> Level {
        match self {
            Stimulus::Pulse { level, .. } => level,
            _ => Level::OFF,
        }
    }

    /// The pulse sent, if any.
    pub fn intensity(self) -> Option<Intensity> {
        match self {
            Stimulus::Pulse { intensity, .. } => Some(intensity),
            _ => None,
        }
    }

    pub fn is_off(self) -> bool {
        match self {
            Stimulus::Off => true,
            Stimulus::Pulse { level, .. } => level.is_off(),
            Stimulus::Continuous(u) => u <= 0.0,
        }
    }
}

/// The colour of each channel's series, in channel order (RGB), one palette for the app's plots,
/// the PDF report and the figures: the arm's biceps red and triceps green; on the bike the right
/// leg's three muscles, then the left's.
pub const CHANNEL_RGB: [[u8; 3]; 6] = [
    [220, 60, 60],
    [40, 160, 80],
    [230, 140, 20],
    [40, 90, 200],
    [140, 60, 170],
    [20, 160, 170],
];

/// The colour of channel `c`'s series (the palette repeats past six).
pub fn channel_rgb(c: usize) -> [u8; 3] {
    CHANNEL_RGB[c % CHANNEL_RGB.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_checked_and_round_to_the_nearest() {
        assert_eq!(Level::new(20), Some(Level::MAX));
        assert_eq!(Level::new(21), None);
        assert!(Level::try_from(200).is_err());
        assert_eq!(Level::nearest(0.124).get(), 2);
        assert_eq!(Level::nearest(f64::NAN), Level::OFF);
        assert_eq!(Level::nearest(7.0), Level::MAX);
        assert_eq!(Level::new(18).unwrap().raised(3), Level::MAX);
        assert_eq!(Level::new(1).unwrap().row(), Some(0));
        assert_eq!(Level::OFF.row(), None);
        let json = serde_json::to_string(&Level::new(7).unwrap()).unwrap();
        assert_eq!(json, "7");
        assert!(serde_json::from_str::<Level>("21").is_err());
    }

    #[test]
    fn stimulation_fraction_names_what_was_delivered() {
        let intensity = Intensity {
            current_ma: 20,
            pulse_width_us: 200,
        };
        let pulse = Stimulus::level_pulse(Level::new(5).unwrap(), intensity);
        assert_eq!(pulse.fraction(), 0.25);
        assert_eq!(pulse.intensity(), Some(intensity));
        let between = Stimulus::Pulse {
            level: Level::new(5).unwrap(),
            intensity: Intensity {
                current_ma: 20,
                pulse_width_us: 210,
            },
            sublevel: 0.5,
        };
        assert_eq!(between.fraction(), 5.5 / 20.0);
        assert_eq!(between.position(), 5.5);
        assert_eq!(between.level(), Level::new(5).unwrap());
        assert_eq!(Stimulus::Continuous(0.3).fraction(), 0.3);
        assert!(Stimulus::Off.is_off());
        assert_eq!(Plant::HorizontalArm.channels().len(), 2);
    }
}
