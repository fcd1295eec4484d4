//! Body-part timelines (STMC, Petrovich et al., CVPR workshops 2024; MaskControl appendix A.2):
//! several prompts, each on some body parts over a span of frames.
//!
//! A timeline file, version 1:
//! ```json
//! {"version": 1, "length": 400,
//!  "tracks": [{"text": "a person walks forward", "body_parts": ["legs", "spine"], "start": 0, "end": 400},
//!             {"text": "a person waves the right hand", "body_parts": ["right_arm"], "start": 80, "end": 200}]}
//! ```
//! `"unit": "seconds"` reads `start`, `end` and `length` in seconds (20 frames each); frames
//! otherwise. `length` defaults to the last track's end. Every frame is covered by some track,
//! no two tracks share a body part at the same frame.
//!
//! MaskControl generates a timeline zero-shot through Logits Optimization, in three steps:
//! 1. each prompt alone, without control ([`Timeline::prompt_spans`]: its span widened by the
//!    pad on both sides, as STMC extends its intervals);
//! 2. the body parts and frames no prompt claims filled by STMC's SINC heuristic
//!    ([`Timeline::assign`]): in each stretch between two track boundaries the track with the
//!    legs (else the one with the most parts) takes the whole body and the others override
//!    their own parts; the motion these assignments stitch together ([`compose`]);
//! 3. every body part's joints pinned to that stitched motion ([`Timeline::targets`]); around
//!    the frames where a part changes prompt the targets are left out ([`Pad::None`], the
//!    paper's "No Control Pad"), or the stitched motion there cross-fades from one neighbour's
//!    motion to the other's, the weight of each falling linearly across the pad ([`Pad::Merge`],
//!    "Merge Control Pad": each prompt's motion reaches into the pads, step 1); then the whole
//!    motion is generated, from a blank canvas without text as the paper does
//!    ([`FinalText::Blank`]) or under the prompts joined into one text (the default, chosen on
//!    the val timelines), the targets on one rigid skeleton ([`rigid`]).
//!
//! Why the merge cross-fades positions rather than target weights: an optimiser that meets
//! every target (L-BFGS, the polish) meets a target of weight 0.1 as exactly as one of weight 1,
//! so fading weights would leave the jump where it is.

use std::collections::BTreeMap;
use std::ops::Range;

use maskcontrol_motion::features::{FEATURE_DIM, RIC};
use maskcontrol_motion::{recover_from_ric, Features, Joints};
use serde::Deserialize;

use maskcontrol_control::OptimizationConfig;
use maskcontrol_mmm::generate::GenerationConfig;

use crate::control_file::{check_version, ControlInput, Target};
use crate::long::{median_bone_lengths, repose, LongMotion, LongRequest, Segment};
use crate::{PipelineError, Request, Result};

pub const TIMELINE_VERSION: u32 = 1;

/// Frames per second of the timeline's seconds (HumanML3D's rate).
const FPS: f64 = 20.0;

/// STMC's five body parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BodyPart {
    LeftArm,
    RightArm,
    Legs,
    Head,
    Spine,
}

/// The body parts in STMC's order.
pub const BODY_PARTS: [BodyPart; 5] = [BodyPart::LeftArm, BodyPart::RightArm, BodyPart::Legs, BodyPart::Head, BodyPart::Spine];

impl BodyPart {
    pub fn name(self) -> &'static str {
        match self {
            BodyPart::LeftArm => "left_arm",
            BodyPart::RightArm => "right_arm",
            BodyPart::Legs => "legs",
            BodyPart::Head => "head",
            BodyPart::Spine => "spine",
        }
    }

    /// A part by name, with STMC's aliases (`torso`, `neck`, `left hand`, `left leg`...);
    /// spaces, hyphens and underscores alike, case-insensitive.
    pub fn parse(name: &str) -> Option<Self> {
        let key: String = name.trim().to_lowercase().chars().map(|c| if c == ' ' || c == '-' { '_' } else { c }).collect();
        Some(match key.as_str() {
            "left_arm" | "left_hand" => BodyPart::LeftArm,
            "right_arm" | "right_hand" => BodyPart::RightArm,
            "legs" | "left_leg" | "right_leg" | "lower_body" => BodyPart::Legs,
            "head" | "neck" => BodyPart::Head,
            "spine" | "torso" => BodyPart::Spine,
            _ => return None,
        })
    }

    /// The part's joints of the 22 (STMC's mapping; the pelvis goes with the legs, which carry
    /// the trajectory).
    pub fn joints(self) -> &'static [usize] {
        match self {
            BodyPart::LeftArm => &[13, 16, 18, 20],
            BodyPart::RightArm => &[14, 17, 19, 21],
            BodyPart::Legs => &[0, 1, 2, 4, 5, 7, 8, 10, 11],
            BodyPart::Head => &[12, 15],
            BodyPart::Spine => &[3, 6, 9],
        }
    }

    /// The joints whose targets carry the part in step 3: MaskControl's STMC joints (elbow and
    /// wrist, knees and feet) with the pelvis for the legs, the head for the head, the upper
    /// spine for the spine. The others follow: pinning every joint would also pin the
    /// stitched motion's broken bones where two prompts meet in one pose.
    pub fn controlled(self) -> &'static [usize] {
        match self {
            BodyPart::LeftArm => &[18, 20],
            BodyPart::RightArm => &[19, 21],
            BodyPart::Legs => &[0, 4, 5, 10, 11],
            BodyPart::Head => &[15],
            BodyPart::Spine => &[9],
        }
    }
}

