//! The dataset builder: a folder of BVH clips -> a HumanML3D-layout dataset.
//!
//! Per clip: forward kinematics, the joint map onto the 22 joints, resampling to 20 fps,
//! windows of at most `max_frames` feature frames for long clips (overlapping, so that every
//! frame of real motion is kept), HumanML3D processing (uniform skeleton, floor, facing +Z,
//! features), captions, and optionally a mirrored copy. Clips are split by a stable hash of
//! their name, so the split is the same on every machine and every run, and windows and
//! mirrors always share their source clip's split.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use maskcontrol_motion::process::{process, ProcessOptions};
use maskcontrol_motion::retarget::{mirror, resample};
use maskcontrol_motion::{recover_from_ric, FeatureMoments, Features, Joints};
use rayon::prelude::*;

use crate::bandai::{discover, ClipSource, ATTRIBUTION};
use crate::bvh::Bvh;
use crate::captions::{compose, stable_hash};
use crate::fsutil::{read_text, write_text_atomic};
use crate::humanml3d::{write_captions, write_features, write_joints, write_normalizer, write_split, Caption, Split, FPS};
use crate::jointmap::JointMap;
use crate::{DataError, Result};

#[derive(Clone, Debug)]
pub struct PrepareOptions {
    pub map: JointMap,
    /// Add a left/right mirrored copy of every clip (ids prefixed with `M`).
    pub mirror: bool,
    /// Longest sample in feature frames; longer clips become overlapping windows.
    pub max_frames: usize,
    /// Step between window starts, in frames.
    pub window_stride: usize,
    pub process: ProcessOptions,
    /// Skip (and report) clips that cannot be converted instead of stopping.
    pub skip_invalid: bool,
    /// Replace an existing output folder.
    pub overwrite: bool,
    /// Divide the root and foot-contact stds of `Std.npy` by this (see
    /// `FeatureMoments::normalizer_with_bias`); MoMask's tokenizer trains with 25.
    pub feat_bias: f64,
    /// Extra copies of every train-split clip played this many times faster (1.25) or slower
    /// (0.8), ids suffixed `-s125` / `-s080`: speed augmentation. Val and test are never
    /// augmented, and `Mean.npy`/`Std.npy` come from the clips at their own speed only, so a
    /// model trained on the plain dataset normalises alike.
    pub speeds: Vec<f64>,
}

impl PrepareOptions {
    pub fn new(map: JointMap) -> Self {
        Self {
            map,
            mirror: false,
            max_frames: 196,
            window_stride: 98,
            process: ProcessOptions::default(),
            skip_invalid: false,
            overwrite: false,
            feat_bias: maskcontrol_motion::MOMASK_FEAT_BIAS,
            speeds: vec![],
        }
    }
}

/// Counts for one split.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SplitStats {
    /// Source clips (before windows and mirrors).
    pub clips: usize,
    /// Motions written (windows and mirrors counted).
    pub motions: usize,
    /// Feature frames written.
    pub frames: usize,
    pub captions: usize,
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct PrepareReport {
    pub train: SplitStats,
    pub val: SplitStats,
    pub test: SplitStats,
    /// Source clips by length at 20 fps (in feature frames).
    pub shorter_than_40: usize,
    pub from_40_to_196: usize,
    pub longer_than_196: usize,
    pub shortest: usize,
    pub longest: usize,
    /// Largest joints -> features -> joints error (m) over every motion written, with the
    /// default facing smoothing.
    pub max_round_trip_error_m: f64,
    pub skipped: Vec<(PathBuf, String)>,
}

impl PrepareReport {
    pub fn split(&self, split: Split) -> &SplitStats {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }

    fn split_mut(&mut self, split: Split) -> &mut SplitStats {
        match split {
            Split::Train => &mut self.train,
            Split::Val => &mut self.val,
            Split::Test => &mut self.test,
        }
    }
}

/// About 80 / 5 / 15 by clip.
pub fn split_of(clip_id: &str) -> Split {
    match stable_hash(clip_id) % 100 {
        0..80 => Split::Train,
        80..85 => Split::Val,
        _ => Split::Test,
    }
}

/// Start frames of evenly spaced windows of `len` feature frames, at most `stride` apart, that
/// together cover all `total` frames.
pub fn window_starts(total: usize, len: usize, stride: usize) -> Vec<usize> {
    if total <= len {
        return vec![0];
    }
    let span = total - len;
    let gaps = span.div_ceil(stride.max(1));
    (0..=gaps).map(|i| (i * span + gaps / 2) / gaps).collect()
}

