//! The recordings index built on a thread of its own, so the app keeps drawing while thousands
//! of files are read: progress and the finished index come back through a channel, each message
//! waking the UI through the callback it passed. Dropping the job cancels it (the files read so
//! far are cached all the same).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, TryRecvError};

use crate::session::calibration_record::CalibrationRecord;
use crate::session::review::index::{Progress, RecordingsIndex};
use crate::units::Plant;

pub enum IndexUpdate {
    Progress(Progress),
    /// The index, and the newest calibration asked for, if any was found.
    Done(RecordingsIndex, Option<PathBuf>),
}

pub struct IndexJob {
    rx: Receiver<IndexUpdate>,
    cancel: Arc<AtomicBool>,
    pub progress: Progress,
    /// The newest calibration of the patient asked for ([`IndexJob::start_with_calibration`]),
    /// once the job is done.
    pub calibration: Option<PathBuf>,
}

impl IndexJob {
    /// Starts indexing `folder`; `wake` is called after each message is sent.
    pub fn start(folder: PathBuf, wake: impl Fn() + Send + 'static) -> Self {
        Self::spawn(folder, None, wake)
    }

    /// As [`IndexJob::start`], and looks for the newest calibration of `patient_id` on `plant`
    /// in the folder too (what personalising fits besides the recordings).
    pub fn start_with_calibration(
        folder: PathBuf,
        patient_id: String,
        plant: Plant,
        wake: impl Fn() + Send + 'static,
    ) -> Self {
        Self::spawn(folder, Some((patient_id, plant)), wake)
    }

    fn spawn(
        folder: PathBuf,
        calibration_of: Option<(String, Plant)>,
        wake: impl Fn() + Send + 'static,
    ) -> Self {
        let (tx, rx) = crossbeam_channel::unbounded();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        std::thread::Builder::new()
            .name("recordings-index".into())
            .spawn(move || {
                let mut last_sent = std::time::Instant::now();
                let index = RecordingsIndex::build(
                    &folder,
                    &mut |p| {
                        // A message per file would be thousands; a few a second show progress.
                        let due = last_sent.elapsed().as_millis() >= 50 || p.read == 0;
                        if due && tx.send(IndexUpdate::Progress(p)).is_ok() {
                            last_sent = std::time::Instant::now();
                            wake();
                        }
                    },
                    &stop,
                );
                let calibration = calibration_of.and_then(|(id, plant)| {
                    CalibrationRecord::newest_of(&folder, &id, plant).map(|(path, _)| path)
                });
                let _ = tx.send(IndexUpdate::Done(index, calibration));
                wake();
            })
            .expect("spawning the recordings index thread");
        Self {
            rx,
            cancel,
            progress: Progress::default(),
            calibration: None,
        }
    }

    /// The finished index, once it is there; keeps the latest progress meanwhile.
    pub fn poll(&mut self) -> Option<RecordingsIndex> {
        loop {
            match self.rx.try_recv() {
                Ok(IndexUpdate::Progress(p)) => self.progress = p,
                Ok(IndexUpdate::Done(index, calibration)) => {
                    self.calibration = calibration;
                    return Some(index);
                }
                Err(TryRecvError::Empty) => return None,
                // The thread is gone without an index (it panicked): an empty one says so.
                Err(TryRecvError::Disconnected) => {
                    return Some(RecordingsIndex {
                        folder_problem: Some("the recordings index stopped unexpectedly".into()),
                        ..Default::default()
                    });
                }
            }
        }
    }
}

impl Drop for IndexJob {
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}
