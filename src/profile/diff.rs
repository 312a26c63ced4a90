//! What changed between two versions of a profile, field by field: a structural diff of the two
//! profiles as JSON values (the form the history keeps), each change named the way a clinician
//! reads it ("biceps: level 7 current", "limits: max level") and with its exact path.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::Profile;

/// One field that differs between two versions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    /// What a clinician reads: `biceps: level 7 current`, `limits: max level`.
    pub field: String,
    /// Where it is in the profile: `channels[0].levels[6].current_ma`.
    pub path: String,
    /// The value before and after, as the profile holds it (null: absent).
    pub old: Value,
    pub new: Value,
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = unit_of(&self.path);
        write!(
            f,
            "{}: {} -> {}",
            self.field,
            shown(&self.old, unit),
            shown(&self.new, unit)
        )
    }
}

/// Every field of `new` that differs from `old`; empty exactly when the two are equal.
pub fn diff(old: &Profile, new: &Profile) -> Vec<Change> {
    let (a, b) = (as_value(old), as_value(new));
    let mut changes = Vec::new();
    walk(&mut Vec::new(), &a, &b, &a, &b, &mut changes);
    changes
}

/// The profile as the JSON value the history stores.
pub(super) fn as_value(profile: &Profile) -> Value {
    // Plain data with string keys: serialisation cannot fail.
    serde_json::to_value(profile).unwrap_or(Value::Null)
}

#[derive(Debug, Clone)]
enum Segment {
    Key(String),
    Index(usize),
}

fn walk(
    at: &mut Vec<Segment>,
    a: &Value,
    b: &Value,
    old: &Value,
    new: &Value,
    out: &mut Vec<Change>,
) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys = x.keys().chain(y.keys().filter(|k| !x.contains_key(*k)));
            for key in keys {
                at.push(Segment::Key(key.clone()));
                let (va, vb) = (x.get(key), y.get(key));
                walk(at, or_null(va), or_null(vb), old, new, out);
                at.pop();
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            for i in 0..x.len().max(y.len()) {
                at.push(Segment::Index(i));
                match (x.get(i), y.get(i)) {
                    (Some(va), Some(vb)) => walk(at, va, vb, old, new, out),
                    // A channel added or taken away: one change, the whole channel.
                    (va, vb) => out.push(change(at, or_null(va), or_null(vb), old, new)),
                }
                at.pop();
            }
        }
        // A table that appears or goes (PID gains set for the first time): one change per field.
        (Value::Null, Value::Object(y)) if !y.is_empty() => {
            walk(at, &Value::Object(Default::default()), b, old, new, out)
        }
        (Value::Object(x), Value::Null) if !x.is_empty() => {
            walk(at, a, &Value::Object(Default::default()), old, new, out)
        }
        _ if a != b => out.push(change(at, a, b, old, new)),
        _ => {}
    }
}

fn change(at: &[Segment], a: &Value, b: &Value, old: &Value, new: &Value) -> Change {
    Change {
        field: field_name(at, old, new),
        path: path_of(at),
        old: a.clone(),
        new: b.clone(),
    }
}

fn or_null(v: Option<&Value>) -> &Value {
    v.unwrap_or(&Value::Null)
}

fn path_of(at: &[Segment]) -> String {
    let mut path = String::new();
    for segment in at {
        match segment {
            Segment::Key(k) if path.is_empty() => path.push_str(k),
            Segment::Key(k) => {
                path.push('.');
                path.push_str(k);
            }
            Segment::Index(i) => path.push_str(&format!("[{i}]")),
        }
    }
    path
}

/// The clinician's name of the field at `at`: the section, then the field as the Patients page
/// labels it.
fn field_name(at: &[Segment], old: &Value, new: &Value) -> String {
    use Segment::{Index, Key};
    let rest: Vec<String> = match at {
        [Key(c), Index(i), rest @ ..] if c == "channels" => {
            let section = channel_name(*i, old, new);
            return match rest {
                [] => section,
                [Key(l), Index(j), more @ ..] if l == "levels" => {
                    let level = format!("{section}: level {}", j + 1);
                    match more {
                        [] => level,
                        more => format!("{level} {}", words(more)),
                    }
                }
                rest => format!("{section}: {}", words(rest)),
            };
        }
        [Key(s), rest @ ..] if (s == "limits" || s == "controller") && !rest.is_empty() => {
            return format!("{s}: {}", words(rest));
        }
        rest => rest.iter().map(segment_word).collect(),
    };
    rest.join(" ")
}

/// A channel by its muscle group when both versions agree on it, else by its number.
fn channel_name(i: usize, old: &Value, new: &Value) -> String {
    let group = |v: &Value| v.pointer(&format!("/channels/{i}/group")).cloned();
    match (group(old), group(new)) {
        (Some(Value::String(a)), Some(Value::String(b))) if a == b => a,
        _ => format!("channel {}", i + 1),
    }
}

fn words(at: &[Segment]) -> String {
    at.iter().map(segment_word).collect::<Vec<_>>().join(" ")
}

fn segment_word(segment: &Segment) -> String {
    match segment {
        Segment::Index(i) => format!("{}", i + 1),
        Segment::Key(k) => word(k).to_owned(),
    }
}

/// Each key's label on the Patients page (the same words), or the key itself.
fn word(key: &str) -> &str {
    match key {
        "id" => "pseudonymous id",
        "plant" => "arm",
        "frequency_hz" => "stimulation frequency",
        "resolution" => "between levels",
        "stimulator_channel" => "stimulator output",
        "electrodes" => "electrode placement",
        "group" => "muscle group",
        "current_ma" => "current",
        "pulse_width_us" => "pulse width",
        "max_level" => "max level",
        "max_current_ma" => "max current",
        "max_pulse_width_us" => "max pulse width",
        "max_rise_per_step" => "max level rise per step",
        "elbow_min_deg" => "elbow min",
        "elbow_max_deg" => "elbow max",
        "max_continuous_stimulation_s" => "max continuous stimulation",
        "sensor_timeout_ms" => "sensor timeout",
        "max_saturated_s" => "max time at max level",
        "max_cadence_rpm" => "max cadence",
        "max_stall_s" => "max stalled crank",
        "policy" => "policy folder",
        "episodes" => "episodes per session",
        "episode_s" => "episode length",
        "rest_s" => "rest between episodes",
        "fine_tune" => "fine-tuning between episodes",
        "pid" => "PID",
        "lead_s" => "lead",
        other => other,
    }
}

/// The unit a field's name ends in, for showing its values.
fn unit_of(path: &str) -> &'static str {
    let key = path.rsplit('.').next().unwrap_or(path);
    [
        ("_ma", " mA"),
        ("_us", " us"),
        ("_deg", " deg"),
        ("_ms", " ms"),
        ("_hz", " Hz"),
        ("_s", " s"),
    ]
    .into_iter()
    .find_map(|(suffix, unit)| key.ends_with(suffix).then_some(unit))
    .unwrap_or("")
}

/// A value as the history lists it: numbers with their unit, text quoted, absent as `none`.
fn shown(value: &Value, unit: &str) -> String {
    match value {
        Value::Null => "none".into(),
        Value::Number(n) => format!("{n}{unit}"),
        Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests;
