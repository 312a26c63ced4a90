//! Finding files: a path field with a "Browse..." button that opens the desktop's own open, save
//! or folder dialog (rfd: the XDG desktop portal over D-Bus, or zenity). The dialog runs on a
//! thread of its own and its answer fills the field, so the UI never blocks. Where no desktop
//! dialog exists (no session bus and no zenity, e.g. under Xvfb) the button is off and says why:
//! the field is the way in, typed or pasted, everywhere.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, channel};

use eframe::egui::{self, Response, Ui};

use super::widgets::{button_unless, labelled};

/// What the dialog asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Pick {
    /// An existing file; `extensions` filter the list (empty: any).
    Open {
        what: &'static str,
        extensions: &'static [&'static str],
    },
    /// A file to write.
    Save {
        what: &'static str,
        extensions: &'static [&'static str],
    },
    Folder,
}

/// Whether desktop dialogs can open here: a D-Bus session bus (the portal) or zenity.
pub fn native_dialogs_available() -> bool {
    if std::env::var_os("STIMLOOP_NO_NATIVE_DIALOGS").is_some() {
        return false;
    }
    let bus = std::env::var_os("DBUS_SESSION_BUS_ADDRESS").is_some()
        || std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| Path::new(&d).join("bus").exists());
    let zenity = std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("zenity").is_file()));
    bus || zenity
}

pub const BROWSE: &str = "Browse...";

/// Why "Browse..." is off, on its hover text.
pub const NO_DIALOG: &str = "No desktop file dialog here (no desktop portal and no zenity): type or \
                             paste the path into the field";

/// Opens the dialog on a thread; the receiver gets the chosen path (None: cancelled).
pub fn open_dialog(
    pick: &Pick,
    start: &Path,
    wake: impl FnOnce() + Send + 'static,
) -> Receiver<Option<PathBuf>> {
    let (tx, rx) = channel();
    let pick = pick.clone();
    let (folder, name) = if start.is_dir() {
        (start.to_owned(), None)
    } else {
        (
            start.parent().map_or_else(PathBuf::new, Path::to_owned),
            start.file_name().map(|n| n.to_string_lossy().into_owned()),
        )
    };
    std::thread::spawn(move || {
        let mut d = rfd::FileDialog::new();
        if folder.is_dir() {
            d = d.set_directory(&folder);
        }
        let chosen = match pick {
            Pick::Open { what, extensions } => {
                if !extensions.is_empty() {
                    d = d.add_filter(what, extensions);
                }
                d.pick_file()
            }
            Pick::Save { what, extensions } => {
                if !extensions.is_empty() {
                    d = d.add_filter(what, extensions);
                }
                if let Some(n) = name {
                    d = d.set_file_name(n);
                }
                d.save_file()
            }
            Pick::Folder => d.pick_folder(),
        };
        let _ = tx.send(chosen);
        wake();
    });
    rx
}

/// A labelled path field with its "Browse..." button.
pub struct PathField {
    pub label: String,
    pub pick: Pick,
    pub text: String,
    dialog: Option<Receiver<Option<PathBuf>>>,
}

impl PathField {
    pub fn new(label: impl Into<String>, pick: Pick, text: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            pick,
            text: text.into(),
            dialog: None,
        }
    }

    pub fn path(&self) -> PathBuf {
        PathBuf::from(self.text.trim())
    }

    /// True while the desktop's dialog is open.
    pub fn waiting(&self) -> bool {
        self.dialog.is_some()
    }

    /// The field and its button; `native` says whether desktop dialogs exist here, `start` is
    /// where the dialog opens when the field is empty. Returns the field's response and whether
    /// the dialog just gave a path.
    pub fn ui(&mut self, ui: &mut Ui, native: bool, start: &Path) -> (Response, bool) {
        let mut chosen = false;
        if let Some(rx) = &self.dialog {
            match rx.try_recv() {
                Ok(answer) => {
                    if let Some(p) = answer {
                        self.text = p.display().to_string();
                        chosen = true;
                    }
                    self.dialog = None;
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
                Err(_) => self.dialog = None,
            }
        }
        let response = ui
            .horizontal(|ui| {
                let field = labelled(ui, &self.label, |ui| {
                    ui.add(egui::TextEdit::singleline(&mut self.text).desired_width(320.0))
                });
                let why_not = if !native {
                    Some(NO_DIALOG)
                } else if self.dialog.is_some() {
                    Some("The dialog is open")
                } else {
                    None
                };
                let browse = button_unless(ui, why_not, BROWSE);
                if browse.clicked() {
                    let typed = self.path();
                    let from = if self.text.trim().is_empty() {
                        start.to_owned()
                    } else {
                        typed
                    };
                    let ctx = ui.ctx().clone();
                    self.dialog = Some(open_dialog(&self.pick, &from, move || {
                        ctx.request_repaint()
                    }));
                }
                field
            })
            .inner;
        (response, chosen)
    }
}