/// The part of each of the 22 joints.
pub fn part_of_joint(joint: usize) -> BodyPart {
    BODY_PARTS.into_iter().find(|p| p.joints().contains(&joint)).expect("every joint has a part")
}

/// One prompt on some body parts over frames `[start, end)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub text: String,
    pub parts: Vec<BodyPart>,
    pub start: usize,
    pub end: usize,
}

/// A parsed timeline: its length in frames and its tracks.
#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    pub length: usize,
    pub tracks: Vec<Track>,
}

/// How step 3 treats the frames around a change of prompt on a body part. Merge by default:
/// on the 100 test timelines it gave R@3 55.2 against 53.5 and transitions of 1.42 against
/// 1.93 cm (docs/results/timelines.md), as on the val ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Pad {
    /// Uncontrolled ("No Control Pad").
    None,
    /// Controlled, by a cross-fade of the neighbouring prompts' motions ("Merge Control Pad").
    #[default]
    Merge,
}

/// Which of a body part's joints carry it in step 3. Every joint by default: on the 24 val
/// timelines it gave the merge pad R@3 53.1 against 46.9, transitions 1.29 against 1.44 cm and
/// FID 0.589 against 0.624 (docs/results/timelines.md, "The pinned joints on val").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Pins {
    /// [`BodyPart::controlled`]: MaskControl's STMC joints (elbows and wrists, the pelvis, knees
    /// and feet, the head, the upper spine); the others follow.
    Key,
    /// Every joint of the part ([`BodyPart::joints`]).
    #[default]
    All,
}

impl Pins {
    pub fn joints(self, part: BodyPart) -> &'static [usize] {
        match self {
            Pins::Key => part.controlled(),
            Pins::All => part.joints(),
        }
    }

    /// The name the CLI and the reports use.
    pub fn name(self) -> &'static str {
        match self {
            Pins::Key => "key",
            Pins::All => "all",
        }
    }
}

/// The text the final pass (step 3) is generated under. Joined by default: on the 24 val
/// timelines it gave R@3 60.9 against 57.8 (merge pad) and 57.8 against 54.7 (no pad), MM-Dist
/// 1.002 against 1.008 and 1.014 against 1.041 (docs/results/timelines.md, "The final pass").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FinalText {
    /// None: the targets alone steer (the paper's blank canvas).
    Blank,
    /// Every prompt, in the order they start, joined ([`Timeline::joined_text`]).
    #[default]
    Joined,
}

impl FinalText {
    /// The name the CLI and the reports use.
    pub fn name(self) -> &'static str {
        match self {
            FinalText::Blank => "blank",
            FinalText::Joined => "joined",
        }
    }
}

