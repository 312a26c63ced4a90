//! The profiles folder as the Patients page sees it: every `*.toml` profile (broken files listed
//! with their error, not hidden), new profiles from a template, duplicates, and archiving (a move
//! into `archive/`, never a delete). File work only, no egui.

use std::path::{Path, PathBuf};

use crate::profile::{ChannelProfile, Profile, Resolution, SafetyLimits};
use crate::units::Plant;
use crate::units::{Intensity, LEVELS};

/// One file of the folder.
#[derive(Debug, Clone)]
pub struct Entry {
    pub path: PathBuf,
    pub profile: Result<Profile, String>,
}

impl Entry {
    /// What the list shows and the search matches: id and name.
    pub fn title(&self) -> String {
        match &self.profile {
            Ok(p) if p.name.is_empty() => p.id.clone(),
            Ok(p) => format!("{} — {}", p.id, p.name),
            Err(_) => self
                .path
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
        }
    }

    pub fn matches(&self, query: &str) -> bool {
        let query = query.trim().to_lowercase();
        query.is_empty() || self.title().to_lowercase().contains(&query)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("a profile named {0:?} exists already")]
    Exists(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_owned(),
        source,
    }
}

#[derive(Debug, Clone)]
pub struct ProfileStore {
    pub dir: PathBuf,
}

impl ProfileStore {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    pub fn path_of(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.toml"))
    }

    /// Every profile file, sorted by file name.
    pub fn list(&self) -> Result<Vec<Entry>, StoreError> {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&self.dir)
            .map_err(io(&self.dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        paths.sort_by_key(|p| p.file_stem().map(|s| s.to_os_string()));
        Ok(paths
            .into_iter()
            .map(|path| Entry {
                profile: Profile::load(&path).map_err(|e| e.to_string()),
                path,
            })
            .collect())
    }

    /// An id not used yet, from `base`: `base`, `base-2`, `base-3`, ...
    pub fn free_id(&self, base: &str) -> String {
        (1..)
            .map(|n| match n {
                1 => base.to_owned(),
                n => format!("{base}-{n}"),
            })
            .find(|id| !self.path_of(id).exists())
            .unwrap_or_else(|| base.to_owned())
    }

    /// Writes a new profile; refuses to overwrite another patient's file.
    pub fn create(&self, profile: &Profile) -> Result<PathBuf, StoreError> {
        let path = self.path_of(&profile.id);
        if path.exists() {
            return Err(StoreError::Exists(profile.id.clone()));
        }
        save(profile, &path)?;
        Ok(path)
    }

    /// A copy of `profile` under a new id.
    pub fn duplicate(&self, profile: &Profile) -> Result<(PathBuf, Profile), StoreError> {
        let mut copy = profile.clone();
        copy.id = self.free_id(&format!("{}-copy", profile.id));
        let path = self.create(&copy)?;
        Ok((path, copy))
    }

    /// Moves a profile file into `archive/` (kept, out of the list).
    pub fn archive(&self, path: &Path) -> Result<PathBuf, StoreError> {
        let archive = self.dir.join("archive");
        std::fs::create_dir_all(&archive).map_err(io(&archive))?;
        let name = path.file_name().unwrap_or_default();
        let mut target = archive.join(name);
        let mut n = 2;
        while target.exists() {
            target = archive.join(format!(
                "{}-{n}.toml",
                path.file_stem().unwrap_or_default().to_string_lossy()
            ));
            n += 1;
        }
        std::fs::rename(path, &target).map_err(io(path))?;
        Ok(target)
    }
}

fn save(profile: &Profile, path: &Path) -> Result<(), StoreError> {
    profile.save(path).map_err(|e| StoreError::Io {
        path: path.to_owned(),
        source: std::io::Error::other(e.to_string()),
    })
}

/// A new patient's starting profile: a cautious table (10..48 mA at 200 us), to be calibrated.
pub fn template(id: &str, plant: Plant) -> Profile {
    let levels: Vec<Intensity> = (0..LEVELS as u8)
        .map(|i| Intensity {
            current_ma: 10 + 2 * i,
            pulse_width_us: 200,
        })
        .collect();
    Profile {
        id: id.to_owned(),
        name: String::new(),
        notes: String::new(),
        plant,
        frequency_hz: 35.0,
        // Sub-level resolution: no flicker between two levels where the arm holds (README).
        resolution: Resolution::PulseWidth,
        channels: plant
            .channels()
            .iter()
            .enumerate()
            .map(|(i, &group)| ChannelProfile {
                group,
                stimulator_channel: i as u8 + 1,
                electrodes: String::new(),
                levels: levels.clone(),
            })
            .collect(),
        limits: SafetyLimits {
            max_level: 12,
            max_current_ma: 50,
            max_pulse_width_us: 300,
            max_rise_per_step: 2,
            // The forearm hangs at 0 deg at rest: the range must include it.
            elbow_min_deg: -5.0,
            elbow_max_deg: 120.0,
            max_continuous_stimulation_s: 180.0,
            sensor_timeout_ms: 300,
            max_saturated_s: 5.0,
        },
        controller: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn create_duplicate_archive_and_list() {
        let dir = tempfile::tempdir().unwrap();
        let store = ProfileStore::new(dir.path());
        for plant in [Plant::VerticalArm, Plant::HorizontalArm] {
            assert_eq!(template("x", plant).problem(), None, "{plant}");
        }
        let p = template("p1", Plant::VerticalArm);
        let path = store.create(&p).unwrap();
        assert!(matches!(store.create(&p), Err(StoreError::Exists(_))));
        let (_, copy) = store.duplicate(&p).unwrap();
        assert_eq!(copy.id, "p1-copy");
        assert_eq!(store.duplicate(&p).unwrap().1.id, "p1-copy-2");
        std::fs::write(dir.path().join("broken.toml"), "id = 3").unwrap();
        let entries = store.list().unwrap();
        let titles: Vec<String> = entries.iter().map(Entry::title).collect();
        assert_eq!(titles, ["broken", "p1", "p1-copy", "p1-copy-2"]);
        assert!(entries[0].profile.is_err());
        assert_eq!(entries[1].profile.as_ref().unwrap(), &p);
        let archived = store.archive(&path).unwrap();
        assert_eq!(Profile::load(&archived).unwrap(), p);
        assert_eq!(store.list().unwrap().len(), 3);
        assert!(entries[1].matches("P1") && !entries[1].matches("demo"));
    }
}
