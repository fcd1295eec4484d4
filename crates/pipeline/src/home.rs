//! Where the default model and sentence encoder live, wherever the program runs from.
//!
//! Default paths are relative to the project folder: `MASKCONTROL_HOME` when set, else the
//! folder this program was built from (so `cargo install --path .` and then `maskcontrol` in any
//! folder finds the committed model and the installed encoder). Paths a user passes are taken
//! as given, relative to the working directory.

use std::path::{Path, PathBuf};

/// The model folder used when none is given, relative to [`home`].
pub const DEFAULT_MODEL: &str = "models/cpu";

/// The project folder: `MASKCONTROL_HOME`, else the checkout this program was built from.
pub fn home() -> PathBuf {
    if let Some(dir) = std::env::var_os("MASKCONTROL_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir);
    }
    // This crate sits at crates/pipeline of the checkout.
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    built.canonicalize().unwrap_or(built)
}

/// The default model folder, `<home>/models/cpu`.
pub fn default_model() -> PathBuf {
    home().join(DEFAULT_MODEL)
}

/// The default sentence encoder: `MASKCONTROL_TEXT_ENCODER`, else
/// `<home>/data/text-encoder/all-MiniLM-L6-v2` (installed by `scripts/setup-text-encoder.sh`).
pub fn default_text_encoder() -> PathBuf {
    match std::env::var_os("MASKCONTROL_TEXT_ENCODER").filter(|d| !d.is_empty()) {
        Some(dir) => PathBuf::from(dir),
        None => home().join(crate::text::DEFAULT_DIR),
    }
}

/// The setup script that installs the default sentence encoder.
pub fn text_encoder_setup_script() -> PathBuf {
    home().join("scripts/setup-text-encoder.sh")
}