/// Which track moves a body part over a stretch of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    pub track: usize,
    pub frames: Range<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrackV1 {
    text: String,
    body_parts: Vec<String>,
    start: f64,
    end: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileV1 {
    version: u32,
    #[serde(default)]
    length: Option<f64>,
    #[serde(default)]
    unit: Option<String>,
    tracks: Vec<TrackV1>,
}

fn problem(origin: &str, what: impl std::fmt::Display) -> PipelineError {
    PipelineError::Input(format!("{origin}: {what}"))
}

impl Timeline {
    /// Read a timeline file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| problem(&origin, format!("cannot read: {e}")))?;
        Self::from_json(&text, &origin)
    }

    /// Parse a version-1 timeline's text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| problem(origin, format!("invalid JSON: {e}")))?;
        check_version(&value, origin, "timeline", TIMELINE_VERSION)?;
        let file: FileV1 = serde_json::from_value(value).map_err(|e| problem(origin, format!("not a version-1 timeline: {e}")))?;
        debug_assert_eq!(file.version, TIMELINE_VERSION);
        let scale = match file.unit.as_deref() {
            None | Some("frames") => 1.0,
            Some("seconds") => FPS,
            Some(u) => return Err(problem(origin, format!("unit {u:?}: use \"frames\" or \"seconds\""))),
        };
        let frame = |v: f64, what: &str| -> Result<usize> {
            let f = v * scale;
            if !(f.is_finite() && (0.0..=1e6).contains(&f)) {
                return Err(problem(origin, format!("{what} {v} is not a time within the motion")));
            }
            if scale == 1.0 && f.fract() != 0.0 {
                return Err(problem(origin, format!("{what} {v} is not a whole frame (add \"unit\": \"seconds\" for seconds)")));
            }
            Ok(f.round() as usize)
        };
        if file.tracks.is_empty() {
            return Err(problem(origin, "no tracks"));
        }
        let mut tracks = Vec::with_capacity(file.tracks.len());
        for (k, t) in file.tracks.iter().enumerate() {
            let what = format!("track {k}");
            if t.text.trim().is_empty() {
                return Err(problem(origin, format!("{what}: empty text")));
            }
            if t.body_parts.is_empty() {
                return Err(problem(origin, format!("{what}: no body parts (known: {})", part_names())));
            }
            let mut parts = Vec::new();
            for name in &t.body_parts {
                let part = BodyPart::parse(name)
                    .ok_or_else(|| problem(origin, format!("{what}: unknown body part {name:?} (known: {})", part_names())))?;
                if !parts.contains(&part) {
                    parts.push(part);
                }
            }
            let (start, end) = (frame(t.start, &format!("{what}: start"))?, frame(t.end, &format!("{what}: end"))?);
            if end <= start {
                return Err(problem(origin, format!("{what}: ends at frame {end}, not after its start {start}")));
            }
            tracks.push(Track { text: t.text.trim().to_string(), parts, start, end });
        }
        let last = tracks.iter().map(|t| t.end).max().unwrap_or(0);
        let length = match file.length {
            Some(l) => frame(l, "length")?,
            None => last,
        };
        if let Some((k, t)) = tracks.iter().enumerate().find(|(_, t)| t.end > length) {
            return Err(problem(origin, format!("track {k} ends at frame {}, beyond the length {length}", t.end)));
        }
        let timeline = Timeline { length, tracks };
        timeline.check().map_err(|e| problem(origin, e))?;
        Ok(timeline)
    }

    /// Overlapping tracks on one body part, or frames no track covers.
    fn check(&self) -> std::result::Result<(), String> {
        for (a, ta) in self.tracks.iter().enumerate() {
            for (b, tb) in self.tracks.iter().enumerate().skip(a + 1) {
                let shared: Vec<&str> = ta.parts.iter().filter(|p| tb.parts.contains(p)).map(|p| p.name()).collect();
                if !shared.is_empty() && ta.start < tb.end && tb.start < ta.end {
                    return Err(format!(
                        "tracks {a} ({}..{}) and {b} ({}..{}) both move {} over frames {}..{}",
                        ta.start,
                        ta.end,
                        tb.start,
                        tb.end,
                        shared.join(", "),
                        ta.start.max(tb.start),
                        ta.end.min(tb.end)
                    ));
                }
            }
        }
        let mut covered = vec![false; self.length];
        for t in &self.tracks {
            covered[t.start..t.end].iter_mut().for_each(|c| *c = true);
        }
        if let Some(first) = covered.iter().position(|c| !c) {
            let end = covered[first..].iter().position(|c| *c).map_or(self.length, |n| first + n);
            return Err(format!("frames {first}..{end} are covered by no track (every frame needs one)"));
        }
        Ok(())
    }

    /// The stretches between consecutive track boundaries, each with the tracks covering it.
    fn stretches(&self) -> Vec<(Range<usize>, Vec<usize>)> {
        let mut points: Vec<usize> = self.tracks.iter().flat_map(|t| [t.start, t.end]).collect();
        points.sort_unstable();
        points.dedup();
        points
            .windows(2)
            .map(|w| {
                let covering = (0..self.tracks.len()).filter(|&i| self.tracks[i].start <= w[0] && w[1] <= self.tracks[i].end).collect();
                (w[0]..w[1], covering)
            })
            .collect()
    }

    /// STMC's SINC heuristic on one stretch: the base (the track with the legs, else the one
    /// with the most parts; ties to the earlier track, where STMC draws at random) takes the
    /// whole body, the others, from the most parts to the fewest, take their own parts over.
    fn sinc(&self, covering: &[usize]) -> BTreeMap<BodyPart, usize> {
        let parts = |i: usize| self.tracks[i].parts.len();
        let by_parts = |mut v: Vec<usize>| {
            v.sort_by_key(|&i| std::cmp::Reverse(parts(i)));
            v
        };
        let legs: Vec<usize> = covering.iter().copied().filter(|&i| self.tracks[i].parts.contains(&BodyPart::Legs)).collect();
        let base = by_parts(if legs.is_empty() { covering.to_vec() } else { legs })[0];
        let mut owner: BTreeMap<BodyPart, usize> = BODY_PARTS.iter().map(|p| (*p, base)).collect();
        for i in by_parts(covering.iter().copied().filter(|&i| i != base).collect()) {
            for p in &self.tracks[i].parts {
                owner.insert(*p, i);
            }
        }
        owner
    }

    /// Which track moves each body part when: every part's frames `[0, length)` in stretches,
    /// neighbouring stretches of the same track merged (STMC's `create_body_parts_timeline`).
    pub fn assign(&self) -> BTreeMap<BodyPart, Vec<Assignment>> {
        let mut out: BTreeMap<BodyPart, Vec<Assignment>> = BODY_PARTS.iter().map(|p| (*p, Vec::new())).collect();
        for (frames, covering) in self.stretches() {
            for (part, track) in self.sinc(&covering) {
                let list = out.get_mut(&part).expect("every part");
                match list.last_mut() {
                    Some(last) if last.track == track && last.frames.end == frames.start => last.frames.end = frames.end,
                    _ => list.push(Assignment { track, frames: frames.clone() }),
                }
            }
        }
        out
    }

    /// The prompts in the order they start, joined with "and" (one text for the whole timeline).
    pub fn joined_text(&self) -> String {
        let mut t: Vec<&Track> = self.tracks.iter().collect();
        t.sort_by_key(|t| t.start);
        t.iter().map(|t| t.text.trim_end_matches('.')).collect::<Vec<_>>().join(" and ")
    }

    /// The frames each prompt is generated over in step 1: its span widened by `pad` frames on
    /// both sides (within the motion), so that its motion reaches into the pads around it.
    pub fn prompt_spans(&self, pad: usize) -> Vec<Range<usize>> {
        self.tracks.iter().map(|t| t.start.saturating_sub(pad)..(t.end + pad).min(self.length)).collect()
    }

    /// Where each part's positions come from at `frame`: its owner, or within `pad` frames of a
    /// change of owner with [`Pad::Merge`], both neighbours with weights that fade linearly
    /// from one to the other across the pad.
    fn sources(
        &self,
        assign: &BTreeMap<BodyPart, Vec<Assignment>>,
        part: BodyPart,
        frame: usize,
        pad: usize,
        mode: Pad,
    ) -> Vec<(usize, f64)> {
        let list = &assign[&part];
        if mode == Pad::Merge && pad > 0 {
            for w in list.windows(2) {
                let change = w[1].frames.start;
                if frame + pad >= change && frame < change + pad {
                    let a = (frame + pad - change) as f64 + 0.5;
                    let alpha = a / (2 * pad) as f64;
                    return vec![(w[0].track, 1.0 - alpha), (w[1].track, alpha)];
                }
            }
        }
        let owner = list.iter().find(|a| a.frames.contains(&frame)).map(|a| a.track).expect("every frame is assigned");
        vec![(owner, 1.0)]
    }

    /// Whether `frame` is within `pad` frames of a change of prompt on `part`.
    fn in_pad(list: &[Assignment], frame: usize, pad: usize) -> bool {
        list.windows(2).any(|w| frame + pad >= w[1].frames.start && frame < w[1].frames.start + pad)
    }

    /// Step 3's control: each body part's controlled joints at every frame, where the stitched
    /// `composite` puts them; with [`Pad::None`], none within `pad` frames on either side of a
    /// change of prompt on that part (the composite there is the neighbours' cross-fade with
    /// [`Pad::Merge`], and kept).
    pub fn targets(&self, composite: &Joints, pad: usize, mode: Pad, pins: Pins) -> ControlInput {
        let mut targets = Vec::new();
        for (part, list) in self.assign() {
            for frame in 0..self.length.min(composite.len()) {
                if mode == Pad::None && Self::in_pad(&list, frame, pad) {
                    continue;
                }
                for &joint in pins.joints(part) {
                    targets.push(Target { frame, joint, position: composite.frames[frame][joint].map(|v| v as f32) });
                }
            }
        }
        targets.sort_by_key(|t| (t.frame, t.joint));
        ControlInput { length: Some(self.length), targets, ..ControlInput::default() }
    }
}

