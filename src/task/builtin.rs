//! The built-in tasks: the paper's training targets and its test trajectories.

use rand::Rng;

use super::trajectory::Trajectory;
use crate::units::{Plant, Tracking};

/// Length of a training episode and of the paper's vertical-arm tests, s (1800 steps of 100 ms).
pub const EPISODE_S: f64 = 180.0;
/// Training targets change every 50 steps.
pub const TARGET_HOLD_S: f64 = 5.0;

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum TaskName {
    /// Random targets held 5 s each for 3 min (training episodes; depends on the seed).
    Random,
    /// Random steps, ramps and sinusoids for 3 min (depends on the seed): moving targets, for
    /// training and for evaluating on trajectories no training saw.
    Mixed,
    /// The paper's first test: an arbitrary 3-min trajectory with holds, steps and ramps.
    Ramps,
    /// The paper's second test: 70 and 20 deg alternating every 10 s for 3 min.
    Periodic,
    /// The 6-min horizontal-arm test trajectory (holds, steps and ramps over 20..110 deg).
    #[value(name = "horizontal-6min")]
    #[serde(rename = "horizontal-6min")]
    Horizontal6Min,
    /// Cycling: cadence steps between 20 and 45 rpm every 30 s, from rest, for 3 min.
    CadenceSteps,
    /// Cycling: cadence holds and ramps between 20 and 45 rpm, from rest, for 3 min.
    CadenceRamps,
}

impl TaskName {
    pub fn name(self) -> &'static str {
        match self {
            TaskName::Random => "random",
            TaskName::Mixed => "mixed",
            TaskName::Ramps => "ramps",
            TaskName::Periodic => "periodic",
            TaskName::Horizontal6Min => "horizontal-6min",
            TaskName::CadenceSteps => "cadence-steps",
            TaskName::CadenceRamps => "cadence-ramps",
        }
    }

    /// What the task's targets are (random and mixed targets fit every plant).
    pub fn tracking(self) -> Option<Tracking> {
        match self {
            TaskName::Random | TaskName::Mixed => None,
            TaskName::Ramps | TaskName::Periodic | TaskName::Horizontal6Min => {
                Some(Tracking::ElbowAngle)
            }
            TaskName::CadenceSteps | TaskName::CadenceRamps => Some(Tracking::Cadence),
        }
    }

    /// Whether the task can run on `plant` (an elbow trajectory cannot be pedalled).
    pub fn fits(self, plant: Plant) -> bool {
        self.tracking().is_none_or(|t| t == plant.tracking())
    }

    /// The plant's default test task.
    pub fn default_for(plant: Plant) -> Self {
        match plant {
            Plant::VerticalArm => TaskName::Ramps,
            Plant::HorizontalArm => TaskName::Horizontal6Min,
            Plant::Cycling => TaskName::CadenceSteps,
        }
    }

    /// The task's targets on `plant` (see [`TaskName::fits`]: a task that does not fit the plant
    /// keeps its own kind of target).
    pub fn trajectory(self, plant: Plant, rng: &mut impl Rng) -> Trajectory {
        let tracking = plant.tracking();
        match self {
            TaskName::Random => Trajectory::random_steps(
                rng,
                EPISODE_S,
                TARGET_HOLD_S,
                tracking,
                usable_range_deg(plant),
            ),
            TaskName::Mixed => Trajectory::mixed(rng, EPISODE_S, tracking, usable_range_deg(plant)),
            TaskName::Ramps => Trajectory::from_degrees(&RAMPS),
            TaskName::Periodic => periodic(),
            TaskName::Horizontal6Min => Trajectory::from_degrees(&HORIZONTAL_6MIN),
            TaskName::CadenceSteps => Trajectory::from_shown(Tracking::Cadence, &CADENCE_STEPS),
            TaskName::CadenceRamps => Trajectory::from_shown(Tracking::Cadence, &CADENCE_RAMPS),
        }
    }
}

/// (s, rpm): six 30-s steps, up and down, the crank starting from rest.
const CADENCE_STEPS: [(f64, f64); 12] = [
    (0.0, 30.0),
    (30.0, 30.0),
    (30.0, 45.0),
    (60.0, 45.0),
    (60.0, 25.0),
    (90.0, 25.0),
    (90.0, 40.0),
    (120.0, 40.0),
    (120.0, 20.0),
    (150.0, 20.0),
    (150.0, 35.0),
    (180.0, 35.0),
];

