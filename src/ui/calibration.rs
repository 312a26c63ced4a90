//! Guided calibration of a channel's intensity table: single levels are tried one at a time (a
//! one-second burst), the clinician marks the first level with a visible contraction and the
//! highest level the patient tolerates, and the table is re-spaced between the two. The bursts go
//! to the simulated patient here; the hardware path needs the stimulator driver. No egui.

use crate::limb::Limb;
use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use crate::profile::{Intensity, LEVELS, Profile};

/// Length of one test burst, s.
pub const BURST_S: f64 = 1.0;

/// The elbow's rise during a one-second burst of `intensity` on `channel` of the typical
/// simulated patient, deg.
pub fn simulated_burst(profile: &Profile, channel: usize, intensity: Intensity) -> f64 {
    let plant = profile.plant;
    let mut patient =
        SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), false);
    let start = patient.observe().angle_rad;
    let mut stimulation = vec![0.0; patient.channels().len()];
    if let Some(s) = stimulation.get_mut(channel) {
        *s = patient.stimulation_for_charge(channel, f64::from(intensity.charge_nc()));
    }
    let end = patient
        .advance(&stimulation, BURST_S)
        .map_or(start, |o| o.angle_rad);
    (end - start).to_degrees()
}

/// Re-spaces `channel`'s table: new level 1 is the old level `first` (first visible contraction),
/// new level 20 the old level `max` (highest tolerated), the levels between interpolated in
/// current (even mA) and pulse width. Levels are 1-based. Refused (table unchanged) when the
/// result would not be a valid, strictly increasing table.
pub fn respace(profile: &mut Profile, channel: usize, first: u8, max: u8) -> Result<(), String> {
    if first == 0 || max as usize > LEVELS || first >= max {
        return Err(format!(
            "the first contraction (level {first}) must be below the maximum tolerated (level {max})"
        ));
    }
    let table = &profile
        .channels
        .get(channel)
        .ok_or_else(|| format!("no channel {}", channel + 1))?
        .levels;
    let (lo, hi) = (table[usize::from(first) - 1], table[usize::from(max) - 1]);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let levels: Vec<Intensity> = (0..LEVELS)
        .map(|i| {
            let t = i as f64 / (LEVELS - 1) as f64;
            let current = lerp(f64::from(lo.current_ma), f64::from(hi.current_ma), t);
            Intensity {
                current_ma: ((current / 2.0).round() * 2.0) as u8,
                pulse_width_us: lerp(
                    f64::from(lo.pulse_width_us),
                    f64::from(hi.pulse_width_us),
                    t,
                )
                .round() as u16,
            }
        })
        .collect();
    let mut candidate = profile.clone();
    candidate.channels[channel].levels = levels;
    candidate.limits.max_level = LEVELS as u8;
    if let Some(problem) = candidate.problem() {
        return Err(format!(
            "levels {first} and {max} are too close to spread over 20 levels ({problem})"
        ));
    }
    *profile = candidate;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> Profile {
        Profile::load(std::path::Path::new("profiles/demo.toml")).unwrap()
    }

    #[test]
    fn stronger_bursts_lift_the_forearm_more() {
        let p = demo();
        let weak = simulated_burst(&p, 0, p.channels[0].levels[0]);
        let strong = simulated_burst(&p, 0, p.channels[0].levels[17]);
        assert!(weak.is_finite() && strong.is_finite());
        assert!(
            strong > weak + 1.0,
            "level 18: {strong} deg, level 1: {weak} deg"
        );
    }

    #[test]
    fn respacing_keeps_the_marked_ends_and_a_valid_table() {
        let mut p = demo();
        // Make room at both ends of the demo table (12..50 mA at 200 us), then mark its ends.
        let (lo, hi) = (p.channels[0].levels[0], p.channels[0].levels[19]);
        respace(&mut p, 0, 1, 20).unwrap();
        assert_eq!(
            p.channels[0].levels,
            demo().channels[0].levels,
            "the same ends: the same table"
        );
        p.channels[0].levels[19].pulse_width_us = 300;
        p.limits.max_pulse_width_us = 300;
        let hi = crate::profile::Intensity {
            pulse_width_us: 300,
            ..hi
        };
        respace(&mut p, 0, 1, 20).unwrap();
        let t = &p.channels[0].levels;
        assert_eq!((t[0], t[19]), (lo, hi));
        assert_eq!(
            p.limits.max_level, 20,
            "the top of the table is now the tolerated maximum"
        );
        assert_eq!(p.problem(), None);
        let before = p.clone();
        assert!(respace(&mut p, 0, 6, 6).is_err());
        assert!(
            respace(&mut p, 0, 9, 10).is_err(),
            "too close to spread over 20 levels"
        );
        assert_eq!(p, before, "a refused re-spacing changes nothing");
    }
}
