//! A calibration's bursts as they were sent and seen, kept in a JSON file beside the patient's
//! recordings (`calibration <patient id> YYYY-MM-DD HH-MM.json`): single levels held for a
//! second sweep the recruitment curve far wider than a session does, so a twin fitted to them
//! (`stimloop twin --calibration`) knows where the patient's threshold and midpoint lie.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::calibration::{Burst, BurstStep};
use crate::units::{MuscleGroup, Plant};

/// Version of the file's layout.
pub const CALIBRATION_FORMAT: u32 = 1;

/// Start of a calibration file's name.
pub const CALIBRATION_PREFIX: &str = "calibration ";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationRecord {
    pub format: u32,
    pub patient_id: String,
    pub plant: Plant,
    pub channels: Vec<MuscleGroup>,
    pub software_version: String,
    /// Bursts in the order they ran.
    pub bursts: Vec<RecordedBurst>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedBurst {
    /// 1-based, as the app shows it.
    pub channel: usize,
    pub level: u8,
    /// From the first burst's start, s (the muscle recovers in between).
    pub started_s: f64,
    /// Why the gate cut it short, if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<String>,
    pub steps: Vec<BurstStep>,
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    #[error("{file}: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: not a calibration record: {source}")]
    Json {
        file: String,
        source: serde_json::Error,
    },
    #[error("{file}: {field}: {why}")]
    Invalid {
        file: String,
        field: String,
        why: String,
    },
}

impl CalibrationRecord {
    pub fn new(patient_id: &str, plant: Plant) -> Self {
        Self {
            format: CALIBRATION_FORMAT,
            patient_id: patient_id.to_owned(),
            plant,
            channels: plant.channels().to_vec(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            bursts: Vec::new(),
        }
    }

    /// Adds `burst`; its start is counted from the first burst's, `first` (None: it is the
    /// first).
    pub fn push(&mut self, burst: &Burst, first: Option<std::time::Instant>) {
        let started_s = first.map_or(0.0, |f| burst.at.saturating_duration_since(f).as_secs_f64());
        self.bursts.push(RecordedBurst {
            channel: burst.channel + 1,
            level: burst.level,
            started_s,
            stopped: burst.stopped.as_ref().map(ToString::to_string),
            steps: burst.trace.clone(),
        });
    }

    /// Writes the record whole (a crash leaves the previous version, never half a file).
    pub fn save(&self, path: &Path) -> Result<(), CalibrationFileError> {
        let io = |source| CalibrationFileError::Io {
            file: path.display().to_string(),
            source,
        };
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder).map_err(io)?;
        }
        let json = serde_json::to_vec_pretty(self).expect("a calibration record serialises");
        crate::output::replace(path, &json).map_err(io)
    }

    /// Reads and checks a record: every field that cannot be right is named.
    pub fn load(path: &Path) -> Result<Self, CalibrationFileError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| CalibrationFileError::Io {
            file: file.clone(),
            source,
        })?;
        let record: Self =
            serde_json::from_slice(&bytes).map_err(|source| CalibrationFileError::Json {
                file: file.clone(),
                source,
            })?;
        record.problem().map_or(Ok(record), |(field, why)| {
            Err(CalibrationFileError::Invalid { file, field, why })
        })
    }

    /// The first field that cannot be right, and why.
    fn problem(&self) -> Option<(String, String)> {
        if self.format != CALIBRATION_FORMAT {
            return Some((
                "format".into(),
                format!(
                    "{} (this StimLoop reads format {CALIBRATION_FORMAT})",
                    self.format
                ),
            ));
        }
        if self.channels != self.plant.channels() {
            return Some((
                "channels".into(),
                format!(
                    "{:?} are not the {}'s {:?}",
                    self.channels,
                    self.plant,
                    self.plant.channels()
                ),
            ));
        }
        let n = self.channels.len();
        let mut last_start = f64::NEG_INFINITY;
        for (b, burst) in self.bursts.iter().enumerate() {
            let at = |field: &str| format!("bursts[{b}].{field}");
            if burst.channel == 0 || burst.channel > n {
                return Some((at("channel"), format!("{} of {n}", burst.channel)));
            }
            if !burst.started_s.is_finite() || burst.started_s < last_start {
                return Some((
                    at("started_s"),
                    format!("{} (bursts run in order)", burst.started_s),
                ));
            }
            last_start = burst.started_s;
            let mut last_t = f64::NEG_INFINITY;
            for (k, s) in burst.steps.iter().enumerate() {
                let at = |field: &str| format!("bursts[{b}].steps[{k}].{field}");
                if !s.time_s.is_finite() || s.time_s <= last_t {
                    return Some((at("time_s"), format!("{} (steps run in order)", s.time_s)));
                }
                last_t = s.time_s;
                if !s.angle_deg.is_finite() {
                    return Some((at("angle_deg"), format!("{}", s.angle_deg)));
                }
                if s.charge_nc.len() != n {
                    return Some((
                        at("charge_nc"),
                        format!("{} values for {n} channels", s.charge_nc.len()),
                    ));
                }
                if let Some(q) = s.charge_nc.iter().find(|q| !q.is_finite() || **q < 0.0) {
                    return Some((at("charge_nc"), format!("{q} nC")));
                }
            }
        }
        None
    }

    /// The newest calibration of `patient_id` on `plant` in `folder` that sent a pulse (by the
    /// time the file was last written); files that cannot be read are passed over.
    pub fn newest_of(folder: &Path, patient_id: &str, plant: Plant) -> Option<(PathBuf, Self)> {
        let entries = std::fs::read_dir(folder).ok()?;
        entries
            .filter_map(Result::ok)
            .filter(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.starts_with(CALIBRATION_PREFIX) && name.ends_with(".json")
            })
            .filter_map(|e| {
                let written = e.metadata().and_then(|m| m.modified()).ok()?;
                let record = Self::load(&e.path()).ok()?;
                (record.patient_id == patient_id && record.plant == plant && record.pulses() > 0)
                    .then(|| (written, e.path(), record))
            })
            .max_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)))
            .map(|(_, path, record)| (path, record))
    }

    /// Pulses sent, all bursts together.
    pub fn pulses(&self) -> usize {
        self.bursts
            .iter()
            .flat_map(|b| &b.steps)
            .map(|s| s.charge_nc.iter().filter(|q| **q > 0.0).count())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> CalibrationRecord {
        let mut r = CalibrationRecord::new("demo", Plant::VerticalArm);
        r.bursts.push(RecordedBurst {
            channel: 1,
            level: 4,
            started_s: 0.0,
            stopped: None,
            steps: vec![
                BurstStep {
                    time_s: 0.0,
                    angle_deg: 10.0,
                    charge_nc: vec![3000.0],
                },
                BurstStep {
                    time_s: 0.05,
                    angle_deg: 10.5,
                    charge_nc: vec![3000.0],
                },
            ],
        });
        r
    }

    #[test]
    fn a_record_reads_back_as_written_and_a_bad_field_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.json");
        let r = record();
        r.save(&path).unwrap();
        assert_eq!(CalibrationRecord::load(&path).unwrap(), r);
        assert_eq!(r.pulses(), 2);

        let mut bad = record();
        bad.bursts[0].steps[1].time_s = 0.0;
        bad.save(&path).unwrap();
        let e = CalibrationRecord::load(&path).unwrap_err().to_string();
        assert!(e.contains("bursts[0].steps[1].time_s"), "{e}");

        let mut bad = record();
        bad.bursts[0].steps[0].charge_nc = vec![1.0, 2.0];
        bad.save(&path).unwrap();
        let e = CalibrationRecord::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("bursts[0].steps[0].charge_nc: 2 values for 1 channels"),
            "{e}"
        );

        std::fs::write(&path, b"{\"format\": 1").unwrap();
        let e = CalibrationRecord::load(&path).unwrap_err().to_string();
        assert!(e.contains("not a calibration record"), "{e}");
    }
}
