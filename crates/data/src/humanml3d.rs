//! HumanML3D dataset folders:
//!
//! ```text
//! new_joint_vecs/<id>.npy   (frames, 263) raw features
//! new_joints/<id>.npy       (frames, 22, 3) joint positions
//! texts/<id>.txt            one `caption#tokens#start#end` line per caption
//! train.txt val.txt test.txt  clip ids, one per line
//! Mean.npy Std.npy          (263,) statistics of the train split
//! ```
//!
//! A caption with start/end tags other than 0 describes only the sub-clip between those times
//! (seconds); HumanML3D's loaders then treat that sub-clip as a sample of its own.

use std::fmt;
use std::path::{Path, PathBuf};

use maskcontrol_motion::{Features, Joints, Normalizer, FEATURE_DIM, NUM_JOINTS};

use crate::fsutil::{read_text, write_text_atomic};
use crate::{npy, DataError, Result};

/// Frames per second of every HumanML3D motion.
pub const FPS: f64 = 20.0;

/// A dataset split. With the `clap` feature it is also the command line's `--split` value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn file_name(self) -> &'static str {
        match self {
            Split::Train => "train.txt",
            Split::Val => "val.txt",
            Split::Test => "test.txt",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.file_name().trim_end_matches(".txt"))
    }
}

/// One caption line of `texts/<id>.txt`.
#[derive(Clone, Debug, PartialEq)]
pub struct Caption {
    pub text: String,
    /// `word/POS` pairs (lemmatised words, universal POS tags), as HumanML3D stores them.
    pub tokens: Vec<String>,
    /// Sub-clip start and end in seconds; both 0 for the whole clip.
    pub start: f64,
    pub end: f64,
}

impl Caption {
    pub fn parse_line(line: &str) -> std::result::Result<Self, String> {
        let parts: Vec<&str> = line.trim_end().split('#').collect();
        if parts.len() != 4 {
            return Err(format!("expected 'caption#tokens#start#end', found {} field(s)", parts.len()));
        }
        let tag = |s: &str| -> std::result::Result<f64, String> {
            let v: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a time in seconds"))?;
            // HumanML3D writes `nan` for untagged captions and reads it as 0.
            Ok(if v.is_nan() { 0.0 } else { v })
        };
        Ok(Self {
            text: parts[0].trim().to_string(),
            tokens: parts[1].split_whitespace().map(str::to_string).collect(),
            start: tag(parts[2])?,
            end: tag(parts[3])?,
        })
    }

    pub fn to_line(&self) -> String {
        format!("{}#{}#{}#{}", self.text, self.tokens.join(" "), fmt_tag(self.start), fmt_tag(self.end))
    }

    pub fn is_whole_clip(&self) -> bool {
        self.start == 0.0 && self.end == 0.0
    }
}

fn fmt_tag(t: f64) -> String {
    if t == 0.0 {
        "0.0".into()
    } else {
        format!("{t}")
    }
}

/// A HumanML3D-layout dataset on disk.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
}

impl Dataset {
    /// Open a dataset folder, checking that it has the HumanML3D layout.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        if !root.is_dir() {
            return Err(DataError::file(&root, "not a folder"));
        }
        let needed = ["new_joint_vecs", "texts"];
        let missing: Vec<&str> = needed.iter().copied().filter(|d| !root.join(d).is_dir()).collect();
        if !missing.is_empty() {
            return Err(DataError::file(
                &root,
                format!(
                    "not a HumanML3D dataset: missing {} (expected new_joint_vecs/, new_joints/, texts/, train.txt, val.txt, test.txt, Mean.npy, Std.npy)",
                    missing.iter().map(|m| format!("{m}/")).collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        Ok(Self { root })
    }

    pub fn ids(&self, split: Split) -> Result<Vec<String>> {
        let path = self.root.join(split.file_name());
        Ok(read_text(&path)?.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_string).collect())
    }

    pub fn features_path(&self, id: &str) -> PathBuf {
        self.root.join("new_joint_vecs").join(format!("{id}.npy"))
    }

    pub fn joints_path(&self, id: &str) -> PathBuf {
        self.root.join("new_joints").join(format!("{id}.npy"))
    }

    pub fn texts_path(&self, id: &str) -> PathBuf {
        self.root.join("texts").join(format!("{id}.txt"))
    }

    pub fn features(&self, id: &str) -> Result<Features> {
        read_features(&self.features_path(id))
    }

    pub fn joints(&self, id: &str) -> Result<Joints> {
        read_joints(&self.joints_path(id))
    }

    pub fn captions(&self, id: &str) -> Result<Vec<Caption>> {
        let path = self.texts_path(id);
        read_text(&path)?
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| Caption::parse_line(l).map_err(|e| DataError::file(&path, format!("line {}: {e}", i + 1))))
            .collect()
    }

    /// `Mean.npy` / `Std.npy` of this dataset.
    pub fn normalizer(&self) -> Result<Normalizer> {
        read_normalizer(&self.root.join("Mean.npy"), &self.root.join("Std.npy"))
    }
}

