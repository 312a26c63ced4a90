//! Guided calibration on the Patients page: bursts on the connected stimulator (or the simulated
//! patient), their results, the marks, and each channel's calibration section.

use eframe::egui::{self, Ui};

use super::calibration_rules::{
    ChannelCalibration, MARK_BOTH, Tried, apply_calibration, burst_reach,
};
use super::{Action, PatientsPage, act};
use crate::session::calibration::{Burst, BurstHandle};
use crate::session::calibration_record::CalibrationRecord;
use crate::session::runner::RigChoice;
use crate::ui::app::{Command, Shared};
use crate::ui::connect::Connection;
use crate::ui::widgets::{button_unless, number_field, warn_text};
use crate::units::{Intensity, LEVELS};

/// The burst under way and what the record needs of it.
pub(super) struct Running {
    pub(super) channel: usize,
    pub(super) level: u8,
    pub(super) intensity: Intensity,
    pub(super) reached: u8,
    pub(super) handle: BurstHandle,
    /// Where the patient's recordings go: the calibration record is kept there.
    pub(super) folder: std::path::PathBuf,
}

/// The calibration record of the patient open, rewritten whole after every burst, so that a
/// twin can be fitted to the bursts (`stimloop twin --calibration`, Prepare's personalising).
pub(super) struct KeptCalibration {
    path: std::path::PathBuf,
    record: CalibrationRecord,
    first: std::time::Instant,
}

/// The channel a calibration section is for, as the table stands now.
pub(super) struct Channel<'a> {
    pub(super) index: usize,
    pub(super) table: &'a [Intensity],
    pub(super) max_level: u8,
}

impl PatientsPage {
    /// A calibration belongs to the patient it was made with: another patient starts afresh, and
    /// a burst still under way is stopped (dropping its handle presses its emergency stop) and
    /// not recorded.
    pub(super) fn forget_calibration(&mut self) {
        self.calibration.clear();
        self.burst = None;
        self.kept = None;
    }

    /// Adds `burst` to the patient's calibration record and writes it; says so if it cannot.
    fn keep(&mut self, burst: &Burst, folder: &std::path::Path) {
        let Some(e) = &self.editor else { return };
        let (id, plant) = (e.draft.id.clone(), e.draft.plant);
        let kept = self.kept.get_or_insert_with(|| KeptCalibration {
            path: crate::session::naming::new_calibration(folder, &id, &chrono::Local::now()),
            record: CalibrationRecord::new(&id, plant),
            first: burst.at,
        });
        kept.record.push(burst, Some(kept.first));
        if let Err(e) = kept.record.save(&kept.path) {
            self.message = Some(format!("the burst is not kept for the patient's twin: {e}"));
        }
    }

    /// Starts a one-second burst at `level` of `channel` (one at a time, of a valid profile).
    pub(super) fn start_burst(&mut self, channel: usize, level: u8, shared: &Shared) {
        let Some(e) = &self.editor else { return };
        if self.burst.is_some() {
            return;
        }
        if let Some(problem) = e.draft.problem() {
            self.message = Some(format!("fix the profile before calibrating: {problem}"));
            return;
        }
        let Some(&intensity) = level
            .checked_sub(1)
            .and_then(|i| e.draft.channels.get(channel)?.levels.get(usize::from(i)))
        else {
            self.message = Some(format!("channel {} has no level {level}", channel + 1));
            return;
        };
        let reached = burst_reach(&e.draft.limits, level);
        let ctx = shared.ctx.clone();
        let handle = BurstHandle::spawn(
            e.draft.clone(),
            calibration_rig(shared),
            channel,
            level,
            move || ctx.request_repaint(),
        );
        self.burst = Some(Running {
            channel,
            level,
            intensity,
            reached,
            handle,
            folder: shared.paths.recordings.clone(),
        });
    }

    /// Marks `level` as the maximum tolerated, when it is one. Re-checked here, not only by the
    /// button: the table may have changed since.
    pub(super) fn mark_max(&mut self, channel: usize, level: u8) {
        match self.tolerated(channel, level) {
            Ok(_) => self.calibration_of(channel).max = Some(level),
            Err(why) => {
                self.message = Some(format!(
                    "level {level} not marked as the maximum tolerated: {why}"
                ))
            }
        }
    }

    /// Re-spaces the channel's table between its marks ([`apply_calibration`]).
    pub(super) fn apply_to_table(&mut self, channel: usize) {
        let c = self.calibration_of(channel).clone();
        let Some(e) = &mut self.editor else { return };
        self.message = Some(match apply_calibration(&mut e.draft, &c, channel) {
            Ok(max_level) => {
                let (first, max) = (c.first.unwrap_or(0), c.max.unwrap_or(0));
                // The marks and the bursts name levels of the old table.
                *self.calibration_of(channel) = ChannelCalibration::new();
                format!(
                    "channel {}: table re-spaced from level {first} to {max}, max level \
                     now {max_level}; review and save",
                    channel + 1
                )
            }
            Err(why) => why,
        });
    }

    pub(super) fn calibration_of(&mut self, channel: usize) -> &mut ChannelCalibration {
        if self.calibration.len() <= channel {
            self.calibration
                .resize(channel + 1, ChannelCalibration::new());
        }
        &mut self.calibration[channel]
    }

