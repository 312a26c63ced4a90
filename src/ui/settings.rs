//! What the app remembers between runs (eframe storage, RON): recent recordings, the last patient
//! and ports, the theme. Every field has a serde default, so an older or damaged file still loads.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Recordings kept in the recent list.
const RECENT: usize = 8;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    pub recent_recordings: Vec<PathBuf>,
    pub last_profile: Option<String>,
    pub stimulator_port: String,
    pub sensor_port: String,
    /// The clinician acknowledged, at the first hardware connection, what software cannot catch.
    pub hardware_limits_acknowledged: bool,
    pub theme: Theme,
}

/// Light or dark: the desktop's preference unless the clinician picks one (clinic rooms are
/// bright).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Theme {
    #[default]
    FollowDesktop,
    Light,
    Dark,
}

impl Theme {
    pub const ALL: [Theme; 3] = [Theme::FollowDesktop, Theme::Light, Theme::Dark];

    pub fn label(self) -> &'static str {
        match self {
            Theme::FollowDesktop => "Follow desktop",
            Theme::Light => "Light",
            Theme::Dark => "Dark",
        }
    }

    pub fn preference(self) -> eframe::egui::ThemePreference {
        use eframe::egui::ThemePreference;
        match self {
            Theme::FollowDesktop => ThemePreference::System,
            Theme::Light => ThemePreference::Light,
            Theme::Dark => ThemePreference::Dark,
        }
    }
}

impl Settings {
    /// Puts `path` first in the recent list (once).
    pub fn remember_recording(&mut self, path: PathBuf) {
        self.recent_recordings.retain(|p| p != &path);
        self.recent_recordings.insert(0, path);
        self.recent_recordings.truncate(RECENT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_list_is_most_recent_first_without_duplicates() {
        let mut s = Settings::default();
        for i in [1, 2, 1, 3] {
            s.remember_recording(PathBuf::from(format!("{i}.mcap")));
        }
        let names: Vec<_> = s
            .recent_recordings
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        assert_eq!(names, ["3.mcap", "1.mcap", "2.mcap"]);
        let old: Settings = serde_json::from_str(r#"{"last_profile":"demo"}"#).unwrap();
        assert_eq!(old.last_profile.as_deref(), Some("demo"));
        assert_eq!(old.theme, Theme::FollowDesktop);
        let light: Settings = serde_json::from_str(r#"{"theme":"light"}"#).unwrap();
        assert_eq!(light.theme, Theme::Light);
    }
}
