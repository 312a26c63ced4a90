//! The recordings index built on a thread of its own, so the app keeps drawing while thousands
//! of files are read: progress and the finished index come back through a channel, each message
//! waking the UI through the callback it passed. Dropping the job cancels it (the files read so
//! far are cached all the same).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, TryRecvError};

use crate::session::review::index::{Progress, RecordingsIndex};

pub enum IndexUpdate {
    Progress(Progress),
    Done(RecordingsIndex),
}

pub struct IndexJob {
    rx: Receiver<IndexUpdate>,
    cancel: Arc<AtomicBool>,
    pub progress: Progress,
}

impl IndexJob {
    /// Starts indexing `folder`; `wake` is called after each message is sent.
    pub fn start(folder: PathBuf, wake: impl Fn() + Send + 'static) -> Self {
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
                let _ = tx.send(IndexUpdate::Done(index));
                wake();
            })
            .expect("spawning the recordings index thread");
        Self {
            rx,
            cancel,
            progress: Progress::default(),
        }
    }

    /// The finished index, once it is there; keeps the latest progress meanwhile.
    pub fn poll(&mut self) -> Option<RecordingsIndex> {
        loop {
            match self.rx.try_recv() {
                Ok(IndexUpdate::Progress(p)) => self.progress = p,
                Ok(IndexUpdate::Done(index)) => return Some(index),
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