    /// [`ChannelCalibration::tolerated`] for the profile being edited.
    fn tolerated(&self, channel: usize, level: u8) -> Result<Intensity, String> {
        let e = self.editor.as_ref().ok_or("no profile open")?;
        let table = &e
            .draft
            .channels
            .get(channel)
            .ok_or_else(|| format!("no channel {}", channel + 1))?
            .levels;
        let fresh = ChannelCalibration::new();
        let cal = self.calibration.get(channel).unwrap_or(&fresh);
        cal.tolerated(level, table, e.draft.limits.max_level)
    }

    /// A calibration burst is under way (the emergency stop is shown and armed).
    pub fn burst_running(&self) -> bool {
        self.burst.is_some()
    }

    /// Stops the burst under way now.
    pub fn emergency_stop(&self) {
        if let Some(running) = &self.burst {
            running.handle.emergency_stop();
        }
    }

    /// Burst results from the calibration thread.
    pub fn poll(&mut self) {
        let Some(running) = &self.burst else {
            return;
        };
        if let Ok(outcome) = running.handle.result.try_recv()
            && let Some(r) = self.burst.take()
        {
            if let Ok(burst) = &outcome {
                self.keep(burst, &r.folder);
            }
            self.calibration_of(r.channel).tried.push(Tried {
                level: r.level,
                intensity: r.intensity,
                reached: r.reached,
                outcome,
            });
        }
    }
}

/// Where calibration bursts go: the accepted hardware connection, else the simulated patient.
fn calibration_rig(shared: &Shared) -> RigChoice {
    match &shared.connection {
        Some(Connection::Hardware { stimulator, sensor }) => RigChoice::Hardware {
            stimulator: stimulator.into(),
            sensor: sensor.into(),
        },
        _ => RigChoice::Simulated {
            patient: crate::model::patient::PatientSpec::typical(
                shared
                    .profile
                    .as_ref()
                    .map_or(crate::units::Plant::VerticalArm, |p| p.plant),
            ),
        },
    }
}

pub(super) fn calibration_ui(
    ui: &mut Ui,
    channel: &Channel,
    cal: &mut ChannelCalibration,
    target: &str,
    running: Option<(usize, u8)>,
    out: &mut Vec<Command>,
) {
    let c = channel.index;
    let tolerated =
        |cal: &ChannelCalibration, level| cal.tolerated(level, channel.table, channel.max_level);
    egui::CollapsingHeader::new(format!("Calibrate channel {}", c + 1)).show(ui, |ui| {
        ui.label(
            "Try single levels, one second each, from level 1 up; mark the first level with a \
             visible contraction and the highest level the patient tolerates (a level whose \
             burst ran to its end), then apply. Each burst goes through the safety gate with \
             this profile's limits; the emergency stop (or space) ends it at once.",
        );
        ui.label(target);
        number_field(
            ui,
            &format!("Channel {} level to try", c + 1),
            &mut cal.level,
            1..=LEVELS as u8,
            "",
        );
        let level = cal.level;
        let cannot_mark = tolerated(cal, level).err();
        ui.horizontal(|ui| {
            if ui
                .add_enabled(
                    running.is_none(),
                    egui::Button::new(format!("Stimulate level {level} for 1 s")),
                )
                .clicked()
            {
                act(out, Action::Burst { channel: c, level });
            }
            if ui.button("Next level").clicked() && usize::from(cal.level) < LEVELS {
                cal.level += 1;
            }
            if ui
                .button(format!("Mark level {level} as first visible contraction"))
                .clicked()
            {
                act(out, Action::MarkFirst { channel: c, level });
            }
            let text = format!("Mark level {level} as maximum tolerated");
            if button_unless(ui, cannot_mark.as_deref(), text).clicked() {
                act(out, Action::MarkMax { channel: c, level });
            }
        });
        if let Some((channel, l)) = running
            && channel == c
        {
            ui.label(format!("● stimulating level {l}…"));
        }
        for t in &cal.tried {
            let l = t.level;
            match &t.outcome {
                Ok(b) => match &b.stopped {
                    None if t.reached < l => warn_text(
                        ui,
                        format!(
                            "level {l}: {}, but the ramp reached level {} only \
                             (limits.max_rise_per_step)",
                            b.movement(),
                            t.reached
                        ),
                    ),
                    None => {
                        ui.label(format!("level {l}: {}", b.movement()));
                    }
                    Some(why) => {
                        warn_text(ui, format!("level {l}: stopped ({why}), {}", b.movement()))
                    }
                },
                Err(e) => warn_text(ui, format!("level {l}: not stimulated: {e}")),
            }
        }
        let mark = |m: Option<u8>| m.map_or("not marked".to_owned(), |l| format!("level {l}"));
        ui.label(format!(
            "first visible contraction: {} · maximum tolerated: {}",
            mark(cal.first),
            mark(cal.max)
        ));
        let cannot_apply = match (cal.first, cal.max) {
            (Some(_), Some(max)) => tolerated(cal, max)
                .err()
                .map(|why| format!("level {max} is no longer a tolerated maximum: {why}")),
            _ => Some(MARK_BOTH.into()),
        };
        ui.horizontal(|ui| {
            if button_unless(ui, cannot_apply.as_deref(), "Apply to the table").clicked() {
                act(out, Action::ApplyCalibration { channel: c });
            }
            if ui
                .add_enabled(
                    running.is_none()
                        && !(cal.tried.is_empty() && cal.first.is_none() && cal.max.is_none()),
                    egui::Button::new(format!("Start channel {} calibration over", c + 1)),
                )
                .clicked()
            {
                act(out, Action::ClearCalibration { channel: c });
            }
        });
    });
}
