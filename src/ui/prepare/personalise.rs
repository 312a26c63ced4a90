//! Prepare's personalised pre-training: the choice, what it will fit the twin to, and how well
//! the twin fitted.

use std::path::Path;

use eframe::egui::{self, Ui};

use super::{Action, PERSONALISE, PreparePage};
use crate::services::learner::{TWIN_RECORDINGS, TwinFitted};
use crate::ui::app::Command;
use crate::units::Plant;

impl PreparePage {
    /// The personalise choice, with what it will fit (an arm's only: the bike has no twin) and
    /// which policy it trains (`continued`, the one in use, or new networks); false while a
    /// ticked one has nothing to fit yet.
    pub(super) fn personalise_ui(
        &self,
        ui: &mut Ui,
        profile: &crate::profile::Profile,
        continued: Option<&Path>,
        out: &mut Vec<Command>,
    ) -> bool {
        if profile.plant == Plant::Cycling {
            return true;
        }
        let mut ticked = self.personalise;
        if ui
            .add_enabled(!self.busy(), egui::Checkbox::new(&mut ticked, PERSONALISE))
            .changed()
        {
            out.push(Command::Prepare(Action::Personalise(ticked)));
        }
        if !self.personalise {
            return true;
        }
        let usable = self.twin_recordings(&profile.id).len();
        let calibrated = self.calibration.is_some();
        let what = match (usable, calibrated, self.index_job.is_some()) {
            (0, _, true) => "looking for this patient's recordings…".to_owned(),
            (0, false, false) => "none of this patient's recordings has stimulation yet: \
                                  calibrate or run a session first"
                .to_owned(),
            (n, _, _) => {
                let which = match n {
                    0 => "their newest calibration's bursts".to_owned(),
                    1 => "their one recording with stimulation".to_owned(),
                    n if n <= TWIN_RECORDINGS => format!("their {n} recordings with stimulation"),
                    n => format!(
                        "the newest {TWIN_RECORDINGS} of their {n} recordings with stimulation"
                    ),
                };
                let also = if n > 0 && calibrated {
                    " and their newest calibration's bursts"
                } else {
                    ""
                };
                let trained = match continued.and_then(Path::file_name) {
                    Some(name) => {
                        format!("the policy in use ({}) goes on training", name.display())
                    }
                    None => "a new policy trains".to_owned(),
                };
                format!(
                    "a twin of the patient is fitted to {which}{also}, and {trained} on patients \
                     drawn around it"
                )
            }
        };
        ui.weak(what);
        usable > 0 || calibrated
    }
}

pub(super) fn twin_fit_text(f: &TwinFitted) -> String {
    format!(
        "twin fitted to {} in {:.1} s: angle RMSE {:.2} deg (the population-mean patient's \
         {:.2} deg)",
        match (f.recordings.len(), f.calibration.is_some()) {
            (0, _) => "their calibration".to_owned(),
            (1, false) => "1 recording".to_owned(),
            (1, true) => "1 recording and their calibration".to_owned(),
            (n, false) => format!("{n} recordings"),
            (n, true) => format!("{n} recordings and their calibration"),
        },
        f.seconds,
        f.fit_rmse_deg,
        f.population_fit_rmse_deg
    )
}
