//! Open-loop runs: muscle excitations from a schedule, no controller (validation against OpenSim).
//! The arm takes its six muscles' excitations, the bike its six stimulated muscles'.

use std::io::Write;
use std::path::Path;

use crate::input::{InputError, check_times, read_numeric_csv};
use crate::model::arm::{Arm, ArmState, MUSCLES};
use crate::model::cycling::{Cycling, CyclingState, STIMULATED, STIMULATED_COUNT};
use crate::model::geometry::MUSCLE_COUNT;

/// Column names of an arm excitation file after `t`.
pub fn muscle_names() -> [&'static str; MUSCLE_COUNT] {
    MUSCLES.map(|m| m.name)
}

/// Excitations per muscle over time, each row held until the next (zero-order hold).
#[derive(Debug, Clone, PartialEq)]
pub struct ExcitationSchedule<const N: usize = MUSCLE_COUNT> {
    rows: Vec<(f64, [f64; N])>,
}

impl<const N: usize> ExcitationSchedule<N> {
    pub fn new(rows: Vec<(f64, [f64; N])>) -> Self {
        assert!(!rows.is_empty());
        Self { rows }
    }

    /// Reads `t` and one column per muscle named `columns` (t in s, excitations 0..1): for the
    /// arm `t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA` ([`muscle_names`]).
    pub fn load_csv(path: &Path, columns: &[&str; N]) -> Result<Self, InputError> {
        let mut header = vec!["t"];
        header.extend(columns);
        let rows = read_numeric_csv(path, &header)?;
        check_times(path, &rows, false)?;
        let mut out = Vec::with_capacity(rows.len());
        for (line, row) in rows {
            for (name, v) in header.iter().zip(&row).skip(1) {
                if !(0.0..=1.0).contains(v) {
                    return Err(InputError::line(
                        path,
                        line,
                        format!("column `{name}`: excitation must be within 0..1, got {v}"),
                    ));
                }
            }
            let mut e = [0.0; N];
            e.copy_from_slice(&row[1..]);
            out.push((row[0], e));
        }
        Ok(Self::new(out))
    }

    /// Time of the last row, s.
    pub fn last_time(&self) -> f64 {
        self.rows[self.rows.len() - 1].0
    }

    /// Excitations in force at time t (the first row also covers any time before it).
    pub fn at(&self, t: f64) -> &[f64; N] {
        let i = self.rows.partition_point(|r| r.0 <= t + 1e-9);
        &self.rows[i.saturating_sub(1)].1
    }
}

/// Runs the arm under the schedule for `duration` s, sampling the state every `sample_every` s
/// (the first sample after one interval). Excitations change at sample boundaries, so schedules
/// should change on multiples of `sample_every`.
pub fn run(
    arm: &mut Arm,
    schedule: &ExcitationSchedule,
    duration: f64,
    sample_every: f64,
) -> Vec<ArmState> {
    let samples = (duration / sample_every).round() as usize;
    (0..samples)
        .map(|k| {
            arm.advance(schedule.at(k as f64 * sample_every), sample_every);
            *arm.state()
        })
        .collect()
}

/// One sample of a cycling run: the state and the pose it fixes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CyclingSample {
    pub state: CyclingState,
    /// hip_flexion_r, knee_angle_r, hip_flexion_l, knee_angle_l, rad.
    pub joints: [f64; 4],
}

/// Runs the bike under the schedule of the six stimulated muscles for `duration` s, sampling
/// every `sample_every` s from the start (t = 0 included, as OpenSim's cycling runs).
pub fn run_cycling(
    bike: &mut Cycling,
    schedule: &ExcitationSchedule<STIMULATED_COUNT>,
    duration: f64,
    sample_every: f64,
) -> Vec<CyclingSample> {
    let sample = |bike: &Cycling| CyclingSample {
        state: *bike.state(),
        joints: bike.joints(),
    };
    let samples = (duration / sample_every).round() as usize;
    let mut out = Vec::with_capacity(samples + 1);
    out.push(sample(bike));
    for k in 0..samples {
        bike.advance(schedule.at(k as f64 * sample_every), sample_every);
        out.push(sample(bike));
    }
    out
}

/// Writes a cycling run as CSV: `t,crank_rad,crank_rad_s,hip_flexion_r,knee_angle_r,
/// hip_flexion_l,knee_angle_l`, then `a_<m>`, `F_<m>` (tendon force, N) and `fatigue_<m>` per
/// stimulated muscle.
pub fn write_cycling_csv(path: &Path, samples: &[CyclingSample]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut header: Vec<String> = [
        "t",
        "crank_rad",
        "crank_rad_s",
        "hip_flexion_r",
        "knee_angle_r",
        "hip_flexion_l",
        "knee_angle_l",
    ]
    .map(String::from)
    .into();
    for prefix in ["a", "F", "fatigue"] {
        header.extend(
            crate::model::cycling::stimulated_names()
                .iter()
                .map(|n| format!("{prefix}_{n}")),
        );
    }
    writeln!(out, "{}", header.join(","))?;
    for sample in samples {
        let s = &sample.state;
        write!(out, "{:.3},{:.6},{:.6}", s.time, s.crank_rad, s.crank_rad_s)?;
        for q in sample.joints {
            write!(out, ",{q:.6}")?;
        }
        for m in STIMULATED {
            write!(out, ",{:.5}", s.activation[m])?;
        }
        for m in STIMULATED {
            write!(out, ",{:.3}", s.tendon_force[m])?;
        }
        for f in s.fatigue {
            write!(out, ",{:.6}", f.fatigued)?;
        }
        writeln!(out)?;
    }
    out.flush()
}

/// Writes samples as CSV: `t,elbow_rad,elbow_rad_s`, then `a_<m>`, `F_<m>` (tendon force, N) and
/// `fatigue_<m>` (fatigued fraction MF) per muscle.
pub fn write_csv(path: &Path, samples: &[ArmState]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let names = muscle_names();
    let mut header = vec!["t".to_owned(), "elbow_rad".into(), "elbow_rad_s".into()];
    for prefix in ["a", "F", "fatigue"] {
        header.extend(names.iter().map(|n| format!("{prefix}_{n}")));
    }
    writeln!(out, "{}", header.join(","))?;
    for s in samples {
        write!(out, "{:.3},{:.6},{:.6}", s.time, s.angle, s.velocity)?;
        for a in s.activation {
            write!(out, ",{a:.5}")?;
        }
        for f in s.tendon_force {
            write!(out, ",{f:.3}")?;
        }
        for f in s.fatigue {
            write!(out, ",{:.6}", f.fatigued)?;
        }
        writeln!(out)?;
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_order_hold() {
        let s = ExcitationSchedule::new(vec![(0.0, [0.1; 6]), (1.0, [0.5; 6])]);
        assert_eq!(s.at(0.5)[0], 0.1);
        assert_eq!(s.at(1.0)[0], 0.5);
        assert_eq!(s.at(7.0)[0], 0.5);
    }

    #[test]
    fn out_of_range_excitation_names_column_and_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("e.csv");
        std::fs::write(
            &path,
            "t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA\n0,0,0,0,0.1,0.1,0.1\n1,0,0,0,1.2,0,0\n",
        )
        .expect("write");
        let e = ExcitationSchedule::load_csv(&path, &muscle_names())
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("e.csv:3: column `BIClong`: excitation must be within 0..1, got 1.2"),
            "{e}"
        );
    }
}
