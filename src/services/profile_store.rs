//! The profiles folder as the Patients page sees it: every `*.toml` profile (broken files listed
//! with their error, not hidden), saving with the profile's history, new profiles from a
//! template, duplicates, renames and archiving (a move into `archive/`, never a delete); a
//! profile's history (`ID.history.jsonl`) goes wherever its profile goes. File work only, no egui.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use crate::profile::history::{self, History};
use crate::profile::{ChannelProfile, Profile, Resolution, SafetyLimits, SaveError};
use crate::units::{Intensity, LEVELS};
use crate::units::{Plant, Tracking};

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
    #[error(
        "{}: a history without its profile is in the way; move it away first",
        .0.display()
    )]
    HistoryInTheWay(PathBuf),
    #[error("{0}")]
    Save(#[from] SaveError),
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
            .find(|id| {
                let path = self.path_of(id);
                !path.exists() && !history::path_of(&path).exists()
            })
            .unwrap_or_else(|| base.to_owned())
    }

    /// Writes a new profile, its version 1; refuses to overwrite another patient's file.
    pub fn create(
        &self,
        profile: &Profile,
        reason: &str,
        time: SystemTime,
    ) -> Result<PathBuf, StoreError> {
        Ok(self.save(profile, None, reason, time)?.0)
    }

    /// A copy of `profile` under a new id (a history of its own, from version 1).
    pub fn duplicate(
        &self,
        profile: &Profile,
        time: SystemTime,
    ) -> Result<(PathBuf, Profile), StoreError> {
        let mut copy = profile.clone();
        copy.id = self.free_id(&format!("{}-copy", profile.id));
        let path = self.create(&copy, &format!("duplicated from {}", profile.id), time)?;
        Ok((path, copy))
    }

    /// Saves `profile` as `ID.toml` with its history (`history::save`), returning its path and
    /// version. `from` is where it was saved before (None: a new profile): a changed id moves
    /// the file and its history to the new name first, and back if the save fails. Another
    /// patient's file, or a history left without its profile, is never written over.
    pub fn save(
        &self,
        profile: &Profile,
        from: Option<&Path>,
        reason: &str,
        time: SystemTime,
    ) -> Result<(PathBuf, u32), StoreError> {
        if let Some(problem) = profile.problem() {
            return Err(SaveError::Invalid(problem).into());
        }
        let path = self.path_of(&profile.id);
        let moved = from.filter(|from| *from != path);
        if from.is_none() || moved.is_some() {
            if path.exists() {
                return Err(StoreError::Exists(profile.id.clone()));
            }
            let trail = history::path_of(&path);
            if trail.exists() {
                return Err(StoreError::HistoryInTheWay(trail));
            }
        }
        if let Some(from) = moved {
            // A history that does not read stays where it is, under the name it reports.
            History::load(from).map_err(SaveError::from)?;
            move_with_history(from, &path)?;
        }
        let reason = Some(reason.trim()).filter(|r| !r.is_empty());
        match history::save(profile, &path, reason, time) {
            Ok(version) => Ok((path, version)),
            Err(e) => {
                if let Some(from) = moved
                    && let Err(back) = move_with_history(&path, from)
                {
                    tracing::error!("moving {} back: {back}", path.display());
                }
                Err(e.into())
            }
        }
    }

    /// The version of `profile` that its history holds (None: never recorded as it is, or the
    /// history does not read: the Patients page says why).
    pub fn version_of(&self, profile: &Profile) -> Option<u32> {
        let path = self.path_of(&profile.id);
        history::version_of(&path, profile)
            .map_err(|e| tracing::warn!("{e}"))
            .ok()
            .flatten()
    }

    /// The history of the profile at `path`.
    pub fn history(&self, path: &Path) -> Result<History, String> {
        History::load(path).map_err(|e| e.to_string())
    }

    /// Moves a profile file into `archive/` (kept, out of the list).
    pub fn archive(&self, path: &Path) -> Result<PathBuf, StoreError> {
        let archive = self.dir.join("archive");
        std::fs::create_dir_all(&archive).map_err(io(&archive))?;
        let name = path.file_name().unwrap_or_default();
        let mut target = archive.join(name);
        let mut n = 2;
        while target.exists() || history::path_of(&target).exists() {
            target = archive.join(format!(
                "{}-{n}.toml",
                path.file_stem().unwrap_or_default().to_string_lossy()
            ));
            n += 1;
        }
        move_with_history(path, &target)?;
        Ok(target)
    }
}

