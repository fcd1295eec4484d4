//! Editing an existing motion through the control machinery: the frames outside kept spans
//! regenerated under a new text (temporal inpainting), or every frame's other body parts
//! regenerated around kept ones (a body-part edit, such as new arms over kept legs). The kept
//! frames and joints are targets on every joint concerned at every frame concerned, so Logits
//! Optimization holds them while the rest follows the text and joins them.

use std::ops::Range;

use maskcontrol_metrics::control::distance;
use maskcontrol_motion::{Joints, NUM_JOINTS};

use crate::control_file::{ControlInput, Target};
use crate::long::{LongRequest, Segment};
use crate::timeline::BodyPart;
use crate::{PipelineError, Result};

/// What to keep of a motion: whole frames, and body parts at every frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Keep {
    pub frames: Vec<Range<usize>>,
    pub parts: Vec<BodyPart>,
}

impl Keep {
    /// `"0:60,140:196"`: spans `[start, end)` of frames.
    pub fn parse_frames(text: &str) -> Result<Vec<Range<usize>>> {
        text.split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|span| {
                let bad = || PipelineError::Input(format!("--keep {span:?}: expected START:END in frames, such as 0:60"));
                let (a, b) = span.trim().split_once(':').ok_or_else(bad)?;
                let (a, b): (usize, usize) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                if b <= a {
                    return Err(PipelineError::Input(format!("--keep {span:?}: the end {b} is not after the start {a}")));
                }
                Ok(a..b)
            })
            .collect()
    }

    /// `"legs,spine"`: body parts by name.
    pub fn parse_parts(text: &str) -> Result<Vec<BodyPart>> {
        text.split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|name| {
                BodyPart::parse(name).ok_or_else(|| {
                    PipelineError::Input(format!(
                        "--keep-joints {name:?}: unknown body part (known: left_arm, right_arm, legs, head, spine)"
                    ))
                })
            })
            .collect()
    }

    /// Whether joint `joint` at `frame` is kept.
    pub fn keeps(&self, frame: usize, joint: usize) -> bool {
        self.frames.iter().any(|r| r.contains(&frame)) || self.parts.iter().any(|p| p.joints().contains(&joint))
    }

    /// The frames where kept and regenerated frames meet (the first frame after each change).
    pub fn seams(&self, frames: usize) -> Vec<usize> {
        let whole = |t: usize| self.frames.iter().any(|r| r.contains(&t));
        (1..frames).filter(|&t| whole(t) != whole(t - 1)).collect()
    }
}

/// The request that regenerates `motion` under `text` keeping what `keep` says: every kept
/// joint a target where it is. Refuses spans beyond the motion and a keep of everything.
pub fn edit_request(motion: &Joints, keep: &Keep, text: &str, seed: u64, origin: &str) -> Result<LongRequest> {
    let frames = motion.len();
    if let Some(r) = keep.frames.iter().find(|r| r.end > frames) {
        return Err(PipelineError::Input(format!("{origin}: --keep {}:{} goes beyond the motion's {frames} frames", r.start, r.end)));
    }
    let mut targets = Vec::new();
    for (frame, pose) in motion.frames.iter().enumerate() {
        for (joint, p) in pose.iter().enumerate() {
            if keep.keeps(frame, joint) {
                targets.push(Target { frame, joint, position: p.map(|v| v as f32) });
            }
        }
    }
    if targets.len() == frames * NUM_JOINTS {
        return Err(PipelineError::Input(format!("{origin}: --keep keeps every frame and joint: nothing to regenerate")));
    }
    if targets.is_empty() {
        return Err(PipelineError::Input(format!("{origin}: nothing kept (give --keep or --keep-joints)")));
    }
    Ok(LongRequest {
        frames,
        segments: vec![Segment { text: text.to_string(), start: 0, end: frames }],
        control: ControlInput { length: Some(frames), text: Some(text.to_string()), targets, ..ControlInput::default() },
        seed,
    })
}

/// Frames over which [`restore`] spreads a kept frame's residual into its regenerated
/// neighbours.
pub const BLEND_FRAMES: usize = 6;

