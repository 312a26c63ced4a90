//! CSV export of a recording's steps: the one step CSV writer
//! ([`crate::task::episode::write_steps_csv`]), as `stimloop eval --out` and the app write it.

use std::path::Path;

use super::{Recording, ReviewError};
use crate::task::episode::write_steps_csv;

impl Recording {
    /// Writes one row per step (the columns are [`write_steps_csv`]'s). The hidden state is left
    /// out (it is in the MCAP file).
    pub fn write_csv(&self, path: &Path) -> Result<(), ReviewError> {
        let mut records = Vec::new();
        let mut last: Option<(usize, usize)> = None;
        for s in self.steps() {
            let k = match last {
                Some((episode, k)) if episode == s.episode => k + 1,
                _ => 0,
            };
            last = Some((s.episode, k));
            records.push(s.record(k));
        }
        let rows: Vec<_> = self
            .steps()
            .zip(&records)
            .map(|(s, r)| s.csv_row(r))
            .collect();
        write_steps_csv(path, &self.info.channels, &rows).map_err(|source| ReviewError::Io {
            path: path.to_owned(),
            source,
        })
    }
}
