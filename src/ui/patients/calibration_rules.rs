//! Guided calibration's record and rules: the bursts tried on a channel, which level can be
//! marked the maximum tolerated, and applying the marks to the channel's table. No egui.

use crate::profile::{Profile, SafetyLimits};
use crate::safety::deliverable_level;
use crate::session::calibration::{self, Burst};
use crate::units::CONTROL_PERIOD_S;
use crate::units::{Intensity, Level};

/// One calibration burst as the page keeps it.
#[derive(Debug, Clone)]
pub struct Tried {
    pub level: u8,
    /// The table's intensity at `level` when the burst started: what the gate could send.
    pub intensity: Intensity,
    /// The highest level the gate's ramp (`max_rise_per_step`) lets the burst reach in its
    /// second.
    pub reached: u8,
    pub outcome: Result<Burst, String>,
}

impl Tried {
    /// Why the burst stopped, when the gate cut it short.
    fn stopped(&self) -> Option<&crate::safety::StopReason> {
        self.outcome.as_ref().ok()?.stopped.as_ref()
    }
}

/// Guided calibration state of one channel.
#[derive(Debug, Clone, Default)]
pub struct ChannelCalibration {
    pub level: u8,
    pub first: Option<u8>,
    pub max: Option<u8>,
    /// Every burst of this calibration, in order.
    pub tried: Vec<Tried>,
}

impl ChannelCalibration {
    pub(super) fn new() -> Self {
        Self {
            level: 1,
            ..Default::default()
        }
    }

    /// The intensity the patient tolerated at `level` of `table` (the channel's table as it is
    /// now), or why `level` cannot be marked as the maximum tolerated. It can when it is within
    /// `max_level`, a burst of this calibration stimulated it at its present intensity, reached
    /// it and ended by itself, and no burst at that charge or below was stopped (a stop, the
    /// emergency stop or the gate's, means the patient did not tolerate it).
    pub fn tolerated(
        &self,
        level: u8,
        table: &[Intensity],
        max_level: u8,
    ) -> Result<Intensity, String> {
        let intensity = level
            .checked_sub(1)
            .and_then(|i| table.get(usize::from(i)))
            .copied()
            .ok_or_else(|| format!("there is no level {level}"))?;
        if level > max_level {
            return Err(format!(
                "level {level} is above limits.max_level ({max_level})"
            ));
        }
        if let Some((t, why)) = self
            .tried
            .iter()
            .filter(|t| t.intensity.charge_nc() <= intensity.charge_nc())
            .find_map(|t| Some((t, t.stopped()?)))
        {
            return Err(format!("the burst at level {} was stopped: {why}", t.level));
        }
        let mut here = self.tried.iter().filter(|t| t.level == level).peekable();
        if here.peek().is_none() {
            return Err(format!("stimulate level {level} first"));
        }
        let mut current = here.filter(|t| t.intensity == intensity).peekable();
        if current.peek().is_none() {
            return Err(format!(
                "level {level} changed in the table since its burst: stimulate it again"
            ));
        }
        // No burst at this intensity was stopped (above): each either ran or failed to.
        let mut last_error = None;
        for t in current {
            match &t.outcome {
                Ok(_) if t.reached >= level => return Ok(intensity),
                Ok(_) => {
                    return Err(format!(
                        "the burst at level {level} reached level {} only: raise \
                         limits.max_rise_per_step to try it",
                        t.reached
                    ));
                }
                Err(e) => last_error = Some(e),
            }
        }
        Err(format!(
            "the burst at level {level} did not run: {}",
            last_error.map_or("no result", String::as_str)
        ))
    }
}

/// The highest level a burst asking for `level` reaches in its second: the gate raises a
/// channel by at most `max_rise_per_step` levels per step, the same rule it applies in the burst.
pub(super) fn burst_reach(limits: &SafetyLimits, level: u8) -> u8 {
    let steps = (calibration::BURST_S / CONTROL_PERIOD_S).round() as usize;
    let u = Level::new(level).map_or(0.0, Level::fraction);
    (0..steps).fold(0, |sent, _| {
        deliverable_level(u, Level::new(sent).unwrap_or(Level::OFF), limits)
            .0
            .get()
    })
}

pub(super) const MARK_BOTH: &str =
    "mark the first visible contraction and the maximum tolerated first";