fn part_names() -> String {
    BODY_PARTS.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
}

/// The joint each part hangs off in the stitching (none for the legs, which carry the root).
const ORDER: [(BodyPart, Option<usize>); 5] = [
    (BodyPart::Legs, None),
    (BodyPart::Spine, Some(0)),
    (BodyPart::Head, Some(9)),
    (BodyPart::LeftArm, Some(9)),
    (BodyPart::RightArm, Some(9)),
];

/// Joint `j`'s root-relative position in a feature row (`ric`; the root at its height).
fn ric(row: &[f64; FEATURE_DIM], j: usize) -> [f64; 3] {
    match j {
        0 => [0.0, row[3], 0.0],
        _ => std::array::from_fn(|i| row[RIC.start + 3 * (j - 1) + i]),
    }
}

/// The part's joints in a feature row as offsets from the joint it hangs off ([`ORDER`]; the
/// legs' from the root's ground point, their `ric` positions themselves): the part's pose as
/// the stitching carries it from one track to the body of another.
fn part_offsets(row: &[f64; FEATURE_DIM], part: BodyPart) -> impl Iterator<Item = [f64; 3]> + '_ {
    let attach = ORDER.iter().find(|(p, _)| *p == part).and_then(|(_, a)| *a);
    let origin = attach.map_or([0.0; 3], |a| ric(row, a));
    part.joints().iter().map(move |&j| {
        let p = ric(row, j);
        std::array::from_fn(|i| p[i] - origin[i])
    })
}

/// Track `track`'s own feature row at timeline frame `t`, its clock shifted by `shifts[track]`
/// frames (held at its first or last frame beyond what step 1 generated).
fn own_frame<'a>(prompts: &'a [Features], spans: &[Range<usize>], shifts: &[isize], track: usize, t: usize) -> &'a [f64; FEATURE_DIM] {
    let f = &prompts[track].frames;
    let at = t as isize + shifts[track] - spans[track].start as isize;
    &f[at.clamp(0, f.len() as isize - 1) as usize]
}

