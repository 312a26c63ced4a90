//! One closed-loop run of a controller on a limb along a trajectory, and its time series.

use std::io::Write;
use std::path::Path;

use super::metrics::Metrics;
use super::trajectory::Trajectory;
use crate::control::Controller;
use crate::limb::{Limb, LimbFault};
use crate::units::CONTROL_PERIOD_S;
use crate::units::MuscleGroup;

/// One control period, recorded at its end.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// End of the period, s.
    pub time_s: f64,
    /// Target requested for the period, rad.
    pub target_rad: f64,
    /// Angle and velocity reached at the end of the period.
    pub angle_rad: f64,
    pub velocity_rad_s: f64,
    /// Stimulation applied during the period, 0..1 per channel.
    pub stimulation: Vec<f64>,
    /// True force capacity per channel group at the end (0..1), where known.
    pub capacity: Option<Vec<f64>>,
}

impl StepRecord {
    /// The paper's reward: minus the absolute tracking error in rad.
    pub fn reward(&self) -> f64 {
        -(self.target_rad - self.angle_rad).abs()
    }
}

/// The time series of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLog {
    pub channels: Vec<MuscleGroup>,
    pub initial_angle_rad: f64,
    pub initial_velocity_rad_s: f64,
    pub records: Vec<StepRecord>,
}

impl EpisodeLog {
    pub fn targets_deg(&self) -> Vec<f64> {
        self.records
            .iter()
            .map(|r| r.target_rad.to_degrees())
            .collect()
    }

    pub fn angles_deg(&self) -> Vec<f64> {
        self.records
            .iter()
            .map(|r| r.angle_rad.to_degrees())
            .collect()
    }

    pub fn metrics(&self) -> Metrics {
        let stimulation: Vec<Vec<f64>> =
            self.records.iter().map(|r| r.stimulation.clone()).collect();
        Metrics::compute(&self.targets_deg(), &self.angles_deg(), &stimulation)
    }

    /// Writes the series as CSV: `t,target_deg,angle_deg,velocity_deg_s,reward`, then
    /// `stim_<group>` and, in simulation, `max_force_pct_<group>` per channel.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut header = vec![
            "t".to_owned(),
            "target_deg".into(),
            "angle_deg".into(),
            "velocity_deg_s".into(),
            "reward".into(),
        ];
        header.extend(self.channels.iter().map(|g| format!("stim_{}", g.name())));
        let has_capacity = self.records.first().is_some_and(|r| r.capacity.is_some());
        if has_capacity {
            header.extend(
                self.channels
                    .iter()
                    .map(|g| format!("max_force_pct_{}", g.name())),
            );
        }
        writeln!(out, "{}", header.join(","))?;
        for r in &self.records {
            write!(
                out,
                "{:.1},{:.4},{:.4},{:.4},{:.6}",
                r.time_s,
                r.target_rad.to_degrees(),
                r.angle_rad.to_degrees(),
                r.velocity_rad_s.to_degrees(),
                r.reward()
            )?;
            for s in &r.stimulation {
                write!(out, ",{s:.5}")?;
            }
            for c in r.capacity.iter().flatten() {
                write!(out, ",{:.3}", 100.0 * c)?;
            }
            writeln!(out)?;
        }
        out.flush()
    }
}

/// Runs `controller` on `limb` for the length of `trajectory`.
pub fn run(
    limb: &mut dyn Limb,
    controller: &mut dyn Controller,
    trajectory: &Trajectory,
) -> Result<EpisodeLog, LimbFault> {
    let steps = (trajectory.duration() / CONTROL_PERIOD_S).round() as usize;
    controller.reset();
    let mut observation = limb.observe();
    let start = observation.time_s;
    let mut log = EpisodeLog {
        channels: limb.channels().to_vec(),
        initial_angle_rad: observation.angle_rad,
        initial_velocity_rad_s: observation.velocity_rad_s,
        records: Vec::with_capacity(steps),
    };
    for k in 0..steps {
        let target = trajectory.target_at(k as f64 * CONTROL_PERIOD_S);
        let stimulation = controller.act(&observation, target);
        observation = limb.step(&stimulation)?;
        log.records.push(StepRecord {
            time_s: observation.time_s - start,
            target_rad: target,
            angle_rad: observation.angle_rad,
            velocity_rad_s: observation.velocity_rad_s,
            stimulation,
            capacity: limb.true_capacity(),
        });
    }
    Ok(log)
}