/// Re-spaces `channel`'s table between the marked levels, and lowers `limits.max_level` so that
/// nothing becomes stronger than it was allowed to be: the calibrated channel's strongest
/// allowed level no stronger (in charge) than its tolerated burst, every other channel's no
/// stronger than before (`max_level` is the profile's, shared by all channels). Returns the new
/// `max_level`; the profile is unchanged when refused.
pub fn apply_calibration(
    profile: &mut Profile,
    cal: &ChannelCalibration,
    channel: usize,
) -> Result<u8, String> {
    let (Some(first), Some(max)) = (cal.first, cal.max) else {
        return Err(MARK_BOTH.into());
    };
    let max_level = profile.limits.max_level;
    let table = &profile
        .channels
        .get(channel)
        .ok_or_else(|| format!("no channel {}", channel + 1))?
        .levels;
    let tolerated = cal
        .tolerated(max, table, max_level)
        .map_err(|why| format!("not applied: level {max} is not a tolerated maximum: {why}"))?;
    let caps: Vec<u32> = profile
        .channels
        .iter()
        .enumerate()
        .map(|(c, ch)| match c == channel {
            true => tolerated.charge_nc(),
            false => strongest_charge(&ch.levels, max_level),
        })
        .collect();
    let mut candidate = profile.clone();
    calibration::respace(&mut candidate, channel, first, max)?;
    let within_caps = |level: usize| {
        candidate
            .channels
            .iter()
            .zip(&caps)
            .all(|(ch, &cap)| strongest_charge(&ch.levels, level as u8) <= cap)
    };
    let new_max = (1..=usize::from(candidate.limits.max_level))
        .rev()
        .find(|&level| within_caps(level))
        .ok_or("not applied: even level 1 would be stronger than the tolerated maximum")?;
    candidate.limits.max_level = new_max as u8;
    if let Some(problem) = candidate.problem() {
        return Err(format!("not applied: {problem}"));
    }
    *profile = candidate;
    Ok(new_max as u8)
}