/// Step 2's time alignment (as motion blending registers two clips before a cross-fade, Kovar
/// and Gleicher, SCA 2003): for each track the shift of its own motion's clock, within `pad`
/// frames either way, that brings its parts closest to the neighbours it takes them over from
/// or hands them back to, across each pad. Why: two walks cross-faded out of phase shuffle
/// their feet, and the fade adds a step of 1 / (2 pad) of the two poses' difference to every
/// frame of the pad. Each prompt spans `pad` more frames on either side than its track (step
/// 1), so a shift still shows its own motion. The tracks are aligned in the order they start,
/// each to those before it; the first keeps its clock, and a tie keeps the smaller shift.
pub fn align(timeline: &Timeline, prompts: &[Features], spans: &[Range<usize>], pad: usize) -> Vec<isize> {
    let n = timeline.tracks.len();
    let mut shifts = vec![0isize; n];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (timeline.tracks[i].start, i));
    let assign = timeline.assign();
    // Every change of owner on a part: (part, from, to, frame).
    let changes: Vec<(BodyPart, usize, usize, usize)> =
        assign.iter().flat_map(|(part, list)| list.windows(2).map(|w| (*part, w[0].track, w[1].track, w[1].frames.start))).collect();
    let mut done = vec![false; n];
    for &i in &order {
        let cost = |shift: isize| -> f64 {
            let mut trial = shifts.clone();
            trial[i] = shift;
            let mut sum = 0.0;
            for &(part, from, to, change) in &changes {
                let other = match (from == i, to == i) {
                    (true, false) => to,
                    (false, true) => from,
                    _ => continue,
                };
                if !done[other] {
                    continue;
                }
                for t in change.saturating_sub(pad)..(change + pad).min(timeline.length) {
                    let (a, b) = (own_frame(prompts, spans, &trial, i, t), own_frame(prompts, spans, &trial, other, t));
                    for (pa, pb) in part_offsets(a, part).zip(part_offsets(b, part)) {
                        sum += (0..3).map(|k| (pa[k] - pb[k]).powi(2)).sum::<f64>().sqrt();
                    }
                }
            }
            sum
        };
        let p = pad as isize;
        let mut best = (cost(0), 0isize);
        for shift in (1..=p).flat_map(|s| [-s, s]) {
            let c = cost(shift);
            if c < best.0 - 1e-12 {
                best = (c, shift);
            }
        }
        shifts[i] = best.1;
        done[i] = true;
    }
    shifts
}

/// Step 2: the motion the assignments stitch together from each prompt's own motion
/// (`prompts[i]` generated over `spans[i]`, HumanML3D features in its own frame). As STMC
/// combines features, each frame takes the root channels (trajectory and facing) and the legs'
/// root-relative positions (`ric`) from the track that moves the legs; each other part hangs
/// off the stitched body where it attaches (the spine off the pelvis, the arms and the head
/// off the upper spine) with its own track's offsets from that joint, so that every part keeps
/// its own track's bones. The frames where a part changes prompt jump; step 3 leaves them to
/// the generation. `shifts` moves each track's clock ([`align`]; zeros for the raw stitching).
pub fn compose(timeline: &Timeline, prompts: &[Features], spans: &[Range<usize>], shifts: &[isize], pad: usize, mode: Pad) -> Joints {
    let assign = timeline.assign();
    let mut features = Features { frames: Vec::with_capacity(timeline.length) };
    for t in 0..timeline.length {
        let source = |track: usize| *own_frame(prompts, spans, shifts, track, t);
        // The legs' rows (root channels and all) mixed as their sources say.
        let mut row = [0.0; FEATURE_DIM];
        for (track, w) in timeline.sources(&assign, BodyPart::Legs, t, pad, mode) {
            row.iter_mut().zip(source(track)).for_each(|(r, v)| *r += w * v);
        }
        for (part, attach) in ORDER {
            let Some(a) = attach else { continue };
            let base = ric(&row, a);
            let mut offsets = vec![[0.0; 3]; part.joints().len()];
            for (track, w) in timeline.sources(&assign, part, t, pad, mode) {
                for (o, d) in offsets.iter_mut().zip(part_offsets(&source(track), part)) {
                    (0..3).for_each(|i| o[i] += w * d[i]);
                }
            }
            for (o, &j) in offsets.iter().zip(part.joints()) {
                let at = RIC.start + 3 * (j - 1);
                (0..3).for_each(|i| row[at + i] = base[i] + o[i]);
            }
        }
        features.frames.push(row);
    }
    recover_from_ric(&features)
}

/// The stitched motion on one rigid skeleton: every bone at its median length over the motion,
/// in its own direction. Why: the stitching keeps each part's own track's bones, and the merge
/// pad's cross-fade of positions shortens a limb mid-way (a bent and a straight arm average to
/// a short one); the final pass keeps one skeleton, so targets off it cannot all be met.
pub fn rigid(joints: &Joints) -> Joints {
    let mut rigid = joints.clone();
    repose(&mut rigid.frames, &median_bone_lengths(&joints.frames));
    rigid
}

/// One timeline to generate, with any control file's targets on top and its seed.
#[derive(Clone, Debug)]
pub struct TimelineRequest {
    pub timeline: Timeline,
    pub control: Option<ControlInput>,
    pub seed: u64,
    /// Frames on either side of a change of prompt, and what happens there.
    pub pad: usize,
    pub mode: Pad,
    /// The joints that carry each part.
    pub pins: Pins,
    /// The final pass's text.
    pub final_text: FinalText,
    /// Whether step 2 aligns each prompt's clock to its neighbours' before stitching ([`align`]).
    pub align: bool,
}