/// What one source clip produced.
struct ClipResult {
    split: Split,
    frames: usize,
    ids: Vec<String>,
    written_frames: usize,
    captions: usize,
    moments: FeatureMoments,
    round_trip: f64,
}

/// Build the dataset. `progress` is called once per source clip.
pub fn prepare(input: &Path, out: &Path, options: &PrepareOptions, progress: &(dyn Fn() + Sync)) -> Result<PrepareReport> {
    if out.exists() && !options.overwrite && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(DataError::file(out, "already exists and is not empty (pass --overwrite to replace it)"));
    }
    let clips = discover(input)?;
    let staging = out.with_file_name(format!(
        ".{}.partial-{}",
        out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "dataset".into()),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&staging);
    for sub in ["new_joint_vecs", "new_joints", "texts"] {
        std::fs::create_dir_all(staging.join(sub)).map_err(|e| DataError::file(&staging, format!("cannot create: {e}")))?;
    }
    let result = build(&clips, &staging, options, progress).and_then(|report| {
        finish(input, &staging, options, &report)?;
        Ok(report)
    });
    match result {
        Ok(report) => {
            replace_dir(&staging, out)?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

fn build(clips: &[ClipSource], dir: &Path, options: &PrepareOptions, progress: &(dyn Fn() + Sync)) -> Result<PrepareReport> {
    let failed = AtomicBool::new(false);
    let results: Vec<std::result::Result<ClipResult, (PathBuf, String)>> = clips
        .par_iter()
        .map(|clip| {
            if failed.load(Ordering::Relaxed) {
                return Err((clip.path.clone(), "not converted: an earlier clip failed".into()));
            }
            let r = convert_clip(clip, dir, options).map_err(|e| (clip.path.clone(), e));
            if r.is_err() && !options.skip_invalid {
                failed.store(true, Ordering::Relaxed);
            }
            progress();
            r
        })
        .collect();

    let mut report = PrepareReport { shortest: usize::MAX, ..Default::default() };
    let mut ids: [Vec<String>; 3] = Default::default();
    let mut moments = FeatureMoments::default();
    for r in results {
        match r {
            Ok(c) => {
                let s = report.split_mut(c.split);
                s.clips += 1;
                s.motions += c.ids.len();
                s.frames += c.written_frames;
                s.captions += c.captions;
                match c.frames {
                    0..40 => report.shorter_than_40 += 1,
                    40..=196 => report.from_40_to_196 += 1,
                    _ => report.longer_than_196 += 1,
                }
                report.shortest = report.shortest.min(c.frames);
                report.longest = report.longest.max(c.frames);
                report.max_round_trip_error_m = report.max_round_trip_error_m.max(c.round_trip);
                if c.split == Split::Train {
                    moments = moments.merge(&c.moments);
                }
                ids[c.split as usize].extend(c.ids);
            }
            Err((path, problem)) if options.skip_invalid => report.skipped.push((path, problem)),
            Err((path, problem)) if !problem.starts_with("not converted") => return Err(DataError::file(path, problem)),
            Err(_) => {}
        }
    }
    if failed.load(Ordering::Relaxed) {
        return Err(DataError::Invalid("conversion stopped".into()));
    }
    if report.train.clips == 0 {
        return Err(DataError::Invalid(
            "no clip landed in the train split (for a single file, `maskcontrol motion from-bvh FILE.bvh --out DIR`)".into(),
        ));
    }
    for (split, list) in Split::ALL.iter().zip(ids.iter_mut()) {
        list.sort();
        write_split(dir, *split, list)?;
    }
    let all: Vec<String> = {
        let mut a: Vec<String> = ids.iter().flatten().cloned().collect();
        a.sort();
        a
    };
    write_text_atomic(&dir.join("all.txt"), &all.iter().map(|i| format!("{i}\n")).collect::<String>())?;
    let mut train_val: Vec<String> = ids[0].iter().chain(&ids[1]).cloned().collect();
    train_val.sort();
    write_text_atomic(&dir.join("train_val.txt"), &train_val.iter().map(|i| format!("{i}\n")).collect::<String>())?;
    let normalizer = moments.normalizer_with_bias(options.feat_bias).map_err(|e| DataError::Invalid(format!("train statistics: {e}")))?;
    write_normalizer(dir, &normalizer)?;
    Ok(report)
}

/// The in-memory part of converting a clip: parse the BVH text and map it onto the 22 joints.
/// Returns the joints at the file's rate, and that rate.
pub fn map_clip(text: &str, map: &JointMap) -> std::result::Result<(Joints, f64), String> {
    let bvh = Bvh::parse(text)?;
    Ok((map.apply(&bvh)?, bvh.fps()))
}

/// One BVH file as one motion, whole (no windows, no split): the joint map, 20 fps, HumanML3D
/// processing (start at the origin facing +Z, feet on the floor). Returns the features and the
/// joints they give back, the frame control files use.
pub fn convert_one(text: &str, map: &JointMap, options: &ProcessOptions) -> std::result::Result<(Features, Joints), String> {
    let (mapped, fps) = map_clip(text, map)?;
    let joints = resample(&mapped, fps, FPS).map_err(|e| e.to_string())?;
    if joints.len() < 2 {
        return Err(format!("only {} frame(s) at 20 fps, at least 2 needed", joints.len()));
    }
    let (features, _) = process(&joints, options).map_err(|e| e.to_string())?;
    let recovered = recover_from_ric(&features);
    Ok((features, recovered))
}

fn convert_clip(clip: &ClipSource, dir: &Path, options: &PrepareOptions) -> std::result::Result<ClipResult, String> {
    let text = std::fs::read_to_string(&clip.path).map_err(|e| format!("cannot read: {e}"))?;
    let (mapped, fps) = map_clip(&text, &options.map)?;
    let joints = resample(&mapped, fps, FPS).map_err(|e| e.to_string())?;
    if joints.len() < 2 {
        return Err(format!("only {} frame(s) at 20 fps, at least 2 needed", joints.len()));
    }
    let split = split_of(&clip.id);
    let sidecar = read_sidecar_captions(&clip.path)?;
    let mut result = ClipResult {
        split,
        frames: joints.len() - 1,
        ids: vec![],
        written_frames: 0,
        captions: 0,
        moments: FeatureMoments::default(),
        round_trip: 0.0,
    };
    // The clip at its own speed (the only one in the train statistics), then its speed copies.
    let mut motions = vec![(clip.id.clone(), joints, true)];
    if split == Split::Train {
        for &speed in &options.speeds {
            // Declaring the source rate `speed` times higher plays the same frames `speed` times faster.
            let fast = resample(&mapped, fps * speed, FPS).map_err(|e| e.to_string())?;
            if fast.len() >= 2 {
                motions.push((format!("{}-{}", clip.id, speed_tag(speed)), fast, false));
            }
        }
    }
    for (motion_id, joints, in_moments) in motions {
        let total = joints.len() - 1;
        let starts = window_starts(total, options.max_frames, options.window_stride);
        for (w, start) in starts.iter().enumerate() {
            let len = options.max_frames.min(total);
            let window = Joints { frames: joints.frames[*start..start + len + 1].to_vec() };
            let base_id = if starts.len() > 1 { format!("{motion_id}-w{w:02}") } else { motion_id.clone() };
            let variants: Vec<(String, Joints, bool)> = if options.mirror {
                let m = mirror(&window);
                vec![(base_id.clone(), window, false), (format!("M{base_id}"), m, true)]
            } else {
                vec![(base_id, window, false)]
            };
            for (id, motion, mirrored) in variants {
                let (features, canonical) = process(&motion, &options.process).map_err(|e| e.to_string())?;
                let recovered = recover_from_ric(&features);
                result.round_trip = result.round_trip.max(max_error(&recovered, &canonical));
                let captions = match (&clip.labels, &sidecar) {
                    (_, Some(lines)) => lines.clone(),
                    (Some((content, style)), None) => compose(content, style, &id, split == Split::Test, mirrored)?,
                    (None, None) => vec![],
                };
                let to_string = |e: DataError| e.to_string();
                write_features(&dir.join("new_joint_vecs").join(format!("{id}.npy")), &features).map_err(to_string)?;
                write_joints(&dir.join("new_joints").join(format!("{id}.npy")), &recovered).map_err(to_string)?;
                write_captions(&dir.join("texts").join(format!("{id}.txt")), &captions).map_err(to_string)?;
                if split == Split::Train && in_moments {
                    result.moments.add(&features);
                }
                result.written_frames += features.len();
                result.captions += captions.len();
                result.ids.push(id);
            }
        }
    }
    Ok(result)
}

/// `s125` for 1.25x: the id suffix of a speed-augmented copy (two speeds with one tag would
/// write the same files, so the CLI refuses them).
pub fn speed_tag(speed: f64) -> String {
    format!("s{:03}", (speed * 100.0).round() as u32)
}

fn max_error(a: &Joints, b: &Joints) -> f64 {
    a.frames
        .iter()
        .zip(&b.frames)
        .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| maskcontrol_motion::quat::norm(maskcontrol_motion::quat::sub(*u, *v))))
        .fold(0.0, f64::max)
}

