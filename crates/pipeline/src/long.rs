//! Motions longer than one canvas (196 frames): overlapping windows, each after the first pinned
//! to its predecessor over the overlap (every joint, every frame), so the result is one
//! continuous motion of any length.
//!
//! A window is generated in its own canonical frame, as the models were trained: its first
//! frame's pelvis above the origin and facing +Z. Where it starts, the motion so far gives a
//! ground-plane placement (the pelvis's x, z and the facing yaw, HumanML3D's hips-and-shoulders
//! rule); the window's targets are moved into its frame, the window is generated, and its
//! joints are moved back. Over the overlap the two windows are cross-faded; with the pins met
//! (Logits Optimization) they agree there to the optimisation's tolerance.

use std::ops::Range;

use maskcontrol_control::{OptimizationConfig, Sphere};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::retarget::{bone_lengths, facing_direction, with_bone_lengths};
use maskcontrol_motion::{features_in_place, Features, Joints, Pose, NUM_JOINTS};

use crate::control_file::{ControlInput, Target};
use crate::lengths::LengthRule;
use crate::report::{ControlReport, Iterations, Run, Seconds};
use crate::{Generator, PipelineError, Request, Result};

/// Frames two neighbouring windows share (2 s): long enough to carry the walk's phase and
/// the body's momentum into the next window.
pub const OVERLAP: usize = 40;

/// A text over a span of frames `[start, end)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub text: String,
    pub start: usize,
    pub end: usize,
}

/// One motion of any length: texts over spans (none: text-free, the targets alone steer) and
/// targets anywhere in it (frames of the whole motion).
#[derive(Clone, Debug)]
pub struct LongRequest {
    pub frames: usize,
    pub segments: Vec<Segment>,
    pub control: ControlInput,
    pub seed: u64,
}

/// A long motion: its joints (in the control input's frame), features (from the joints), the
/// windows it was generated in and each window's report.
#[derive(Clone, Debug)]
pub struct LongMotion {
    pub joints: Joints,
    pub features: Features,
    pub windows: Vec<Range<usize>>,
    pub window_reports: Vec<ControlReport>,
    /// The request's targets against the whole motion.
    pub report: ControlReport,
}

/// The windows covering `frames` frames, none of whose new frames (those after the overlap
/// with the window before) crosses a cut: a sequence of prompts gets windows of its own spans.
/// The first window holds up to a canvas of new frames, the others up to a canvas less the
/// overlap; each window reaches back over the overlap, further where a legal length needs it.
/// A window may run past the motion's end only when the motion is shorter than the shortest
/// length (the caller crops).
pub fn plan_windows(frames: usize, cuts: &[usize], lengths: &LengthRule, overlap: usize) -> Vec<Range<usize>> {
    let legal = |n: usize| n.max(lengths.min_frames).div_ceil(lengths.multiple) * lengths.multiple;
    let mut points: Vec<usize> = cuts.iter().copied().filter(|c| *c > 0 && *c < frames).collect();
    points.push(frames);
    points.sort_unstable();
    points.dedup();
    let mut windows = Vec::new();
    let mut a = 0;
    for b in points {
        // A short first window can already reach past the next cut.
        a = a.max(windows.last().map_or(0, |w: &Range<usize>| w.end));
        while a < b {
            let room = if a == 0 { lengths.max_frames } else { lengths.max_frames - overlap };
            let end = b.min(a + room);
            let len = legal(end - a.saturating_sub(overlap));
            windows.push(if end >= len { end - len..end } else { 0..len });
            a = windows.last().map_or(end, |w| w.end);
        }
    }
    windows
}

/// A rigid ground-plane move: rotate about Y by `yaw` (radians, +Z towards +X), then shift by
/// `offset` (x, z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub yaw: f64,
    pub offset: [f64; 2],
}

impl Placement {
    pub const IDENTITY: Self = Self { yaw: 0.0, offset: [0.0; 2] };

    /// Where `pose` stands: its pelvis on the ground plane and its facing (HumanML3D's
    /// `cross(up, (r_hip - l_hip) + (r_shoulder - l_shoulder))`).
    pub fn of(pose: &Pose) -> Self {
        let forward = facing_direction(pose);
        // A pose with no horizontal facing (hips and shoulders on one vertical) keeps +Z.
        let yaw = if forward.iter().all(|v| v.is_finite()) { forward[0].atan2(forward[2]) } else { 0.0 };
        Self { yaw, offset: [pose[0][0], pose[0][2]] }
    }

