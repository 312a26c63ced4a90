//! `stimloop review`: a recorded session's summary with its notes, its steps as CSV (the notes
//! beside it), its PDF report, an anonymised copy for research, or the recovery of a file cut off
//! by a crash.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use stimloop::session::notes::SessionNotes;
use stimloop::session::review::{self, Digest, Recording};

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
    /// Write the session report as a PDF: the patient's id, the profile's limits, the metrics per
    /// episode, the safety events, the notes and the plots.
    #[arg(long, value_name = "OUT.pdf", conflicts_with_all = ["recover", "anonymise"])]
    pub report: Option<PathBuf>,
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
    let report = match &args.report {
        Some(out) => Some(review::write_report(&recording, &notes, out)?),
        None => None,
    };
    let summary = Digest::of(&recording, &notes);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary.to_json())?);
    } else {
        print!("{}", summary.text());
    }
    if let Some(csv) = &args.csv {
        eprintln!("wrote {}", csv.display());
    }
    if let Some(notes) = notes_copy {
        eprintln!("notes beside it: {}", notes.display());
    }
    if let Some(r) = report {
        eprintln!("wrote {} ({} pages)", r.out.display(), r.pages);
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