/// Captions from `<clip>.txt` beside a BVH that has no labels in its name.
fn read_sidecar_captions(bvh: &Path) -> std::result::Result<Option<Vec<Caption>>, String> {
    let path = bvh.with_extension("txt");
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_text(&path).map_err(|e| e.to_string())?;
    let captions = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| {
            let tokens = l
                .split_whitespace()
                .map(|w| {
                    let w = w.trim_matches(|c: char| !c.is_alphanumeric()).to_ascii_lowercase();
                    crate::captions::tokens(&w).map(|t| t.join(" ")).unwrap_or(format!("{w}/X"))
                })
                .filter(|t| !t.starts_with('/'))
                .collect();
            Caption { text: l.to_string(), tokens, start: 0.0, end: 0.0 }
        })
        .collect();
    Ok(Some(captions))
}

fn finish(input: &Path, dir: &Path, options: &PrepareOptions, report: &PrepareReport) -> Result<()> {
    let mut notice = format!(
        "# Dataset prepared by `maskcontrol prepare bvh`\n\nSource: {} (joint map `{}`), {} source clips.\n\n",
        input.display(),
        options.map.name,
        report.train.clips + report.val.clips + report.test.clips
    );
    if options.map.name == "bandai-namco" {
        notice.push_str(ATTRIBUTION);
        // The data's licence travels with everything derived from it.
        write_text_atomic(&dir.join("LICENSE"), crate::bandai::LICENSE_TEXT)?;
    }
    write_text_atomic(&dir.join("NOTICE.md"), &notice)?;
    let summary = serde_json::json!({
        "format": "humanml3d",
        "fps": FPS,
        "joint_map": options.map.name,
        "mirror": options.mirror,
        "max_frames": options.max_frames,
        "window_stride": options.window_stride,
        "facing": format!("{:?}", options.process.facing),
        "foot_contact_threshold": options.process.foot_contact_threshold,
        "feat_bias": options.feat_bias,
        "speeds": options.speeds,
        "report": report,
    });
    write_text_atomic(&dir.join("prepare.json"), &serde_json::to_string_pretty(&summary).expect("json"))
}