/// What a timeline gave: the motion (step 3), the stitched motion of step 2 it was steered
/// towards, and each prompt's own motion of step 1 (features, in its own frame).
#[derive(Clone, Debug)]
pub struct TimelineMotion {
    pub motion: LongMotion,
    pub stitched: Joints,
    /// Where step 3's targets are: the stitched motion on one rigid skeleton ([`rigid`]).
    pub targets: Joints,
    pub prompts: Vec<Features>,
    pub spans: Vec<Range<usize>>,
    /// Each prompt's clock shift in the stitching ([`align`]; zeros without it).
    pub shifts: Vec<isize>,
}

/// The timeline's targets with a control file's on top: the file's joints replace the
/// timeline's targets of the same joints, and a pelvis in the file also takes the legs'
/// (they stand on the stitched motion's path, not the file's).
pub fn with_control(mut timeline: ControlInput, file: &ControlInput) -> ControlInput {
    let mut taken: std::collections::BTreeSet<usize> = file.targets.iter().map(|t| t.joint).collect();
    if taken.contains(&0) {
        taken.extend(BodyPart::Legs.controlled());
    }
    timeline.targets.retain(|t| !taken.contains(&t.joint));
    timeline.targets.extend(file.targets.iter().copied());
    timeline.targets.sort_by_key(|t| (t.frame, t.joint));
    timeline.obstacles = file.obstacles.clone();
    timeline.floor = file.floor;
    timeline.weights = file.weights;
    timeline
}

/// Pad frames on either side of a change of prompt (1 s in all, STMC's 0.5 s overlap doubled:
/// the model needs room to carry a walk into a stop).
pub const PAD_FRAMES: usize = 10;

