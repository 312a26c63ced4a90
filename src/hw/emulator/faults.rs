//! Fault injection: what goes wrong, when, and for how long.
//!
//! A fault is written `KIND@AT[:DURATION]` (seconds from the emulator's start; without a
//! duration it lasts until the end), e.g. `nak@5`, `sensor-silent@10:2`, `slow-answer=80@3`.

use std::fmt;
use std::str::FromStr;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The stimulator refuses every command (error ack) and applies none.
    Nak,
    /// The stimulator is deaf: commands are neither applied nor answered, and it keeps
    /// stimulating with the settings it had (the device has no watchdog).
    NoAnswer,
    /// Every ack is sent this many ms after its command (the command applies at once).
    SlowAnswer { delay_ms: u32 },
    /// Pulses arrive and are acknowledged but recruit nothing (an electrode came off).
    ElectrodeOff,
    /// The sensor sends nothing.
    SensorSilent,
    /// The sensor sends random bytes and packets with bad checksums instead of samples.
    SensorGarbage,
    /// The sensor keeps sending valid packets (fresh sequence numbers and device times) whose
    /// angle and velocity are bit-identical to the last ones before the fault: a hung fusion.
    SensorFrozen,
    /// Packets without the CALIBRATED flag (the board was reset or `c` was sent).
    SensorUncalibrated,
    /// Packets with the SENSOR_FAULT flag, angle and velocity 0 (the IMU cannot be read).
    SensorFault,
}

impl FaultKind {
    /// The kinds without a value, by name (`slow-answer=MS` is parsed apart).
    const NAMED: [(&'static str, FaultKind); 8] = [
        ("nak", FaultKind::Nak),
        ("no-answer", FaultKind::NoAnswer),
        ("electrode-off", FaultKind::ElectrodeOff),
        ("sensor-silent", FaultKind::SensorSilent),
        ("sensor-garbage", FaultKind::SensorGarbage),
        ("sensor-frozen", FaultKind::SensorFrozen),
        ("sensor-uncalibrated", FaultKind::SensorUncalibrated),
        ("sensor-fault", FaultKind::SensorFault),
    ];
}

/// One fault in the schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    /// Start, s after the emulator started.
    pub at_s: f64,
    /// How long it lasts, s; None = until the end.
    pub duration_s: Option<f64>,
}

impl Fault {
    /// Whether the fault is in force at `t_s` (start inclusive, end exclusive).
    pub fn active_at(&self, t_s: f64) -> bool {
        t_s >= self.at_s && self.duration_s.is_none_or(|d| t_s < self.at_s + d)
    }
}

/// The first fault of the schedule in force at `t_s` that `pick` selects.
pub fn active<T>(faults: &[Fault], t_s: f64, pick: impl Fn(FaultKind) -> Option<T>) -> Option<T> {
    faults
        .iter()
        .filter(|f| f.active_at(t_s))
        .find_map(|f| pick(f.kind))
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "fault `{spec}`: {problem} (expected KIND@AT[:DURATION], KIND one of nak, no-answer, slow-answer=MS, electrode-off, sensor-silent, sensor-garbage, sensor-frozen, sensor-uncalibrated, sensor-fault; e.g. nak@5, sensor-silent@10:2, slow-answer=80@3)"
)]
pub struct FaultParseError {
    spec: String,
    problem: String,
}

fn seconds(what: &str, text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{what} `{text}` is not a number of seconds >= 0")),
    }
}