    /// A point of the placed frame in the world.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.yaw.sin_cos();
        [p[0] * c + p[2] * s + self.offset[0], p[1], -p[0] * s + p[2] * c + self.offset[1]]
    }

    /// A world point in the placed frame.
    pub fn invert(&self, p: [f64; 3]) -> [f64; 3] {
        let (x, z) = (p[0] - self.offset[0], p[2] - self.offset[1]);
        let (s, c) = self.yaw.sin_cos();
        [x * c - z * s, p[1], x * s + z * c]
    }

    fn invert_f32(&self, p: [f32; 3]) -> [f32; 3] {
        self.invert(p.map(f64::from)).map(|v| v as f32)
    }
}

/// Where the first window stands: the pose the control pins at frame 0 when it pins the
/// pelvis, hips and shoulders there (an edited motion's kept start, facing anywhere), else the
/// canonical start (a frame-0 pelvis target alone still moves it, [`ControlInput::start_offset`]).
fn first_placement(control: &ControlInput) -> Placement {
    const FACING: [usize; 5] = [0, 1, 2, 16, 17];
    let mut pose = [[0.0; 3]; NUM_JOINTS];
    let mut found = 0;
    for t in control.targets.iter().filter(|t| t.frame == 0 && FACING.contains(&t.joint)) {
        pose[t.joint] = t.position.map(f64::from);
        found += 1;
    }
    if found == FACING.len() {
        Placement::of(&pose)
    } else {
        Placement::IDENTITY
    }
}

/// The text of a window: the segment covering most of its new frames (`""` where none does).
fn window_text(segments: &[Segment], new: Range<usize>) -> String {
    let covered = |s: &Segment| s.end.min(new.end).saturating_sub(s.start.max(new.start));
    segments.iter().filter(|s| covered(s) > 0).max_by_key(|s| covered(s)).map(|s| s.text.clone()).unwrap_or_default()
}

/// The control of one window: the request's targets and obstacles inside it, moved into the
/// window's frame, and (after the first window) every joint of the motion so far over the
/// overlap, pinned.
fn window_control(request: &LongRequest, window: &Range<usize>, placement: &Placement, pinned: &[Pose]) -> ControlInput {
    let c = &request.control;
    let mut targets: std::collections::BTreeMap<(usize, usize), [f32; 3]> = c
        .targets
        .iter()
        .filter(|t| window.contains(&t.frame))
        .map(|t| ((t.frame - window.start, t.joint), placement.invert_f32(t.position)))
        .collect();
    for (k, pose) in pinned.iter().enumerate() {
        for (j, p) in pose.iter().enumerate() {
            targets.insert((k, j), placement.invert(*p).map(|v| v as f32));
        }
    }
    ControlInput {
        length: Some(window.len()),
        text: None,
        targets: targets.into_iter().map(|((frame, joint), position)| Target { frame, joint, position }).collect(),
        obstacles: c.obstacles.iter().map(|o| Sphere { center: placement.invert_f32(o.center), ..o.clone() }).collect(),
        floor: c.floor,
        weights: c.weights,
    }
}

impl LongRequest {
    /// Where one segment's text hands over to the next.
    fn cuts(&self) -> Vec<usize> {
        self.segments.iter().flat_map(|s| [s.start, s.end]).collect()
    }
}