impl crate::Generator {
    /// Each timeline's three steps (module documentation); all requests' prompts run as one
    /// batch, then their final passes.
    pub fn generate_timelines(
        &self,
        requests: &[TimelineRequest],
        config: &GenerationConfig,
        regularize: bool,
        optimization: &OptimizationConfig,
        progress: maskcontrol_control::Progress<'_>,
    ) -> Result<Vec<TimelineMotion>> {
        let lengths = self.lengths();
        let spans: Vec<Vec<Range<usize>>> = requests.iter().map(|r| r.timeline.prompt_spans(r.pad)).collect();
        // Step 1: every prompt alone, those of one canvas in one batch, longer ones in windows.
        let (mut short, mut long) = (Vec::new(), Vec::new());
        for (k, r) in requests.iter().enumerate() {
            for (i, (track, span)) in r.timeline.tracks.iter().zip(&spans[k]).enumerate() {
                let seed = r.seed.wrapping_add(1 + i as u64);
                match span.len() <= lengths.max_frames {
                    true => {
                        let frames = span.len().max(lengths.min_frames).div_ceil(lengths.multiple) * lengths.multiple;
                        short.push(((k, i), Request { text: track.text.clone(), frames, seed }));
                    }
                    false => long.push((
                        (k, i),
                        LongRequest {
                            frames: span.len(),
                            segments: vec![Segment { text: track.text.clone(), start: 0, end: span.len() }],
                            control: ControlInput::default(),
                            seed,
                        },
                    )),
                }
            }
        }
        let mut prompts: BTreeMap<(usize, usize), Features> = BTreeMap::new();
        let batch: Vec<Request> = short.iter().map(|(_, r)| r.clone()).collect();
        let decoded = self.generate(&batch, config)?;
        // The body stage plants their feet, so the stitched motion's legs do not skate.
        let settled = match optimization.body.is_on() {
            true => self.settle(&decoded, &optimization.body, &mut *progress)?.into_iter().map(|(f, _)| f).collect(),
            false => decoded,
        };
        for ((key, _), f) in short.iter().zip(settled) {
            prompts.insert(*key, f);
        }
        let batch: Vec<LongRequest> = long.iter().map(|(_, r)| r.clone()).collect();
        for ((key, _), m) in long.iter().zip(self.generate_long(&batch, config, false, optimization, &mut *progress)?) {
            prompts.insert(*key, m.features);
        }
        // Steps 2 and 3.
        let mut finals = Vec::with_capacity(requests.len());
        let mut stitched = Vec::with_capacity(requests.len());
        for (k, r) in requests.iter().enumerate() {
            let own: Vec<Features> = (0..r.timeline.tracks.len()).map(|i| prompts[&(k, i)].clone()).collect();
            let shifts = match r.align {
                true => align(&r.timeline, &own, &spans[k], r.pad),
                false => vec![0; own.len()],
            };
            let composite = compose(&r.timeline, &own, &spans[k], &shifts, r.pad, r.mode);
            let steered = rigid(&composite);
            let control = r.timeline.targets(&steered, r.pad, r.mode, r.pins);
            let control = match &r.control {
                Some(file) => with_control(control, file),
                None => control,
            };
            let segments = match r.final_text {
                FinalText::Blank => vec![],
                FinalText::Joined => vec![Segment { text: r.timeline.joined_text(), start: 0, end: r.timeline.length }],
            };
            finals.push(LongRequest { frames: r.timeline.length, segments, control, seed: r.seed });
            stitched.push((composite, steered, shifts));
        }
        let motions = self.generate_long(&finals, config, regularize, optimization, &mut *progress)?;
        Ok(motions
            .into_iter()
            .zip(stitched)
            .zip(spans)
            .enumerate()
            .map(|(k, ((motion, (stitched, targets, shifts)), spans))| TimelineMotion {
                motion,
                stitched,
                targets,
                shifts,
                prompts: (0..requests[k].timeline.tracks.len()).map(|i| prompts[&(k, i)].clone()).collect(),
                spans,
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maskcontrol_motion::NUM_JOINTS;

    fn parse(text: &str) -> Result<Timeline> {
        Timeline::from_json(text, "t.json")
    }

    fn err(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    const WALK_AND_WAVE: &str = r#"{"version": 1, "length": 400, "tracks": [
        {"text": "a person walks forward", "body_parts": ["legs", "spine"], "start": 0, "end": 400},
        {"text": "a person waves the right hand", "body_parts": ["right arm"], "start": 80, "end": 200}]}"#;

    #[test]
    fn every_joint_has_one_part_and_its_controlled_joints_are_its_own() {
        let mut seen = [0; NUM_JOINTS];
        for p in BODY_PARTS {
            p.joints().iter().for_each(|j| seen[*j] += 1);
            assert!(p.controlled().iter().all(|j| p.joints().contains(j)), "{}", p.name());
            assert_eq!(BodyPart::parse(p.name()), Some(p));
        }
        assert_eq!(seen, [1; NUM_JOINTS]);
        assert_eq!(BodyPart::parse("Left Hand"), Some(BodyPart::LeftArm));
        assert_eq!(BodyPart::parse("torso"), Some(BodyPart::Spine));
    }

    #[test]
    fn the_example_reads_and_the_sinc_heuristic_fills_the_body() {
        let t = parse(WALK_AND_WAVE).unwrap();
        assert_eq!(t.length, 400);
        assert_eq!(t.tracks[1].parts, vec![BodyPart::RightArm]);
        let a = t.assign();
        // The walk takes the whole body, the wave overrides the right arm over its span.
        assert_eq!(a[&BodyPart::Legs], vec![Assignment { track: 0, frames: 0..400 }]);
        assert_eq!(a[&BodyPart::Head], vec![Assignment { track: 0, frames: 0..400 }]);
        assert_eq!(
            a[&BodyPart::RightArm],
            vec![
                Assignment { track: 0, frames: 0..80 },
                Assignment { track: 1, frames: 80..200 },
                Assignment { track: 0, frames: 200..400 }
            ]
        );
    }

    #[test]
    fn without_legs_the_track_with_most_parts_is_the_base() {
        let t = parse(
            r#"{"version": 1, "tracks": [
            {"text": "a person claps", "body_parts": ["left_arm", "right_arm"], "start": 0, "end": 100},
            {"text": "a person nods", "body_parts": ["head"], "start": 0, "end": 100}]}"#,
        )
        .unwrap();
        let a = t.assign();
        assert_eq!(a[&BodyPart::Legs][0].track, 0);
        assert_eq!(a[&BodyPart::Head][0].track, 1);
    }

    /// The README and docs/timelines.md run these.
    #[test]
    fn every_example_timeline_reads() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/timeline");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                let t = Timeline::read(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(t.tracks.len() >= 2, "{}", path.display());
                n += 1;
            }
        }
        assert!(n >= 3, "the examples: {n}");
    }

    #[test]
    fn seconds_are_twenty_frames() {
        let t =
            parse(r#"{"version": 1, "unit": "seconds", "tracks": [{"text": "walks", "body_parts": ["legs"], "start": 0, "end": 6.5}]}"#)
                .unwrap();
        assert_eq!((t.length, t.tracks[0].end), (130, 130));
    }

    #[test]
    fn bad_timelines_are_refused_naming_the_file_and_the_problem() {
        let cases = [
            (r#"{"version": 2, "tracks": []}"#, "version 2"),
            (r#"{"tracks": []}"#, "no \"version\""),
            (r#"{"version": 1, "tracks": []}"#, "no tracks"),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["tail"], "start": 0, "end": 50}]}"#, "unknown body part \"tail\""),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": [], "start": 0, "end": 50}]}"#, "no body parts"),
            (r#"{"version": 1, "tracks": [{"text": " ", "body_parts": ["legs"], "start": 0, "end": 50}]}"#, "empty text"),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 50, "end": 50}]}"#, "not after its start"),
            (
                r#"{"version": 1, "length": 40, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50}]}"#,
                "beyond the length 40",
            ),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0.5, "end": 50}]}"#, "not a whole frame"),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": -1, "end": 50}]}"#, "not a time"),
            (
                r#"{"version": 1, "unit": "hours", "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50}]}"#,
                "unit \"hours\"",
            ),
            (
                r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50},
                {"text": "y", "body_parts": ["legs", "head"], "start": 40, "end": 90}]}"#,
                "tracks 0 (0..50) and 1 (40..90) both move legs over frames 40..50",
            ),
            (
                r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50},
                {"text": "y", "body_parts": ["legs"], "start": 60, "end": 90}]}"#,
                "frames 50..60 are covered by no track",
            ),
            (r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50, "speed": 2}]}"#, "unknown field"),
            ("not json", "invalid JSON"),
        ];
        for (text, needle) in cases {
            let e = err(text);
            assert!(e.starts_with("t.json: ") && e.contains(needle), "{needle}: {e}");
        }
    }

    /// A motion whose joint `j` sits `j * (track + 1)` along x from the root: which track a
    /// composed joint's offset came from can be read off its position.
    fn tagged(track: usize, frames: usize) -> Features {
        let mut f = Features { frames: vec![[0.0; maskcontrol_motion::FEATURE_DIM]; frames] };
        for row in f.frames.iter_mut() {
            row[3] = 0.9 + track as f64;
            for j in 1..NUM_JOINTS {
                row[RIC.start + 3 * (j - 1)] = (j * (track + 1)) as f64;
            }
        }
        f
    }

    #[test]
    fn the_composite_hangs_each_part_from_its_track_off_the_stitched_body() {
        let t = parse(WALK_AND_WAVE).unwrap();
        let spans = t.prompt_spans(10);
        assert_eq!(spans, vec![0..400, 70..210]);
        let prompts = vec![tagged(0, 400), tagged(1, 140)];
        let joints = compose(&t, &prompts, &spans, &[0, 0], 5, Pad::None);
        assert_eq!(joints.len(), 400);
        let x = |frame: usize, joint: usize| joints.frames[frame][joint][0];
        assert_eq!(x(100, 21), 9.0 + 2.0 * (21.0 - 9.0), "the right wrist: the walk's spine3 plus the wave's offset from it");
        assert_eq!(x(100, 20), 20.0, "the left wrist from the walk");
        assert_eq!(x(50, 21), 21.0, "the right wrist from the walk before the wave");
        assert_eq!(joints.frames[100][0][1], 0.9, "the root from the walk");
    }

    #[test]
    fn alignment_puts_a_walk_in_step_with_the_one_before_it() {
        let t = parse(
            r#"{"version": 1, "length": 200, "tracks": [
            {"text": "a person walks", "body_parts": ["legs"], "start": 0, "end": 100},
            {"text": "a person runs", "body_parts": ["legs"], "start": 100, "end": 200}]}"#,
        )
        .unwrap();
        let spans = t.prompt_spans(10);
        assert_eq!(spans, vec![0..110, 90..200]);
        // A left knee swinging with a 20-frame period, the second prompt's 3 frames ahead of
        // the first's at its own frame 0 (timeline frame 90): in step at a shift of 7 frames.
        let swing = |phase: f64, frames: usize| {
            let mut f = Features { frames: vec![[0.0; maskcontrol_motion::FEATURE_DIM]; frames] };
            for (i, row) in f.frames.iter_mut().enumerate() {
                row[RIC.start + 3 * (4 - 1) + 2] = (std::f64::consts::TAU * (i as f64 + phase) / 20.0).sin();
            }
            f
        };
        let prompts = vec![swing(0.0, 110), swing(3.0, 110)];
        assert_eq!(align(&t, &prompts, &spans, 10), vec![0, 7]);
        let knee = |shifts: &[isize], frame: usize| compose(&t, &prompts, &spans, shifts, 10, Pad::Merge).frames[frame][4];
        let (raw, aligned) = ((90..110).map(|f| knee(&[0, 0], f)), (90..110).map(|f| knee(&[0, 7], f)));
        let swing_of = |p: [f64; 3]| p[2];
        let worst = |v: Vec<f64>| {
            v.iter().zip((90..110).map(|f| (std::f64::consts::TAU * f as f64 / 20.0).sin())).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
        };
        assert!(worst(aligned.map(swing_of).collect()) < 1e-9, "in step, the fade leaves the swing as it is");
        assert!(worst(raw.map(swing_of).collect()) > 0.1, "out of step, the fade shrinks it");
        assert_eq!(align(&t, &[swing(0.0, 110), swing(10.0, 110)], &spans, 10)[1], 0, "already in step: no shift");
    }

    #[test]
    fn pads_leave_out_or_cross_fade_the_frames_around_a_change() {
        let t = parse(WALK_AND_WAVE).unwrap();
        let prompts = vec![tagged(0, 400), tagged(1, 140)];
        let spans = t.prompt_spans(5);
        let none = t.targets(&compose(&t, &prompts, &spans, &[0, 0], 5, Pad::None), 5, Pad::None, Pins::Key);
        let on = |c: &ControlInput, frame: usize, joint: usize| c.targets.iter().any(|x| x.frame == frame && x.joint == joint);
        assert!(on(&none, 74, 21) && !on(&none, 75, 21) && !on(&none, 84, 21) && on(&none, 85, 21));
        assert!(on(&none, 80, 20), "the left arm does not change there");
        assert!(!on(&none, 80, 12), "the neck is not a controlled joint");
        let merged = compose(&t, &prompts, &spans, &[0, 0], 5, Pad::Merge);
        let merge = t.targets(&merged, 5, Pad::Merge, Pins::Key);
        assert_eq!(merge.targets.len(), none.targets.len() + 2 * 10 * 2, "two changes, ten pad frames, two joints");
        // The right wrist's offset goes from the walk's 21 - 9 to the wave's 2 * (21 - 9) across the pad.
        let x = |frame: usize| merged.frames[frame][21][0] - merged.frames[frame][9][0];
        assert_eq!(x(74), 12.0);
        assert!(x(75) > 12.0 && x(75) < x(79) && x(79) < x(80) && x(84) < 24.0, "{} {} {} {}", x(75), x(79), x(80), x(84));
        assert_eq!(x(85), 24.0);
        assert!((x(79) + x(80) - 36.0).abs() < 1e-9, "symmetric about the change");
    }
}
