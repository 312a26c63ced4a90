//! Open-loop runs: muscle excitations from a schedule, no controller (validation against OpenSim).

use std::io::Write;
use std::path::Path;

use crate::input::{InputError, check_times, read_numeric_csv};
use crate::model::arm::{Arm, ArmState, MUSCLES};
use crate::model::geometry::MUSCLE_COUNT;

/// Column names of an excitation file after `t`.
pub fn muscle_names() -> [&'static str; MUSCLE_COUNT] {
    MUSCLES.map(|m| m.name)
}

/// Excitations per muscle over time, each row held until the next (zero-order hold).
#[derive(Debug, Clone, PartialEq)]
pub struct ExcitationSchedule {
    rows: Vec<(f64, [f64; MUSCLE_COUNT])>,
}

impl ExcitationSchedule {
    pub fn new(rows: Vec<(f64, [f64; MUSCLE_COUNT])>) -> Self {
        assert!(!rows.is_empty());
        Self { rows }
    }

    /// Reads `t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA` (t in s, excitations 0..1).
    pub fn load_csv(path: &Path) -> Result<Self, InputError> {
        let mut header = vec!["t"];
        header.extend(muscle_names());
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
            let mut e = [0.0; MUSCLE_COUNT];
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
    pub fn at(&self, t: f64) -> &[f64; MUSCLE_COUNT] {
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
        let e = ExcitationSchedule::load_csv(&path).unwrap_err().to_string();
        assert!(
            e.ends_with("e.csv:3: column `BIClong`: excitation must be within 0..1, got 1.2"),
            "{e}"
        );
    }
}
