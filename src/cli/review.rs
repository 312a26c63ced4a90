//! `stimloop review`: a recorded session's summary with its notes, its steps as CSV (the notes
//! beside it), an anonymised copy for research, or the recovery of a file cut off by a crash.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use stimloop::safety::{LimitCounts, SafetyEvent};
use stimloop::session::events::{FinalStop, UNCONFIRMED_STOP_ADVICE};
use stimloop::session::format::utc;
use stimloop::session::notes::{NotesError, SessionNotes};
use stimloop::session::review::{self, EpisodeReview, Recording};

#[derive(clap::Args, Debug)]
pub struct ReviewArgs {
    /// The recording (MCAP).
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write one row per control step as CSV.
    #[arg(long, value_name = "OUT.csv", conflicts_with = "recover")]
    pub csv: Option<PathBuf>,
    /// Recover a file cut off by a crash: write a complete copy with every whole message.
    #[arg(long)]
    pub recover: bool,
    /// With --recover: where to write (default FILE.recovered.mcap; never overwritten).
    #[arg(long, value_name = "FIXED.mcap", requires = "recover")]
    pub out: Option<PathBuf>,
    /// Write a copy for research without the patient's name, notes and free text (never over an
    /// existing file).
    #[arg(long, value_name = "OUT.mcap", conflicts_with_all = ["recover", "csv"])]
    pub anonymise: Option<PathBuf>,
}

pub fn run(args: &ReviewArgs) -> Result<()> {
    if args.recover {
        return recover(args);
    }
    if let Some(out) = &args.anonymise {
        return anonymise(args, out);
    }
    let recording = Recording::open(&args.file)?;
    let mut notes_copy = None;
    if let Some(csv) = &args.csv {
        recording.write_csv(csv)?;
        notes_copy = SessionNotes::copy_beside(&args.file, csv)?;
    }
    let notes = SessionNotes::load(&args.file);
    let summary = Summary::of(&recording, &notes);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.text());
    }
    if let Some(csv) = &args.csv {
        eprintln!("wrote {}", csv.display());
    }
    if let Some(notes) = notes_copy {
        eprintln!("notes beside it: {}", notes.display());
    }
    Ok(())
}

fn anonymise(args: &ReviewArgs, out: &Path) -> Result<()> {
    let report = review::anonymise(&args.file, out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "wrote {}: {} messages and {} attachments as recorded; removed: {}",
        out.display(),
        report.messages,
        report.attachments,
        report.removed
    );
    if SessionNotes::path_for(&args.file).exists() {
        println!("the session notes were not copied");
    }
    Ok(())
}

/// FILE.mcap -> FILE.recovered.mcap
fn default_out(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    file.with_file_name(format!("{stem}.recovered.mcap"))
}

fn recover(args: &ReviewArgs) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.file));
    let same = match (args.file.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        bail!(
            "{}: the output would overwrite the input; choose another --out",
            out.display()
        );
    }
    let report = review::recover(&args.file, &out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} messages kept{}, the last at {}; {} attachments, {} metadata records",
        args.file.display(),
        report.messages,
        if report.from_cut_chunk > 0 {
            format!(" ({} from the cut-off chunk)", report.from_cut_chunk)
        } else {
            String::new()
        },
        report
            .last_time_s
            .map_or_else(|| "-".into(), |t| format!("{t:.3} s")),
        report.attachments,
        report.metadata
    );
    if report.was_complete {
        println!("the file was complete already");
    } else {
        println!(
            "the file was cut off: {} bytes at its end were not a whole record",
            report.bytes_dropped
        );
    }
    if let Some(why) = &report.stopped_at {
        println!("damaged data, reading stopped at {why}");
    }
    println!("wrote {}", out.display());
    // Show that the result reads, when it is a StimLoop recording.
    match Recording::open(&out) {
        Ok(r) => println!(
            "it holds {} events over {:.1} s",
            r.events.len(),
            r.duration_s()
        ),
        Err(review::ReviewError::NotStimloop { .. }) => {}
        Err(e) => return Err(e).context("reading the recovered file back"),
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct Summary<'a> {
    file: String,
    patient_id: &'a str,
    patient_name: &'a str,
    /// The profile's version in its history; null when not recorded.
    profile_version: Option<u32>,
    plant: &'a str,
    channels: Vec<&'static str>,
    controller: &'a str,
    policy: Option<String>,
    simulated: bool,
    task: &'a str,
    software_version: &'a str,
    started_utc: String,
    duration_s: f64,
    /// "completed", "stopped by user", "safety: ...", "fault: ...", or "not recorded".
    end: String,
    /// "confirmed", "NOT CONFIRMED: ..." (the stimulator never acknowledged the final Stop), or
    /// "not recorded".
    final_stop: String,
    /// Limits applied as designed over the session (channel-steps).
    limits: LimitCounts,
    events: usize,
    steps: usize,
    episodes: Vec<EpisodeReview>,
    safety_events: Vec<SafetyLine>,
    attachments: Vec<String>,
    recovered: Option<&'a review::RecoveredFrom>,
    problems: &'a [String],
    /// The clinician's notes (the file beside the recording), if any.
    notes: Option<&'a SessionNotes>,
    /// Why the notes file does not read (it is left as it is).
    notes_problem: Option<String>,
}

#[derive(Debug, Serialize)]
struct SafetyLine {
    time_s: f64,
    kind: &'static str,
    reason: String,
}

impl<'a> Summary<'a> {
    fn of(r: &'a Recording, notes: &'a Result<Option<SessionNotes>, NotesError>) -> Self {
        let info = &r.info;
        Summary {
            file: r.path.display().to_string(),
            patient_id: &info.profile.id,
            patient_name: &info.profile.name,
            profile_version: info.profile_version,
            plant: info.plant.name(),
            channels: info.channels.iter().map(|g| g.name()).collect(),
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

    fn text(&self) -> String {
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
                "  (deg; errors of the angle reached at each period's end)"
            );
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovered_name_sits_beside_the_input() {
        assert_eq!(
            default_out(Path::new("/data/s1.mcap")),
            PathBuf::from("/data/s1.recovered.mcap")
        );
    }
}