/// Put the kept joints back exactly where they were (Logits Optimization leaves them within
/// a centimetre or two of dense all-joint targets) and carry each kept frame's residual into the
/// regenerated frames beside it, fading over [`BLEND_FRAMES`], so the seam does not jump.
pub fn restore(original: &Joints, edited: &mut Joints, keep: &Keep) {
    let frames = edited.len().min(original.len());
    let residual = |t: usize, j: usize| -> [f64; 3] { std::array::from_fn(|i| original.frames[t][j][i] - edited.frames[t][j][i]) };
    let whole = |t: usize| keep.frames.iter().any(|r| r.contains(&t));
    let mut shift = vec![[[0.0; 3]; NUM_JOINTS]; frames];
    for (t, row) in shift.iter_mut().enumerate().filter(|(t, _)| !whole(*t)) {
        // The nearest kept frame on either side, within the blend.
        let near = (1..=BLEND_FRAMES).find_map(|d| {
            [t.checked_sub(d), Some(t + d).filter(|x| *x < frames)].into_iter().flatten().find(|x| whole(*x)).map(|x| (x, d))
        });
        if let Some((k, d)) = near {
            let w = 1.0 - d as f64 / (BLEND_FRAMES + 1) as f64;
            for (j, s) in row.iter_mut().enumerate() {
                *s = residual(k, j).map(|r| r * w);
            }
        }
    }
    for (t, (pose, row)) in edited.frames.iter_mut().zip(&shift).enumerate() {
        for (j, (p, s)) in pose.iter_mut().zip(row).enumerate() {
            *p = match keep.keeps(t, j) {
                true => original.frames[t][j],
                false => std::array::from_fn(|i| p[i] + s[i]),
            };
        }
    }
}

/// The farthest a kept joint moved (metres).
pub fn kept_error(original: &Joints, edited: &Joints, keep: &Keep) -> f64 {
    let mut worst = 0f64;
    for (frame, (a, b)) in original.frames.iter().zip(&edited.frames).enumerate() {
        for joint in (0..NUM_JOINTS).filter(|j| keep.keeps(frame, *j)) {
            worst = worst.max(distance(a[joint], b[joint]));
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    // One kept span is a list of one range, not the range's frames.
    #![allow(clippy::single_range_in_vec_init)]
    use super::*;

    #[test]
    fn keeps_parse_and_say_what_they_keep() {
        assert_eq!(Keep::parse_frames("0:60, 140:196").unwrap(), vec![0..60, 140..196]);
        for bad in ["0-60", "60:0", "a:5", "5:"] {
            assert!(Keep::parse_frames(bad).is_err(), "{bad}");
        }
        assert_eq!(Keep::parse_parts("legs,left arm").unwrap(), vec![BodyPart::Legs, BodyPart::LeftArm]);
        assert!(Keep::parse_parts("tail").unwrap_err().to_string().contains("unknown body part"));
        let keep = Keep { frames: vec![0..60, 140..196], parts: vec![BodyPart::Legs] };
        assert!(keep.keeps(10, 21) && !keep.keeps(100, 21) && keep.keeps(100, 10));
        assert_eq!(keep.seams(196), vec![60, 140]);
    }

    #[test]
    fn an_edit_pins_exactly_the_kept_joints() {
        let motion = Joints { frames: (0..100).map(|t| [[t as f64, 1.0, 0.0]; NUM_JOINTS]).collect() };
        let keep = Keep { frames: vec![0..20], parts: vec![BodyPart::Head] };
        let r = edit_request(&motion, &keep, "waves", 1, "m.npy").unwrap();
        assert_eq!(r.control.targets.len(), 20 * NUM_JOINTS + 80 * 2);
        assert_eq!(r.frames, 100);
        let beyond = Keep { frames: vec![90..120], parts: vec![] };
        assert!(edit_request(&motion, &beyond, "x", 1, "m.npy").unwrap_err().to_string().contains("beyond the motion's 100 frames"));
        let all = Keep { frames: vec![0..100], parts: vec![] };
        assert!(edit_request(&motion, &all, "x", 1, "m.npy").unwrap_err().to_string().contains("nothing to regenerate"));
        assert_eq!(kept_error(&motion, &motion, &keep), 0.0);
    }

    #[test]
    fn restoring_puts_kept_joints_back_and_fades_the_residual_out() {
        let original = Joints { frames: (0..40).map(|_| [[0.0, 1.0, 0.0]; NUM_JOINTS]).collect() };
        let mut edited = Joints { frames: (0..40).map(|_| [[0.01, 1.0, 0.0]; NUM_JOINTS]).collect() };
        let keep = Keep { frames: vec![0..10], parts: vec![BodyPart::Head] };
        restore(&original, &mut edited, &keep);
        assert_eq!(kept_error(&original, &edited, &keep), 0.0);
        let x = |t: usize| edited.frames[t][21][0];
        assert!(x(10) < x(12) && x(12) < x(15) && (x(10 + BLEND_FRAMES) - 0.01).abs() < 1e-12, "{} {} {}", x(10), x(12), x(15));
        assert_eq!(edited.frames[30][15], [0.0, 1.0, 0.0], "the kept head at every frame");
    }
}
