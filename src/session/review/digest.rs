//! What `stimloop review` prints of a recording (as text and as JSON) and the PDF report shows:
//! one set of facts, so the two never disagree.

use serde::Serialize;

use super::{EpisodeReview, Recording, RecoveredFrom};
use crate::model::patient::PatientParams;
use crate::safety::{LimitCounts, SafetyEvent};
use crate::session::events::{FinalStop, SessionEvent, UNCONFIRMED_STOP_ADVICE};
use crate::session::format::utc;
use crate::session::notes::{NotesError, SessionNotes};
use crate::session::policy_version::PolicyVersion;
use crate::units::{MuscleGroup, Tracking};

/// A recording's facts, with the notes beside it.
#[derive(Debug, Serialize)]
pub struct Digest<'a> {
    pub file: String,
    pub patient_id: &'a str,
    pub patient_name: &'a str,
    /// The profile's version in its history; null when not recorded.
    pub profile_version: Option<u32>,
    pub plant: &'a str,
    pub channels: Vec<&'static str>,
    pub controller: &'a str,
    pub policy: Option<String>,
    pub simulated: bool,
    pub task: &'a str,
    pub software_version: &'a str,
    pub started_utc: String,
    pub duration_s: f64,
    /// "completed", "stopped by user", "safety: ...", "fault: ...", or "not recorded".
    pub end: String,
    /// "confirmed", "NOT CONFIRMED: ..." (the stimulator never acknowledged the final Stop), or
    /// "not recorded".
    pub final_stop: String,
    /// Limits applied as designed over the session (channel-steps).
    pub limits: LimitCounts,
    pub events: usize,
    pub steps: usize,
    pub episodes: Vec<EpisodeReview>,
    /// The fine-tuning rounds, each with the twin it judged on.
    pub learner: Vec<LearnerLine>,
    pub safety_events: Vec<SafetyLine>,
    pub attachments: Vec<String>,
    pub recovered: Option<&'a RecoveredFrom>,
    pub problems: &'a [String],
    /// The clinician's notes (the file beside the recording), if any.
    pub notes: Option<&'a SessionNotes>,
    /// Why the notes file does not read (it is left as it is).
    pub notes_problem: Option<String>,
    /// What the errors are of: the elbow angle (deg) or the cadence (rpm).
    #[serde(skip)]
    pub tracking: Tracking,
    #[serde(skip)]
    pub groups: Vec<MuscleGroup>,
}

/// One fine-tuning round between episodes.
#[derive(Debug, Serialize)]
pub struct LearnerLine {
    pub time_s: f64,
    /// 0-based, as the episodes' `learnt_after_episode`.
    pub after_episode: usize,
    /// The learner's status line, as the session showed it.
    pub status: String,
    /// The patient's twin the round fitted and judged on (a patient file's fields; null when
    /// none was fitted, or the recording is older than twins in rounds).
    pub twin: Option<PatientParams>,
}

impl LearnerLine {
    /// The twin in a line: per channel its recruitment curve, reach, strength and rates.
    pub fn twin_text(&self, channels: &[MuscleGroup]) -> Option<String> {
        let twin = self.twin.as_ref()?;
        let groups: Vec<String> = channels
            .iter()
            .filter_map(|&g| {
                let c = twin.group(g)?;
                let r = &c.recruitment;
                Some(format!(
                    "{} threshold {:.2} uC, midpoint {:.2} uC, spread {:.2} uC, reach {:.2}, \
                     strength {:.2}, fatigue {:.4}/s, recovery {:.5}/s, initial fatigue {:.2}",
                    g.name(),
                    r.threshold_nc / 1000.0,
                    r.half_nc / 1000.0,
                    r.spread_nc / 1000.0,
                    r.saturation,
                    c.strength,
                    c.fatigue_rate,
                    c.recovery_rate,
                    c.initial_fatigue
                ))
            })
            .collect();
        Some(groups.join("; "))
    }
}

#[derive(Debug, Serialize)]
pub struct SafetyLine {
    pub time_s: f64,
    pub kind: &'static str,
    pub reason: String,
}

