//! Preferences kept through eframe's storage: recent sessions and the last screen.
//! The session itself is never stored here; it is saved to its file on purpose.

use std::path::PathBuf;

use super::state::Screen;

/// The key under which preferences are stored.
pub const PREFS_KEY: &str = "sagitta-prefs";

/// What persists between runs.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Prefs {
    /// Recent session files, newest first.
    pub recent: Vec<PathBuf>,
    /// The screen shown last.
    pub screen: Screen,
    /// Show the magnifier under the pointer on the frame views.
    pub magnifier: bool,
}

impl Default for Prefs {
    fn default() -> Self {
        Self {
            recent: Vec::new(),
            screen: Screen::Session,
            magnifier: true,
        }
    }
}