/// (s, rpm): holds and ramps of 0.3 to 0.6 rpm/s, the crank starting from rest.
const CADENCE_RAMPS: [(f64, f64); 7] = [
    (0.0, 30.0),
    (20.0, 30.0),
    (45.0, 45.0),
    (70.0, 45.0),
    (120.0, 20.0),
    (140.0, 20.0),
    (180.0, 40.0),
];

/// Target range for random training targets, deg (inside 0..130 with room to overshoot), or
/// rpm for cycling.
pub fn usable_range_deg(plant: Plant) -> (f64, f64) {
    match plant {
        Plant::VerticalArm => (10.0, 110.0),
        Plant::HorizontalArm => (20.0, 110.0),
        // The paper's cadences, rpm.
        Plant::Cycling => (20.0, 50.0),
    }
}

/// (s, deg): hold, ramp up, hold, step down, slow ramps both ways, a fast ramp at the end.
const RAMPS: [(f64, f64); 20] = [
    (0.0, 20.0),
    (10.0, 20.0),
    (20.0, 60.0),
    (30.0, 60.0),
    (35.0, 90.0),
    (45.0, 90.0),
    (45.0, 40.0),
    (60.0, 40.0),
    (80.0, 100.0),
    (90.0, 100.0),
    (110.0, 30.0),
    (120.0, 30.0),
    (120.0, 75.0),
    (135.0, 75.0),
    (145.0, 50.0),
    (155.0, 50.0),
    (165.0, 100.0),
    (172.0, 100.0),
    (172.0, 60.0),
    (180.0, 60.0),
];

fn periodic() -> Trajectory {
    let mut points = Vec::new();
    for k in 0..18 {
        let t = f64::from(k) * 10.0;
        let deg = if k % 2 == 0 { 70.0 } else { 20.0 };
        points.push((t, deg));
        points.push((t + 10.0, deg));
    }
    Trajectory::from_degrees(&points)
}

/// (s, deg) over 6 minutes.
const HORIZONTAL_6MIN: [(f64, f64); 30] = [
    (0.0, 60.0),
    (15.0, 60.0),
    (15.0, 90.0),
    (30.0, 90.0),
    (45.0, 40.0),
    (60.0, 40.0),
    (60.0, 100.0),
    (75.0, 100.0),
    (95.0, 30.0),
    (110.0, 30.0),
    (110.0, 70.0),
    (130.0, 70.0),
    (150.0, 105.0),
    (165.0, 105.0),
    (165.0, 50.0),
    (185.0, 50.0),
    (200.0, 80.0),
    (215.0, 80.0),
    (215.0, 25.0),
    (235.0, 25.0),
    (260.0, 95.0),
    (275.0, 95.0),
    (275.0, 60.0),
    (295.0, 60.0),
    (310.0, 35.0),
    (325.0, 35.0),
    (325.0, 85.0),
    (340.0, 85.0),
    (355.0, 55.0),
    (360.0, 55.0),
];

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn test_tasks_have_the_paper_lengths_and_stay_in_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for (task, plant, seconds) in [
            (TaskName::Ramps, Plant::VerticalArm, 180.0),
            (TaskName::Periodic, Plant::VerticalArm, 180.0),
            (TaskName::Random, Plant::VerticalArm, 180.0),
            (TaskName::Mixed, Plant::VerticalArm, 180.0),
            (TaskName::Horizontal6Min, Plant::HorizontalArm, 360.0),
        ] {
            let t = task.trajectory(plant, &mut rng);
            assert_eq!(t.duration(), seconds, "{task:?}");
            assert!(task.fits(plant));
            // Random and mixed targets fit any plant; the arm's test trajectories do not pedal.
            assert_eq!(task.fits(Plant::Cycling), task.tracking().is_none());
            for (_, deg) in t.points_shown(Tracking::ElbowAngle) {
                assert!((10.0..=110.0).contains(&deg), "{task:?} {deg}");
            }
        }
        for task in [
            TaskName::CadenceSteps,
            TaskName::CadenceRamps,
            TaskName::Random,
            TaskName::Mixed,
        ] {
            let t = task.trajectory(Plant::Cycling, &mut rng);
            assert_eq!(t.duration(), 180.0, "{task:?}");
            assert!(task.fits(Plant::Cycling));
            for (_, rpm) in t.points_shown(Tracking::Cadence) {
                assert!((20.0..=50.0).contains(&rpm), "{task:?} {rpm}");
            }
        }
        assert!(!TaskName::CadenceSteps.fits(Plant::VerticalArm));
        let p = periodic();
        assert!((p.target_at(5.0).to_degrees() - 70.0).abs() < 1e-9);
        assert!((p.target_at(15.0).to_degrees() - 20.0).abs() < 1e-9);
    }
}