impl Generator {
    /// One motion per request, of any length: windows of one canvas, the later ones pinned to
    /// the motion so far over [`OVERLAP`] frames. The windows of all requests at the same
    /// position run as one batch. Pins are only followed under Logits Optimization, so an
    /// `optimization` that is off is refused for a request of more than one window.
    pub fn generate_long(
        &self,
        requests: &[LongRequest],
        config: &GenerationConfig,
        regularize: bool,
        optimization: &OptimizationConfig,
        progress: maskcontrol_control::Progress<'_>,
    ) -> Result<Vec<LongMotion>> {
        let lengths = self.lengths();
        let plans: Vec<Vec<Range<usize>>> = requests.iter().map(|r| plan_windows(r.frames, &r.cuts(), &lengths, OVERLAP)).collect();
        for (r, plan) in requests.iter().zip(&plans) {
            if r.frames < lengths.min_frames {
                return Err(PipelineError::Input(format!("{} frames: a motion has at least {}", r.frames, lengths.min_frames)));
            }
            if plan.len() > 1 && optimization.is_off() {
                return Err(PipelineError::Input(format!(
                    "{} frames take {} windows, and only Logits Optimization holds a window to the one before: use a --preset other than off",
                    r.frames,
                    plan.len()
                )));
            }
            r.control.check_length(r.frames, "the control")?;
        }
        let mut motions: Vec<Vec<Pose>> = vec![Vec::new(); requests.len()];
        let mut reports: Vec<Vec<ControlReport>> = vec![Vec::new(); requests.len()];
        let mut bones = vec![[0.0; NUM_JOINTS]; requests.len()];
        let most = plans.iter().map(Vec::len).max().unwrap_or(0);
        for w in 0..most {
            let active: Vec<usize> = (0..requests.len()).filter(|k| plans[*k].len() > w).collect();
            let mut batch = Vec::with_capacity(active.len());
            let mut controls = Vec::with_capacity(active.len());
            let mut placements = Vec::with_capacity(active.len());
            for &k in &active {
                let window = plans[k][w].clone();
                let so_far = &motions[k];
                let placement = if w == 0 { first_placement(&requests[k].control) } else { Placement::of(&so_far[window.start]) };
                let pinned = if w == 0 { &[][..] } else { &so_far[window.start..] };
                let new = window.start + pinned.len()..window.end;
                let text = window_text(&requests[k].segments, new);
                batch.push(Request { text, frames: window.len(), seed: requests[k].seed.wrapping_add(7919 * w as u64) });
                controls.push(window_control(&requests[k], &window, &placement, pinned));
                placements.push(placement);
            }
            let out = self.generate_controlled(&batch, &controls, config, regularize, optimization, &mut *progress)?;
            for ((&k, placement), m) in active.iter().zip(&placements).zip(out) {
                let window = plans[k][w].clone();
                let mut placed: Vec<Pose> = m.joints.frames.iter().map(|pose| pose.map(|p| placement.apply(p))).collect();
                // Each window's body stage makes it rigid at its own bone lengths; the whole
                // motion keeps the first window's.
                match w {
                    0 => bones[k] = median_bone_lengths(&placed),
                    _ => repose(&mut placed, &bones[k]),
                }
                stitch(&mut motions[k], window.start, &placed);
                reports[k].push(m.report);
            }
        }
        let mut out = Vec::with_capacity(requests.len());
        for (((r, mut frames), plan), window_reports) in requests.iter().zip(motions).zip(plans).zip(reports) {
            frames.truncate(r.frames);
            let joints = Joints { frames };
            let features = features_in_place(&joints).map_err(|e| PipelineError::Model(format!("the long motion's features: {e}")))?;
            let report = whole_report(r, &joints, optimization, regularize, &window_reports);
            out.push(LongMotion { joints, features, windows: plan, window_reports, report });
        }
        Ok(out)
    }
}

/// Each bone's median length over `frames` (the upper median; 0 for the root).
pub fn median_bone_lengths(frames: &[Pose]) -> [f64; NUM_JOINTS] {
    let per_frame: Vec<[f64; NUM_JOINTS]> = frames.iter().map(bone_lengths).collect();
    std::array::from_fn(|j| {
        let mut v: Vec<f64> = per_frame.iter().map(|l| l[j]).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    })
}

/// Every pose of `frames` re-posed on the bones `lengths`, each bone in its own direction (a
/// pose with a zero-length bone stays as it is).
pub fn repose(frames: &mut [Pose], lengths: &[f64; NUM_JOINTS]) {
    frames.iter_mut().for_each(|pose| *pose = with_bone_lengths(pose, lengths).unwrap_or(*pose));
}