impl<'a> Digest<'a> {
    /// What the errors are of, in a word: the angle, or the cadence.
    pub fn tracked(&self) -> &'static str {
        match self.tracking {
            Tracking::ElbowAngle => "angle",
            Tracking::Cadence => "cadence",
        }
    }

    /// Which version of the policy ran each episode, in one line (None without a policy):
    /// `episode 1: as loaded; episodes 2-3: fine-tuned #1 (after episode 1)`.
    pub fn policy_line(&self) -> Option<String> {
        let mut runs: Vec<(usize, usize, PolicyVersion)> = Vec::new();
        for e in &self.episodes {
            let Some(version) = e.policy else { continue };
            match runs.last_mut() {
                Some((_, last, v)) if *v == version => *last = e.episode,
                _ => runs.push((e.episode, e.episode, version)),
            }
        }
        let parts: Vec<String> = runs
            .iter()
            .map(|(first, last, v)| match first == last {
                true => format!("episode {}: {v}", first + 1),
                false => format!("episodes {}-{}: {v}", first + 1, last + 1),
            })
            .collect();
        (!parts.is_empty()).then(|| parts.join("; "))
    }

    /// The digest as `stimloop review --json` prints it: on the bike the episodes' metrics
    /// keys end in `_rpm` ([`Metrics::to_json`](crate::task::metrics::Metrics::to_json)), as
    /// `stimloop eval --json` writes them.
    pub fn to_json(&self) -> serde_json::Value {
        let mut json = serde_json::to_value(self).expect("a digest serializes");
        let episodes = json.get_mut("episodes").and_then(|e| e.as_array_mut());
        for (e, review) in episodes.into_iter().flatten().zip(&self.episodes) {
            e["metrics"] = review.metrics.to_json(self.tracking);
            if let Some(recorded) = &review.recorded {
                e["recorded"] = recorded.to_json(self.tracking);
            }
        }
        json
    }

    pub fn of(r: &'a Recording, notes: &'a Result<Option<SessionNotes>, NotesError>) -> Self {
        let info = &r.info;
        Digest {
            file: r.path.display().to_string(),
            patient_id: &info.profile.id,
            patient_name: &info.profile.name,
            profile_version: info.profile_version,
            plant: info.plant.name(),
            tracking: info.plant.tracking(),
            channels: info.channels.iter().map(|g| g.name()).collect(),
            groups: info.channels.clone(),
            controller: info.controller.name(),
            policy: info.policy.as_ref().map(|p| p.display().to_string()),
            simulated: info.simulated,
            task: &info.task,
            software_version: &r.software_version,
            started_utc: utc(info.started_unix_ns),
            duration_s: r.duration_s(),
            end: match r.end() {
                None => "not recorded".into(),
                Some((_, reason)) => reason.to_string(),
            },
            final_stop: match r.final_stop() {
                None => "not recorded".into(),
                Some(FinalStop::Confirmed) => "confirmed".into(),
                Some(FinalStop::Unconfirmed(why)) => format!("NOT CONFIRMED: {why}"),
            },
            limits: r.limits(),
            events: r.events.len(),
            steps: r.steps().count(),
            episodes: r.episodes(),
            learner: r
                .events
                .iter()
                .filter_map(|e| match e {
                    SessionEvent::Learner { time_s, update } => Some(LearnerLine {
                        time_s: *time_s,
                        after_episode: update.after_episode,
                        status: update.describe(),
                        twin: update.twin,
                    }),
                    _ => None,
                })
                .collect(),
            safety_events: r
                .safety_events()
                .into_iter()
                .map(|(time_s, e)| SafetyLine {
                    time_s,
                    kind: match e {
                        SafetyEvent::Limited { .. } => "limited",
                        SafetyEvent::Stopped(_) => "stopped",
                    },
                    reason: e.to_string(),
                })
                .collect(),
            attachments: r
                .attachments
                .iter()
                .map(|a| format!("{} ({} bytes)", a.name, a.data.len()))
                .collect(),
            recovered: r.recovered.as_ref(),
            problems: &r.problems,
            notes: notes.as_ref().ok().and_then(Option::as_ref),
            notes_problem: notes.as_ref().err().map(ToString::to_string),
        }
    }

    pub fn text(&self) -> String {
        use std::fmt::Write;
        let mut t = String::new();
        let _ = writeln!(t, "{}", self.file);
        if let Some(rec) = self.recovered {
            let _ = writeln!(
                t,
                "  recovered from {} ({} messages)",
                rec.source, rec.messages
            );
        }
        let name = if self.patient_name.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.patient_name)
        };
        let _ = writeln!(
            t,
            "patient    {}{name}, {}, channels {}",
            self.patient_id,
            self.plant,
            self.channels.join(", ")
        );
        let _ = writeln!(
            t,
            "profile    {}",
            self.profile_version.map_or_else(
                || "version not recorded (no history, or a recording from before)".into(),
                |v| format!("version {v}")
            )
        );
        let _ = writeln!(
            t,
            "controller {}{}, task {}, {}",
            self.controller,
            self.policy
                .as_ref()
                .map_or_else(String::new, |p| format!(" ({p})")),
            self.task,
            if self.simulated {
                "simulated patient"
            } else {
                "stimulator"
            }
        );
        let _ = writeln!(
            t,
            "started    {} (StimLoop {})",
            self.started_utc, self.software_version
        );
        let _ = writeln!(
            t,
            "duration   {:.1} s, {} steps, ended: {}",
            self.duration_s, self.steps, self.end
        );
        let _ = writeln!(t, "episodes   {}", self.episodes.len());
        if !self.episodes.is_empty() {
            let _ = writeln!(
                t,
                "  {:>3} {:>6} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9}",
                "#", "steps", "RMSE", "1st half", "2nd half", "overshoots", "mean", "max"
            );
            for e in &self.episodes {
                let m = &e.metrics;
                let _ = writeln!(
                    t,
                    "  {:>3} {:>6} {:>9.2} {:>9.2} {:>9.2} {:>10} {:>9.2} {:>9.2}{}",
                    e.episode + 1,
                    e.steps,
                    m.rmse_deg,
                    m.rmse_first_half_deg,
                    m.rmse_second_half_deg,
                    m.overshoot_count,
                    m.overshoot_mean_deg,
                    m.overshoot_max_deg,
                    if e.ended_s.is_none() {
                        "  (not finished)"
                    } else {
                        ""
                    }
                );
            }
            let _ = writeln!(
                t,
                "  ({}; errors of the {} reached at each period's end)",
                self.tracking.unit(),
                self.tracked()
            );
            if let Some(line) = self.policy_line() {
                let _ = writeln!(t, "policy     {line}");
            }
        }
        for l in &self.learner {
            let _ = writeln!(t, "learner    {}", l.status);
            if let Some(twin) = l.twin_text(&self.groups) {
                let _ = writeln!(t, "  twin     {twin}");
            }
        }
        let _ = writeln!(t, "final stop {}", self.final_stop);
        if self.final_stop.starts_with("NOT") {
            let _ = writeln!(t, "  {UNCONFIRMED_STOP_ADVICE}");
        }
        let _ = writeln!(t, "limits     applied as designed: {}", self.limits);
        let _ = writeln!(t, "safety     {} events", self.safety_events.len());
        for s in &self.safety_events {
            let _ = writeln!(t, "  {:>8.1} s  {:<8} {}", s.time_s, s.kind, s.reason);
        }
        if !self.attachments.is_empty() {
            let _ = writeln!(t, "attached   {}", self.attachments.join(", "));
        }
        if !self.problems.is_empty() {
            let _ = writeln!(t, "problems   {} messages not read:", self.problems.len());
            for p in self.problems.iter().take(10) {
                let _ = writeln!(t, "  {p}");
            }
        }
        self.notes_text(&mut t);
        t
    }

    fn notes_text(&self, t: &mut String) {
        use std::fmt::Write;
        if let Some(why) = &self.notes_problem {
            let _ = writeln!(t, "notes      NOT READ: {why}");
            return;
        }
        let lines = self.notes.map(SessionNotes::lines).unwrap_or_default();
        if lines.is_empty() {
            let _ = writeln!(t, "notes      none");
            return;
        }
        let _ = writeln!(t, "notes");
        for (label, value) in lines {
            // Several lines of a comment stay under one another.
            let value = value.replace('\n', &format!("\n  {:12} ", ""));
            let _ = writeln!(t, "  {label:<12} {value}");
        }
    }
}