/// Moves a profile file and, when it has one, its history beside the new name.
fn move_with_history(from: &Path, to: &Path) -> Result<(), StoreError> {
    let (trail_from, trail_to) = (history::path_of(from), history::path_of(to));
    let with_trail = trail_from.exists();
    if with_trail {
        std::fs::rename(&trail_from, &trail_to).map_err(io(&trail_from))?;
    }
    std::fs::rename(from, to).map_err(|e| {
        // Keep the pair together.
        if with_trail {
            let _ = std::fs::rename(&trail_to, &trail_from);
        }
        StoreError::Io {
            path: from.to_owned(),
            source: e,
        }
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
    let arm = plant.tracking() == Tracking::ElbowAngle;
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
            // The forearm hangs at 0 deg at rest: the range must include it. The bike has none.
            elbow_min_deg: arm.then_some(-5.0),
            elbow_max_deg: arm.then_some(120.0),
            max_continuous_stimulation_s: 180.0,
            sensor_timeout_ms: 300,
            max_saturated_s: 5.0,
            max_cadence_rpm: 60.0,
            max_stall_s: 3.0,
        },
        controller: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn now() -> SystemTime {
        SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_797_516_185)
    }

    #[test]
    fn create_duplicate_archive_and_list() {
        let dir = tempfile::tempdir().unwrap();
        let store = ProfileStore::new(dir.path());
        for plant in [Plant::VerticalArm, Plant::HorizontalArm, Plant::Cycling] {
            assert_eq!(template("x", plant).problem(), None, "{plant}");
        }
        let p = template("p1", Plant::VerticalArm);
        let path = store.create(&p, "created", now()).unwrap();
        assert!(matches!(
            store.create(&p, "", now()),
            Err(StoreError::Exists(_))
        ));
        let (copy_path, copy) = store.duplicate(&p, now()).unwrap();
        assert_eq!(copy.id, "p1-copy");
        let copied = store.history(&copy_path).unwrap();
        assert_eq!(copied.versions.len(), 1);
        assert_eq!(
            copied.versions[0].reason.as_deref(),
            Some("duplicated from p1")
        );
        assert_eq!(store.duplicate(&p, now()).unwrap().1.id, "p1-copy-2");
        std::fs::write(dir.path().join("broken.toml"), "id = 3").unwrap();
        let entries = store.list().unwrap();
        let titles: Vec<String> = entries.iter().map(Entry::title).collect();
        assert_eq!(titles, ["broken", "p1", "p1-copy", "p1-copy-2"]);
        assert!(entries[0].profile.is_err());
        assert_eq!(entries[1].profile.as_ref().unwrap(), &p);
        let archived = store.archive(&path).unwrap();
        assert_eq!(Profile::load(&archived).unwrap(), p);
        assert_eq!(store.history(&archived).unwrap().versions.len(), 1);
        assert!(!history::path_of(&path).exists(), "the history went along");
        assert_eq!(store.list().unwrap().len(), 3);
        assert!(entries[1].matches("P1") && !entries[1].matches("demo"));
        // A new patient with the archived id starts a history of its own.
        assert_eq!(store.free_id("p1"), "p1");
        let (_, version) = store.save(&p, None, "", now()).unwrap();
        assert_eq!(version, 1);
    }

    #[test]
    fn a_renamed_profile_keeps_its_history_and_a_stray_history_is_not_adopted() {
        let dir = tempfile::tempdir().unwrap();
        let store = ProfileStore::new(dir.path());
        let mut p = template("p1", Plant::VerticalArm);
        let old = store.create(&p, "created", now()).unwrap();
        p.id = "p2".into();
        p.limits.max_level = 10;
        let (path, version) = store
            .save(&p, Some(old.as_path()), "renamed", now())
            .unwrap();
        assert_eq!((path.clone(), version), (store.path_of("p2"), 2));
        assert!(!old.exists() && !history::path_of(&old).exists());
        let trail = store.history(&path).unwrap();
        let fields: Vec<&str> = trail.versions[1]
            .changes
            .iter()
            .map(|c| c.field.as_str())
            .collect();
        assert_eq!(fields, ["pseudonymous id", "limits: max level"]);
        assert_eq!(store.version_of(&p), Some(2));

        // A history left without its profile (moved by hand) is never taken over.
        std::fs::rename(&path, dir.path().join("elsewhere.toml")).unwrap();
        assert_eq!(store.free_id("p2"), "p2-2");
        assert!(matches!(
            store.save(&p, None, "", now()),
            Err(StoreError::HistoryInTheWay(_))
        ));
        assert!(!path.exists());

        // Renaming a profile whose history does not read: refused, nothing moved.
        let mut q = template("q1", Plant::VerticalArm);
        let q_path = store.create(&q, "created", now()).unwrap();
        std::fs::write(history::path_of(&q_path), "not json\n").unwrap();
        q.id = "q2".into();
        let refused = store.save(&q, Some(q_path.as_path()), "", now());
        assert!(matches!(
            refused,
            Err(StoreError::Save(SaveError::History(_)))
        ));
        assert!(q_path.exists() && history::path_of(&q_path).exists());
        assert!(!store.path_of("q2").exists());
    }
}