/// Append `window` (placed in the world) to `motion` at frame `start`: over the frames both
/// have, a linear cross-fade from the motion so far to the window.
pub fn stitch(motion: &mut Vec<Pose>, start: usize, window: &[Pose]) {
    let shared = motion.len().saturating_sub(start).min(window.len());
    for (k, new) in window.iter().enumerate().take(shared) {
        let a = (k + 1) as f64 / (shared + 1) as f64;
        let old = &mut motion[start + k];
        for (o, n) in old.iter_mut().zip(new) {
            *o = std::array::from_fn(|i| (1.0 - a) * o[i] + a * n[i]);
        }
    }
    motion.truncate(start + shared);
    motion.extend_from_slice(&window[shared..]);
}

/// The request's own targets against the whole motion; iterations and seconds summed over the
/// windows.
fn whole_report(
    request: &LongRequest,
    joints: &Joints,
    optimization: &OptimizationConfig,
    regularized: bool,
    windows: &[ControlReport],
) -> ControlReport {
    let sum = |f: fn(&ControlReport) -> f64| windows.iter().map(f).sum::<f64>();
    let count = |f: fn(&ControlReport) -> usize| windows.iter().map(f).sum::<usize>();
    let text: Vec<&str> = request.segments.iter().map(|s| s.text.as_str()).collect();
    let run = Run {
        text: text.join(" / "),
        frames: request.frames,
        seed: request.seed,
        regularized,
        terms: Default::default(),
        iterations: Iterations {
            per_step: vec![],
            final_latent: count(|r| r.iterations.final_latent),
            polish: count(|r| r.iterations.polish),
            body: count(|r| r.iterations.body),
            total: count(|r| r.iterations.total),
        },
        seconds: Seconds {
            generation: sum(|r| r.seconds.generation),
            step_optimization: sum(|r| r.seconds.step_optimization),
            final_optimization: sum(|r| r.seconds.final_optimization),
            polish: sum(|r| r.seconds.polish),
            body: sum(|r| r.seconds.body),
            total: sum(|r| r.seconds.total),
        },
    };
    ControlReport::new(&request.control, joints, optimization, run)
}