/// Raw features `(frames, 263)` from a `.npy` file.
pub fn read_features(path: &Path) -> Result<Features> {
    let a = npy::read(path)?;
    a.expect_trailing(path, &[FEATURE_DIM])?;
    Features::from_flat(&a.data).map_err(|e| DataError::file(path, e.to_string()))
}

/// Joint positions `(frames, 22, 3)` from a `.npy` file.
pub fn read_joints(path: &Path) -> Result<Joints> {
    let a = npy::read(path)?;
    a.expect_trailing(path, &[NUM_JOINTS, 3])?;
    Joints::from_flat(&a.data).map_err(|e| DataError::file(path, e.to_string()))
}

pub fn write_features(path: &Path, features: &Features) -> Result<()> {
    npy::write_f32(path, &[features.len(), FEATURE_DIM], &features.to_flat())
}

pub fn write_joints(path: &Path, joints: &Joints) -> Result<()> {
    npy::write_f32(path, &[joints.len(), NUM_JOINTS, 3], &joints.to_flat())
}

/// `features.npy`'s bytes.
pub fn features_npy(features: &Features) -> Vec<u8> {
    npy::encode_f32(&[features.len(), FEATURE_DIM], &features.to_flat())
}

/// `joints.npy`'s bytes.
pub fn joints_npy(joints: &Joints) -> Vec<u8> {
    npy::encode_f32(&[joints.len(), NUM_JOINTS, 3], &joints.to_flat())
}

/// Mean and std files of shape `(263,)` (or a MaskControl `moment.npy` of shape `(2, 263)`
/// passed as both).
pub fn read_normalizer(mean_path: &Path, std_path: &Path) -> Result<Normalizer> {
    let vector = |path: &Path, row: usize| -> Result<Vec<f32>> {
        let a = npy::read(path)?;
        match a.shape.as_slice() {
            [n] if *n == FEATURE_DIM => Ok(a.data),
            [2, n] if *n == FEATURE_DIM => Ok(a.data[row * FEATURE_DIM..(row + 1) * FEATURE_DIM].to_vec()),
            other => Err(DataError::file(path, format!("expected shape (263,), found {other:?}"))),
        }
    };
    let mean = vector(mean_path, 0)?;
    let std = vector(std_path, 1)?;
    Normalizer::new(mean, std).map_err(|e| DataError::file(std_path, e.to_string()))
}

pub fn write_normalizer(root: &Path, normalizer: &Normalizer) -> Result<()> {
    npy::write_f32(&root.join("Mean.npy"), &[FEATURE_DIM], &normalizer.mean)?;
    npy::write_f32(&root.join("Std.npy"), &[FEATURE_DIM], &normalizer.std)
}

pub fn write_captions(path: &Path, captions: &[Caption]) -> Result<()> {
    let text: String = captions.iter().map(|c| c.to_line() + "\n").collect();
    write_text_atomic(path, &text)
}

pub fn write_split(root: &Path, split: Split, ids: &[String]) -> Result<()> {
    let text: String = ids.iter().map(|id| format!("{id}\n")).collect();
    write_text_atomic(&root.join(split.file_name()), &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caption_lines_round_trip() {
        let line = "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0";
        let c = Caption::parse_line(line).unwrap();
        assert_eq!(c.tokens.len(), 4);
        assert!(c.is_whole_clip());
        assert_eq!(c.to_line(), line);
        let tagged = Caption::parse_line("x#x/NOUN#1.5#nan").unwrap();
        assert_eq!((tagged.start, tagged.end), (1.5, 0.0));
        assert!(Caption::parse_line("no tags here").is_err());
    }

    #[test]
    fn an_empty_folder_is_not_a_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains("not a HumanML3D dataset") && err.contains("new_joint_vecs/"), "{err}");
    }
}