/// Move the finished staging folder into place, replacing an old output only at the end.
fn replace_dir(staging: &Path, out: &Path) -> Result<()> {
    let old = out.with_file_name(format!(".{}.old-{}", out.file_name().unwrap_or_default().to_string_lossy(), std::process::id()));
    if out.exists() {
        std::fs::rename(out, &old).map_err(|e| DataError::file(out, format!("cannot move the old output aside: {e}")))?;
    }
    std::fs::rename(staging, out).map_err(|e| DataError::file(out, format!("cannot move the new dataset into place: {e}")))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_every_frame() {
        assert_eq!(window_starts(100, 196, 98), vec![0]);
        assert_eq!(window_starts(196, 196, 98), vec![0]);
        assert_eq!(window_starts(197, 196, 98), vec![0, 1]);
        assert_eq!(window_starts(400, 196, 98), vec![0, 68, 136, 204]);
        let starts = window_starts(1266, 196, 98);
        assert_eq!(*starts.last().unwrap() + 196, 1266);
        assert!(starts.windows(2).all(|w| w[1] - w[0] <= 98));
    }

    #[test]
    fn split_is_stable_and_roughly_80_5_15() {
        assert_eq!(split_of("dataset-2_walk_normal_001"), split_of("dataset-2_walk_normal_001"));
        let mut counts = [0usize; 3];
        for i in 0..3000 {
            counts[split_of(&format!("dataset-2_walk_normal_{i:03}")) as usize] += 1;
        }
        assert!((2250..2550).contains(&counts[0]), "{counts:?}");
        assert!((90..220).contains(&counts[1]), "{counts:?}");
        assert!((330..570).contains(&counts[2]), "{counts:?}");
    }
}
