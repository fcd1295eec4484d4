//! Finding BVH clips and their labels in an unpacked archive folder.
//!
//! Bandai-Namco clips are named `dataset-N_{content}_{style}_{id}.bvh`; other clips may carry
//! captions in a sidecar `<name>.txt` (one sentence per line).

use std::path::{Path, PathBuf};

use crate::{DataError, Result};

/// Attribution that every dataset derived from the Bandai-Namco archives carries.
pub const ATTRIBUTION: &str = "\
Derived from the Bandai-Namco-Research-Motiondataset (datasets 1 and 2),
(c) 2022 Bandai Namco Research Inc., https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset
Licensed under CC BY-NC 4.0 (https://creativecommons.org/licenses/by-nc/4.0/): attribution required,
non-commercial use only. Anything derived from this data (converted datasets, model weights trained
on it) carries the same terms and must keep this attribution.

Cite: Kobayashi, Liao, Inoue, Yojima, Takahashi, \"Motion Capture Dataset for Practical Use of
AI-based Motion Editing and Stylization\", arXiv:2306.08861, 2023.
";

/// The legal code of CC BY-NC 4.0, the licence of the Bandai-Namco data, written beside every
/// dataset and model derived from it.
pub const LICENSE_TEXT: &str = include_str!("../assets/CC-BY-NC-4.0.txt");

#[derive(Clone, Debug, PartialEq)]
pub struct ClipSource {
    pub path: PathBuf,
    /// File stem, unique within the input folder.
    pub id: String,
    /// `(content, style)` when the file name carries them.
    pub labels: Option<(String, String)>,
}

/// `dataset-2_walk-turn-left_elderly_013` -> `("walk-turn-left", "elderly")`.
pub fn parse_bandai_name(stem: &str) -> Option<(String, String)> {
    let parts: Vec<&str> = stem.split('_').collect();
    match parts.as_slice() {
        [dataset, content, style, number] if dataset.starts_with("dataset-") && number.chars().all(|c| c.is_ascii_digit()) => {
            Some((content.to_string(), style.to_string()))
        }
        _ => None,
    }
}

/// Every `.bvh` below `input`, sorted by path so that the order is the same on every machine.
pub fn discover(input: &Path) -> Result<Vec<ClipSource>> {
    if !input.is_dir() {
        return Err(DataError::file(input, "not a folder"));
    }
    let mut paths = Vec::new();
    let mut stack = vec![input.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|e| DataError::file(&dir, format!("cannot list: {e}")))?;
        for entry in entries {
            let path = entry.map_err(|e| DataError::file(&dir, format!("cannot list: {e}")))?.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
                paths.push(path);
            }
        }
    }
    if paths.is_empty() {
        return Err(DataError::file(input, "no .bvh files found (unpack the archives there first)"));
    }
    paths.sort();
    let mut clips: Vec<ClipSource> = paths
        .into_iter()
        .map(|path| {
            let id = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            let labels = parse_bandai_name(&id);
            ClipSource { path, id, labels }
        })
        .collect();
    clips.sort_by(|a, b| a.id.cmp(&b.id));
    if let Some(pair) = clips.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(DataError::file(&pair[1].path, format!("clip name '{}' also used by {}", pair[1].id, pair[0].path.display())));
    }
    Ok(clips)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bandai_names() {
        assert_eq!(parse_bandai_name("dataset-2_walk-turn-left_elderly_013"), Some(("walk-turn-left".into(), "elderly".into())));
        assert_eq!(parse_bandai_name("dataset-1_bow_not-confident_001"), Some(("bow".into(), "not-confident".into())));
        assert_eq!(parse_bandai_name("01_01"), None);
    }

    #[test]
    fn empty_folder_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let err = discover(dir.path()).unwrap_err().to_string();
        assert!(err.contains("no .bvh files"), "{err}");
    }
}