/// Charge of the strongest level up to `max_level` of a table, nC.
fn strongest_charge(table: &[Intensity], max_level: u8) -> u32 {
    table
        .iter()
        .take(usize::from(max_level))
        .map(|l| l.charge_nc())
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::StopReason;
    use crate::services::profile_store::template;
    use crate::units::Plant;

    /// A table that can be re-spaced between nearby levels: 20 mA, 100..480 us in 20 us steps
    /// (the demo's 2 mA steps at one pulse width are too coarse for that).
    fn fine_profile(plant: Plant) -> Profile {
        let mut p = template("fine", plant);
        p.limits.max_pulse_width_us = 500;
        for channel in &mut p.channels {
            for (i, level) in channel.levels.iter_mut().enumerate() {
                *level = Intensity {
                    current_ma: 20,
                    pulse_width_us: 100 + 20 * i as u16,
                };
            }
        }
        assert_eq!(p.problem(), None);
        p
    }

    fn burst_of(p: &Profile, level: u8, outcome: Result<Option<StopReason>, &str>) -> Tried {
        Tried {
            level,
            intensity: p.channels[0].levels[usize::from(level) - 1],
            reached: burst_reach(&p.limits, level),
            outcome: outcome
                .map(|stopped| Burst {
                    channel: 0,
                    level,
                    start_deg: 0.0,
                    peak_deg: 10.0,
                    stopped,
                    joint: crate::units::Tracking::ElbowAngle,
                    at: std::time::Instant::now(),
                    trace: Vec::new(),
                })
                .map_err(str::to_owned),
        }
    }

    fn tolerated(p: &Profile, cal: &ChannelCalibration, level: u8) -> Result<Intensity, String> {
        cal.tolerated(level, &p.channels[0].levels, p.limits.max_level)
    }

    #[test]
    fn only_a_level_whose_burst_ran_to_its_end_can_be_the_maximum_tolerated() {
        let p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err("stimulate level 6 first".into())
        );
        cal.tried
            .push(burst_of(&p, 6, Err("sensor: no sample in 2 s")));
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err("the burst at level 6 did not run: sensor: no sample in 2 s".into())
        );
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        assert_eq!(tolerated(&p, &cal, 6), Ok(p.channels[0].levels[5]));
        assert_eq!(
            tolerated(&p, &cal, 7),
            Err("stimulate level 7 first".into()),
            "a weaker level's burst says nothing of a stronger one"
        );
        // The table changed since the burst: what was tolerated is not this level any more.
        let mut edited = p.clone();
        edited.channels[0].levels[5].pulse_width_us += 1;
        assert_eq!(
            tolerated(&edited, &cal, 6),
            Err("level 6 changed in the table since its burst: stimulate it again".into())
        );
        let mut lowered = p.clone();
        lowered.limits.max_level = 5;
        assert_eq!(
            tolerated(&lowered, &cal, 6),
            Err("level 6 is above limits.max_level (5)".into())
        );
    }

    #[test]
    fn a_stopped_burst_refuses_its_level_and_every_stronger_one() {
        let p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        for level in [4, 5, 7] {
            cal.tried.push(burst_of(&p, level, Ok(None)));
        }
        cal.tried
            .push(burst_of(&p, 6, Ok(Some(StopReason::EmergencyStop))));
        let stopped = Err("the burst at level 6 was stopped: emergency stop".to_owned());
        assert_eq!(tolerated(&p, &cal, 6), stopped);
        assert_eq!(
            tolerated(&p, &cal, 7),
            stopped,
            "stronger than a stopped one"
        );
        assert!(tolerated(&p, &cal, 5).is_ok(), "weaker: still tolerated");
        // A clean retry does not undo the stop; starting the calibration over does.
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        assert_eq!(tolerated(&p, &cal, 6), stopped);
        let angle = StopReason::AngleOutOfRange { angle_deg: 125.0 };
        let mut cal = ChannelCalibration::new();
        cal.tried.push(burst_of(&p, 6, Ok(Some(angle))));
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err(
                "the burst at level 6 was stopped: elbow at 125.0 deg, outside the profile's range"
                    .into()
            ),
            "any gate stop, not only the emergency stop"
        );
    }

    #[test]
    fn a_level_the_ramp_did_not_reach_in_the_burst_is_not_tolerated() {
        let mut p = fine_profile(Plant::VerticalArm);
        p.limits.max_rise_per_step = 1;
        p.limits.max_level = 20;
        assert_eq!(
            (burst_reach(&p.limits, 10), burst_reach(&p.limits, 15)),
            (10, 10)
        );
        let mut cal = ChannelCalibration::new();
        cal.tried.push(burst_of(&p, 10, Ok(None)));
        cal.tried.push(burst_of(&p, 15, Ok(None)));
        assert!(tolerated(&p, &cal, 10).is_ok());
        assert_eq!(
            tolerated(&p, &cal, 15),
            Err(
                "the burst at level 15 reached level 10 only: raise limits.max_rise_per_step \
                 to try it"
                    .into()
            )
        );
    }

    #[test]
    fn applying_allows_nothing_stronger_than_the_tolerated_burst() {
        let mut p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        cal.first = Some(1);
        cal.max = Some(6);
        let before = p.clone();
        assert!(
            apply_calibration(&mut p, &cal, 0)
                .unwrap_err()
                .contains("stimulate level 6 first")
        );
        assert_eq!(p, before, "refused: unchanged");
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        let tolerated = p.channels[0].levels[5];
        let max_level = apply_calibration(&mut p, &cal, 0).unwrap();
        // Re-spaced: the old level 6 is the new level 20, so all 20 levels are allowed, none
        // stronger than what the patient tolerated.
        assert_eq!(max_level, 20);
        assert_eq!(p.limits.max_level, max_level);
        assert_eq!(p.channels[0].levels[19], tolerated);
        assert_eq!(p.channels[0].levels[0], before.channels[0].levels[0]);
        assert_eq!(
            strongest_charge(&p.channels[0].levels, max_level),
            tolerated.charge_nc()
        );
        assert_eq!(p.problem(), None);
        // The old burst named the old table's level 6: applying again is refused.
        assert!(apply_calibration(&mut p, &cal, 0).is_err());
    }

    #[test]
    fn a_re_spacing_that_would_step_more_than_1_5x_is_refused() {
        // Each level up to 10 about 1.5x the one below (4..126 mA at 200 us), then wider
        // pulses: valid, but spread evenly from level 1 to 10, level 2 would be 2.5x level 1.
        let mut p = template("wide", Plant::VerticalArm);
        (p.limits.max_current_ma, p.limits.max_level) = (126, 20);
        let currents = [4, 6, 8, 12, 18, 26, 38, 56, 84, 126];
        for (i, level) in p.channels[0].levels.iter_mut().enumerate() {
            *level = match currents.get(i) {
                Some(&current_ma) => Intensity {
                    current_ma,
                    pulse_width_us: 200,
                },
                None => Intensity {
                    current_ma: 126,
                    pulse_width_us: 200 + 10 * (i as u16 - 9),
                },
            };
        }
        assert_eq!(p.problem(), None);
        let mut cal = ChannelCalibration::new();
        (cal.first, cal.max) = (Some(1), Some(10));
        cal.tried.push(burst_of(&p, 10, Ok(None)));
        let before = p.clone();
        let why = apply_calibration(&mut p, &cal, 0).unwrap_err();
        assert!(
            why.contains("(level 2): must be at most 1.5x the charge of level 1"),
            "{why}"
        );
        assert_eq!(p, before, "refused: unchanged");
    }

    #[test]
    fn applying_to_one_channel_unlocks_nothing_on_the_others() {
        let mut p = fine_profile(Plant::HorizontalArm);
        assert_eq!(p.channels.len(), 2);
        let old_max = p.limits.max_level;
        let mut cal = ChannelCalibration::new();
        (cal.first, cal.max) = (Some(1), Some(6));
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        let (tolerated, triceps) = (p.channels[0].levels[5], p.channels[1].clone());
        let max_level = apply_calibration(&mut p, &cal, 0).unwrap();
        assert!(max_level <= old_max, "{max_level} > {old_max}");
        assert_eq!(p.channels[1], triceps);
        assert!(strongest_charge(&p.channels[0].levels, max_level) <= tolerated.charge_nc());
    }
}
