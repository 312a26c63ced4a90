//! CSV export of a recording's steps.

use std::io::Write;
use std::path::Path;

use super::{Recording, ReviewError};

impl Recording {
    /// Writes one row per step. Columns: `time_s, episode, angle_deg, velocity_deg_s,
    /// target_deg, error_deg` (angle - target of the same step), then per channel `<group>`:
    /// `action_<group>` (controller output 0..1), `level_<group>` (0 = off), `current_ma_<group>`
    /// and `pulse_width_us_<group>` (empty when off), then `estimated_fatigue_<group>` and
    /// `true_fatigue_<group>` where the recording has them (empty in steps without), then
    /// `latency_us, jitter_us`. The hidden state is left out (it is in the MCAP file).
    pub fn write_csv(&self, path: &Path) -> Result<(), ReviewError> {
        let io = |source| ReviewError::Io {
            path: path.to_owned(),
            source,
        };
        let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        let groups: Vec<&str> = self.info.channels.iter().map(|g| g.name()).collect();
        let estimated = self.steps().any(|s| s.estimated_fatigue.is_some());
        let true_fatigue = self.steps().any(|s| s.true_fatigue.is_some());
        let mut header: Vec<String> = [
            "time_s",
            "episode",
            "angle_deg",
            "velocity_deg_s",
            "target_deg",
            "error_deg",
        ]
        .map(String::from)
        .into();
        for prefix in ["action", "level", "current_ma", "pulse_width_us"] {
            header.extend(groups.iter().map(|g| format!("{prefix}_{g}")));
        }
        if estimated {
            header.extend(groups.iter().map(|g| format!("estimated_fatigue_{g}")));
        }
        if true_fatigue {
            header.extend(groups.iter().map(|g| format!("true_fatigue_{g}")));
        }
        header.extend(["latency_us".into(), "jitter_us".into()]);
        writeln!(out, "{}", header.join(",")).map_err(io)?;
        let n = groups.len();
        let cell = |v: Option<String>| v.unwrap_or_default();
        for s in self.steps() {
            let mut row = vec![
                s.time_s.to_string(),
                s.episode.to_string(),
                s.angle_deg.to_string(),
                s.velocity_deg_s.to_string(),
                s.target_deg.to_string(),
                (s.angle_deg - s.target_deg).to_string(),
            ];
            row.extend((0..n).map(|c| cell(s.action.get(c).map(f64::to_string))));
            row.extend((0..n).map(|c| cell(s.levels.get(c).map(u8::to_string))));
            let pulse = |c: usize, field: fn(crate::profile::Intensity) -> String| {
                cell(s.intensities.get(c).copied().flatten().map(field))
            };
            row.extend((0..n).map(|c| pulse(c, |i| i.current_ma.to_string())));
            row.extend((0..n).map(|c| pulse(c, |i| i.pulse_width_us.to_string())));
            for (present, values) in [
                (estimated, &s.estimated_fatigue),
                (true_fatigue, &s.true_fatigue),
            ] {
                if present {
                    row.extend(
                        (0..n).map(|c| {
                            cell(values.as_ref().and_then(|v| v.get(c)).map(f64::to_string))
                        }),
                    );
                }
            }
            row.extend([s.latency_us.to_string(), s.jitter_us.to_string()]);
            writeln!(out, "{}", row.join(",")).map_err(io)?;
        }
        out.flush().map_err(io)
    }
}