/// `n` equal spans over `frames` frames, one per text.
pub fn equal_segments(texts: &[String], frames: usize) -> Vec<Segment> {
    let n = texts.len().max(1);
    texts.iter().enumerate().map(|(i, t)| Segment { text: t.clone(), start: i * frames / n, end: (i + 1) * frames / n }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use maskcontrol_metrics::control::distance;
    use maskcontrol_motion::skeleton::PARENTS;

    #[test]
    fn windows_cover_any_length_with_the_overlap() {
        let rule = LengthRule::humanml3d(4);
        assert_eq!(plan_windows(120, &[], &rule, OVERLAP), vec![0..120]);
        assert_eq!(plan_windows(30, &[], &rule, OVERLAP), vec![0..40], "rounded up to the shortest, cropped later");
        assert_eq!(plan_windows(121, &[], &rule, OVERLAP), vec![0..124]);
        for (frames, cuts) in [
            (197, vec![]),
            (200, vec![]),
            (353, vec![]),
            (400, vec![]),
            (1200, vec![]),
            (1201, vec![]),
            (300, vec![100, 200]),
            (600, vec![20, 30, 590]),
        ] {
            let plan = plan_windows(frames, &cuts, &rule, OVERLAP);
            assert_eq!(plan[0].start, 0);
            assert_eq!(plan.last().unwrap().end, frames, "{frames}: {plan:?}");
            for w in &plan {
                assert!(rule.is_legal(w.len()), "{frames}: {w:?}");
            }
            for pair in plan.windows(2) {
                assert!(pair[0].end >= pair[1].start + OVERLAP, "{frames}: at least the overlap shared: {plan:?}");
                assert!(pair[1].end > pair[0].end);
            }
            // No window's new frames cross a cut (but a shortest window may have to).
            let mut so_far = 0;
            for w in &plan {
                let crosses = cuts.iter().any(|c| *c > so_far && *c < w.end);
                assert!(!crosses || w.len() == rule.min_frames, "{frames} {cuts:?}: {plan:?}");
                so_far = so_far.max(w.end);
            }
        }
        assert_eq!(plan_windows(1200, &[], &rule, OVERLAP).len(), 8);
        assert_eq!(plan_windows(300, &[100, 200], &rule, OVERLAP), vec![0..100, 60..200, 160..300]);
    }

    #[test]
    fn a_placement_moves_there_and_back() {
        let mut pose = [[0.0; 3]; NUM_JOINTS];
        // Facing +X: the left side is -Z.
        pose[0] = [2.0, 0.9, -1.0];
        pose[1] = [2.0, 0.9, -1.1];
        pose[2] = [2.0, 0.9, -0.9];
        pose[16] = [2.0, 1.4, -1.2];
        pose[17] = [2.0, 1.4, -0.8];
        let p = Placement::of(&pose);
        assert!((p.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{}", p.yaw);
        assert_eq!(p.offset, [2.0, -1.0]);
        let ahead = p.apply([0.0, 1.0, 1.0]);
        assert!((ahead[0] - 3.0).abs() < 1e-9 && (ahead[2] + 1.0).abs() < 1e-9, "+Z of the placed frame is its facing: {ahead:?}");
        let back = p.invert(p.apply([0.3, 1.2, -0.7]));
        assert!((back[0] - 0.3).abs() < 1e-12 && (back[2] + 0.7).abs() < 1e-12);
        let local = p.invert(pose[0]);
        assert!(local[0].abs() < 1e-12 && local[2].abs() < 1e-12, "the pelvis is at the placed origin");
    }

    #[test]
    fn bones_take_the_given_lengths_and_keep_their_directions() {
        let mut pose = [[0.0; 3]; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            let parent = PARENTS[j] as usize;
            pose[j] = [pose[parent][0] + 0.1 * j as f64, pose[parent][1] - 0.05, pose[parent][2]];
        }
        let lengths: [f64; NUM_JOINTS] = std::array::from_fn(|j| if j == 0 { 0.0 } else { 0.2 });
        let out = with_bone_lengths(&pose, &lengths).unwrap();
        assert_eq!(out[0], pose[0]);
        for j in 1..NUM_JOINTS {
            let parent = PARENTS[j] as usize;
            assert!((distance(out[j], out[parent]) - 0.2).abs() < 1e-12);
            let (a, b) = (
                std::array::from_fn::<f64, 3, _>(|i| out[j][i] - out[parent][i]),
                std::array::from_fn::<f64, 3, _>(|i| pose[j][i] - pose[parent][i]),
            );
            assert!((a[0] * b[1] - a[1] * b[0]).abs() < 1e-12, "the same direction");
        }
        // The median over frames: the right knee's bone at 0.1, 0.3 and 0.2 m.
        let frames: Vec<Pose> =
            [0.1, 0.3, 0.2].iter().map(|l| std::array::from_fn(|j| if j == 5 { [0.0, -l, 0.0] } else { [0.0; 3] })).collect();
        assert_eq!(median_bone_lengths(&frames)[5], 0.2);
    }

    #[test]
    fn stitching_fades_over_the_shared_frames() {
        let pose = |x: f64| [[x, 0.0, 0.0]; NUM_JOINTS];
        let mut motion: Vec<Pose> = (0..6).map(|_| pose(0.0)).collect();
        stitch(&mut motion, 3, &(0..5).map(|_| pose(1.0)).collect::<Vec<_>>());
        assert_eq!(motion.len(), 8);
        let xs: Vec<f64> = motion.iter().map(|p| p[0][0]).collect();
        assert_eq!(&xs[..3], &[0.0; 3]);
        assert!((xs[3] - 0.25).abs() < 1e-12 && (xs[4] - 0.5).abs() < 1e-12 && (xs[5] - 0.75).abs() < 1e-12, "{xs:?}");
        assert_eq!(&xs[6..], &[1.0, 1.0]);
    }

    #[test]
    fn a_window_takes_the_text_of_most_of_its_new_frames() {
        let segments = equal_segments(&["walks".into(), "sits".into(), "waves".into()], 300);
        assert_eq!(segments[1], Segment { text: "sits".into(), start: 100, end: 200 });
        assert_eq!(window_text(&segments, 0..100), "walks");
        assert_eq!(window_text(&segments, 120..210), "sits");
        assert_eq!(window_text(&segments, 250..300), "waves");
        assert_eq!(window_text(&[], 0..100), "");
    }
}