fn parse_kind(text: &str) -> Result<FaultKind, String> {
    let (name, value) = match text.split_once('=') {
        Some((n, v)) => (n, Some(v)),
        None => (text, None),
    };
    if name == "slow-answer" {
        let value = value.ok_or("slow-answer needs a delay: slow-answer=MS")?;
        let delay_ms = value
            .parse::<u32>()
            .ok()
            .filter(|ms| (1..=10_000).contains(ms))
            .ok_or(format!("slow-answer delay `{value}` is not 1..10000 ms"))?;
        return Ok(FaultKind::SlowAnswer { delay_ms });
    }
    let kind = FaultKind::NAMED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|&(_, k)| k)
        .ok_or(format!("unknown kind `{name}`"))?;
    match value {
        Some(_) => Err(format!("`{name}` takes no value")),
        None => Ok(kind),
    }
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let parse = || -> Result<Fault, String> {
            let (kind, when) = spec.split_once('@').ok_or("missing `@AT`")?;
            let kind = parse_kind(kind.trim())?;
            let (at, duration) = match when.split_once(':') {
                Some((a, d)) => (a, Some(d)),
                None => (when, None),
            };
            let at_s = seconds("start", at.trim())?;
            let duration_s = duration
                .map(|d| seconds("duration", d.trim()))
                .transpose()?;
            if duration_s == Some(0.0) {
                return Err("duration 0 would never be in force".into());
            }
            Ok(Fault {
                kind,
                at_s,
                duration_s,
            })
        };
        parse().map_err(|problem| FaultParseError {
            spec: spec.to_owned(),
            problem,
        })
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Nak => write!(f, "nak"),
            Self::NoAnswer => write!(f, "no-answer"),
            Self::SlowAnswer { delay_ms } => write!(f, "slow-answer={delay_ms}"),
            Self::ElectrodeOff => write!(f, "electrode-off"),
            Self::SensorSilent => write!(f, "sensor-silent"),
            Self::SensorGarbage => write!(f, "sensor-garbage"),
            Self::SensorFrozen => write!(f, "sensor-frozen"),
            Self::SensorUncalibrated => write!(f, "sensor-uncalibrated"),
            Self::SensorFault => write!(f, "sensor-fault"),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.kind, self.at_s)?;
        match self.duration_s {
            Some(d) => write!(f, ":{d}"),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(s: &str) -> Fault {
        s.parse().unwrap()
    }

    fn problem(s: &str) -> String {
        s.parse::<Fault>().unwrap_err().to_string()
    }

    #[test]
    fn parses_every_kind_with_and_without_duration() {
        assert_eq!(
            fault("nak@5"),
            Fault {
                kind: FaultKind::Nak,
                at_s: 5.0,
                duration_s: None
            }
        );
        let f = fault("sensor-silent@10:2");
        assert_eq!(
            (f.kind, f.at_s, f.duration_s),
            (FaultKind::SensorSilent, 10.0, Some(2.0))
        );
        assert_eq!(
            fault("slow-answer=80@3").kind,
            FaultKind::SlowAnswer { delay_ms: 80 }
        );
        assert_eq!(fault("no-answer@0.5:0.25").duration_s, Some(0.25));
        assert_eq!(fault("electrode-off@1").kind, FaultKind::ElectrodeOff);
        assert_eq!(fault("sensor-garbage@1").kind, FaultKind::SensorGarbage);
        assert_eq!(fault("sensor-frozen@2:1").kind, FaultKind::SensorFrozen);
        assert_eq!(
            fault("sensor-uncalibrated@0").kind,
            FaultKind::SensorUncalibrated
        );
        assert_eq!(fault("sensor-fault@3.5").kind, FaultKind::SensorFault);
        for s in [
            "slow-answer=80@3",
            "sensor-silent@10:2",
            "nak@5",
            "sensor-frozen@2:1",
            "sensor-uncalibrated@0",
            "sensor-fault@3.5",
        ] {
            assert_eq!(fault(s).to_string(), s, "display round-trips");
        }
        for (name, kind) in FaultKind::NAMED {
            assert_eq!(
                kind.to_string(),
                name,
                "every named kind displays by its name"
            );
            assert!(problem("zap@1").contains(name), "the error lists {name}");
        }
    }

    #[test]
    fn errors_say_what_is_wrong() {
        assert!(problem("nak").contains("missing `@AT`"));
        assert!(problem("zap@1").contains("unknown kind `zap`"));
        assert!(problem("slow-answer@1").contains("needs a delay"));
        assert!(problem("slow-answer=0@1").contains("not 1..10000 ms"));
        assert!(problem("nak=3@1").contains("takes no value"));
        assert!(problem("nak@-1").contains("start `-1`"));
        assert!(problem("nak@1:x").contains("duration `x`"));
        assert!(problem("nak@1:0").contains("never"));
        assert!(problem("nak@1:0").starts_with("fault `nak@1:0`"));
    }

    #[test]
    fn window_is_start_inclusive_end_exclusive() {
        let f = fault("nak@1:2");
        assert!(!f.active_at(0.999));
        assert!(f.active_at(1.0) && f.active_at(2.999));
        assert!(!f.active_at(3.0));
        assert!(fault("nak@1").active_at(1e9), "no duration: until the end");
        let schedule = [fault("electrode-off@0:1"), fault("slow-answer=5@0.5:1")];
        let slow = |k| match k {
            FaultKind::SlowAnswer { delay_ms } => Some(delay_ms),
            _ => None,
        };
        assert_eq!(active(&schedule, 0.2, slow), None);
        assert_eq!(active(&schedule, 0.7, slow), Some(5));
    }
}
