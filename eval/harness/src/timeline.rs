//! An STMC-style benchmark of body-part timelines (MaskControl appendix A.2, Table 6) on a
//! split's real clips: timelines of 2-4 tracks over 200-600 frames, each track a real clip's
//! caption on the body parts its label moves (the legs for walks and runs, an arm or both for
//! waves and raised hands), written once to a file so that every run measures the same cases.
//!
//! Rows: the ground-truth crops (each track's own clip, cut to the track's length), ours with
//! both pads, and two baselines: one text joining the prompts, generated as one long motion;
//! the naive stitching of the per-prompt motions by body part (step 2, without the final
//! generation). Figures (STMC's): per-crop R@1 / R@3 with our evaluator (each track's crop of
//! the motion against its own prompt, in batches of 32 crops), the FID of the crops against the
//! ground-truth crops, the transition distance (the mean per-joint displacement between the
//! frames either side of each track boundary, in the body's own frame: root-relative, facing
//! +Z); beside them foot skating and bone-length ranges.

use std::collections::BTreeMap;

use maskcontrol_control::OptimizationConfig;
use maskcontrol_data::bandai::parse_bandai_name;
use maskcontrol_data::humanml3d::{Dataset, Split, FPS};
use maskcontrol_metrics::control::distance;
use maskcontrol_metrics::physical::{Expectation, Measures, Side, Thresholds};
use maskcontrol_metrics::realism::{max_joint_speed, quantile, Realism};
use maskcontrol_metrics::text_motion::{fid, matching_distances, r_precision_of_ranks, r_precision_ranks};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::{features_in_place, recover_from_ric, Features, Joints, Pose, NUM_JOINTS};
use maskcontrol_pipeline::long::{LongRequest, Placement, Segment};
use maskcontrol_pipeline::timeline::{compose, BodyPart, FinalText, Pad, Pins, Timeline, TimelineRequest, Track};
use maskcontrol_pipeline::{Generator, PipelineError, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::text_motion::Evaluator;

pub const BENCHMARK_VERSION: u32 = 1;

/// One track of a benchmark timeline and the clip its caption is from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchTrack {
    pub text: String,
    pub body_parts: Vec<String>,
    pub start: usize,
    pub end: usize,
    pub clip: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchTimeline {
    pub length: usize,
    pub tracks: Vec<BenchTrack>,
}

/// The benchmark file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Benchmark {
    pub version: u32,
    /// Where the captions and clips are from (and their licence).
    pub source: String,
    pub split: String,
    pub seed: u64,
    pub timelines: Vec<BenchTimeline>,
}

/// The body parts a Bandai-Namco content label moves (`None`: not used, such as a bow or a
/// dance, which move the whole body in ways no single part names).
pub fn parts_of_label(label: &str) -> Option<&'static [BodyPart]> {
    use BodyPart::*;
    Some(match label {
        "walk" | "run" | "dash" | "walk-back" | "walk-left" | "walk-right" | "walk-turn-left" | "walk-turn-right" => &[Legs],
        "bye" | "wave-left-hand" | "raise-up-left-hand" | "respond" => &[LeftArm],
        "guide" | "wave-right-hand" | "raise-up-right-hand" => &[RightArm],
        "byebye" | "wave-both-hands" | "raise-up-both-hands" => &[LeftArm, RightArm],
        _ => return None,
    })
}

struct Clip {
    id: String,
    frames: usize,
    captions: Vec<String>,
}

/// The split's real clips (not the mirrored copies) by the parts their label moves.
fn clips_by_parts(dataset: &Dataset, split: Split) -> Result<BTreeMap<Vec<BodyPart>, Vec<Clip>>> {
    let mut out: BTreeMap<Vec<BodyPart>, Vec<Clip>> = BTreeMap::new();
    for id in dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M')) {
        let stem = id.split("-w").next().unwrap_or(&id).to_string();
        let Some(parts) = parse_bandai_name(&stem).and_then(|(content, _)| parts_of_label(&content)) else { continue };
        let frames = dataset.features(&id)?.len();
        let captions: Vec<String> = dataset.captions(&id)?.into_iter().map(|c| c.text).collect();
        if !captions.is_empty() {
            out.entry(parts.to_vec()).or_default().push(Clip { id, frames, captions });
        }
    }
    Ok(out)
}

/// `n` timelines from `split`'s clips, drawn with `seed`: 2-4 tracks; 2 or more walking or
/// running tracks one after the other on the legs (100-196 frames each, 200-600 in all), the
/// other tracks an arm (or both) over 60-160 frames anywhere in it, never two on one part at
/// once.
pub fn make_benchmark(dataset: &Dataset, split: Split, n: usize, seed: u64, source: &str) -> Result<Benchmark> {
    let pools = clips_by_parts(dataset, split)?;
    let legs = pools.get(&vec![BodyPart::Legs]).filter(|p| p.iter().any(|c| c.frames >= 100));
    let Some(legs) = legs else { return Err(PipelineError::Input("no walking or running clip of 100 frames or more in the split".into())) };
    let arms: Vec<(&Vec<BodyPart>, &Vec<Clip>)> = pools.iter().filter(|(p, _)| !p.contains(&BodyPart::Legs)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut timelines = Vec::with_capacity(n);
    let pick = |rng: &mut ChaCha8Rng, pool: &[Clip], min: usize| -> Option<(String, usize, String)> {
        let fit: Vec<&Clip> = pool.iter().filter(|c| c.frames >= min).collect();
        let c = fit.get(rng.random_range(0..fit.len().max(1)))?;
        Some((c.id.clone(), c.frames, c.captions[rng.random_range(0..c.captions.len())].clone()))
    };
    while timelines.len() < n {
        let tracks_total = rng.random_range(2..=4usize);
        let n_legs = rng.random_range(2..=tracks_total);
        let mut tracks = Vec::new();
        let mut at = 0;
        for _ in 0..n_legs {
            let Some((clip, frames, text)) = pick(&mut rng, legs, 100) else { break };
            let len = rng.random_range(100..=frames.min(196));
            tracks.push(BenchTrack { text, body_parts: vec!["legs".into()], start: at, end: at + len, clip });
            at += len;
        }
        if !(200..=600).contains(&at) {
            continue;
        }
        let mut tries = 0;
        while tracks.len() < tracks_total && tries < 50 && !arms.is_empty() {
            tries += 1;
            let (parts, pool) = arms[rng.random_range(0..arms.len())];
            let Some((clip, frames, text)) = pick(&mut rng, pool, 60) else { continue };
            let len = rng.random_range(60..=frames.min(160));
            let start = rng.random_range(0..=at - len);
            let names: Vec<String> = parts.iter().map(|p| p.name().to_string()).collect();
            let clash = tracks
                .iter()
                .any(|t: &BenchTrack| t.start < start + len && start < t.end && t.body_parts.iter().any(|b| names.contains(b)));
            if !clash {
                tracks.push(BenchTrack { text, body_parts: names, start, end: start + len, clip });
            }
        }
        if tracks.len() == tracks_total {
            timelines.push(BenchTimeline { length: at, tracks });
        }
    }
    Ok(Benchmark { version: BENCHMARK_VERSION, source: source.into(), split: split.to_string(), seed, timelines })
}

impl BenchTimeline {
    pub fn timeline(&self) -> Timeline {
        let tracks = self
            .tracks
            .iter()
            .map(|t| Track {
                text: t.text.clone(),
                parts: t.body_parts.iter().filter_map(|b| BodyPart::parse(b)).collect(),
                start: t.start,
                end: t.end,
            })
            .collect();
        Timeline { length: self.length, tracks }
    }

    /// The baseline's one text: the prompts in the order they start, joined.
    pub fn joined_text(&self) -> String {
        self.timeline().joined_text()
    }

    /// Frames where one track hands over to another (STMC's transition points).
    pub fn boundaries(&self) -> Vec<usize> {
        let mut b: Vec<usize> = self.tracks.iter().flat_map(|t| [t.start, t.end]).filter(|x| *x > 0 && *x < self.length).collect();
        b.sort_unstable();
        b.dedup();
        b
    }
}

/// Joints in the body's own frame: root-relative, each frame turned to face +Z.
fn body_frame(pose: &Pose) -> Pose {
    let p = Placement::of(pose);
    let root_y = pose[0][1];
    std::array::from_fn(|j| {
        let q = p.invert(pose[j]);
        [q[0], q[1] - root_y, q[2]]
    })
}

/// STMC's transition distance at frames `points` (metres): the mean over joints of the
/// displacement between frames `t - 1` and `t`, in the body's own frame.
pub fn transition_distance(joints: &Joints, points: &[usize]) -> Vec<f64> {
    points
        .iter()
        .filter(|&&t| t >= 1 && t < joints.len())
        .map(|&t| {
            let (a, b) = (body_frame(&joints.frames[t - 1]), body_frame(&joints.frames[t]));
            (0..NUM_JOINTS).map(|j| distance(a[j], b[j])).sum::<f64>() / NUM_JOINTS as f64
        })
        .collect()
}

/// The same displacement at every frame step of a motion (its own pace in the body's frame).
fn frame_steps(joints: &Joints) -> Vec<f64> {
    transition_distance(joints, &(1..joints.len()).collect::<Vec<_>>())
}

/// A crop `[start, end)` of a motion as features in its own canonical frame.
fn crop_features(joints: &Joints, start: usize, end: usize) -> Result<Features> {
    let p = Placement::of(&joints.frames[start]);
    let crop = Joints { frames: joints.frames[start..end].iter().map(|pose| pose.map(|q| p.invert(q))).collect() };
    features_in_place(&crop).map_err(|e| PipelineError::Model(format!("a crop's features: {e}")))
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub name: String,
    pub crops: usize,
    pub r_precision_top1: Option<f64>,
    pub r_precision_top3: Option<f64>,
    /// The mean distance of each crop's embedding to its own prompt's (MM-Dist; lower is
    /// closer): a finer figure than R-precision on a few dozen crops.
    pub matching_score: Option<f64>,
    pub fid: f64,
    /// Metres (STMC's table prints centimetres).
    pub transition_distance_m: f64,
    /// The same displacement averaged over every frame step of the motions (m): their own pace
    /// in the body's frame, which a transition distance includes. A change of prompt that adds
    /// nothing to the motion measures about this; a slow motion measures little at every frame.
    pub mean_step_m: f64,
    /// The transition distance at each boundary, in the benchmark's order (m; at the quarter
    /// points of crops measured on their own), so that two runs can be paired boundary by
    /// boundary.
    pub transitions_m: Vec<f64>,
    pub foot_skating_ratio: f64,
    pub bone_range_worst_m: f64,
    /// The fastest joint's speed at the 99.9th percentile of the frame steps (m/s).
    pub speed_p999_m_per_s: f64,
    /// The final pass's mean distance to its targets (m; the stitched motion's joints), for the
    /// rows that generate one.
    pub target_error_m: Option<f64>,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub benchmark: String,
    pub timelines: usize,
    pub pad_frames: usize,
    /// The joints that carried each part ("key" or "all").
    pub pins: &'static str,
    /// The final pass's text ("blank" or "joined").
    pub final_text: &'static str,
    /// Whether step 2 aligned the prompts' clocks.
    pub align: bool,
    pub preset: &'static str,
    pub seed: u64,
    pub rows: Vec<Row>,
    /// Ours and the merge pad's targets against each baseline, crop by crop and boundary by
    /// boundary.
    pub paired: Vec<Paired>,
}

/// The baselines' rows, which the paired comparisons are against.
const NAIVE: &str = "naive stitching (per-prompt motions by body part)";
const JOINED: &str = "one text joining the prompts";
const ALONE: &str = "each prompt alone (step 1: the whole body, nothing stitched)";

/// The figures of whole motions cut to their crops (the ground truth's clips, step 1's
/// prompts): the transition distance at a quarter, a half and three quarters of each, as STMC
/// measures the ground truth.
fn measure_crops(crops: Vec<Joints>) -> Result<Measured> {
    let mut m = Measured::default();
    for joints in crops {
        let n = joints.len();
        m.transitions.extend(transition_distance(&joints, &[n / 4, n / 2, 3 * n / 4]));
        m.steps.extend(frame_steps(&joints));
        m.realism.push(Realism::of(&joints, FPS));
        m.speeds.extend(max_joint_speed(&joints, FPS));
        m.crops.push(crop_features(&joints, 0, n)?);
    }
    Ok(m)
}

/// What one row measured before the evaluator sees it: each crop's features, the transition
/// distances, each motion's realism and every frame step's fastest joint.
#[derive(Default)]
struct Measured {
    crops: Vec<Features>,
    transitions: Vec<f64>,
    /// Every frame step's displacement in the body's frame.
    steps: Vec<f64>,
    realism: Vec<Realism>,
    speeds: Vec<f64>,
    target_errors: Vec<f64>,
}

/// One row's figures crop by crop, for the paired comparison with another row on the same
/// crops: each crop's R-precision rank, its embedding's distance to its own prompt's, and the
/// transition distance at each of the timelines' boundaries (`None` for crops measured on
/// their own, as step 1's prompts are, which have no boundaries to pair).
struct PerCrop {
    ranks: Vec<usize>,
    own: Vec<f64>,
    transitions: Option<Vec<f64>>,
}

/// A row against each baseline on its own bar: against the naive stitching crop by crop (the
/// full batches of R-precision), the mean difference of per-crop R@3 hits and of MM-Dist;
/// against the joined text boundary by boundary, of the transition distance; each with its
/// standard error. Why paired: the same crops and boundaries under two methods differ far
/// less than two methods' means over a few hundred crops suggest.
#[derive(Clone, Debug, Serialize)]
pub struct Paired {
    pub name: String,
    pub crops: usize,
    /// Percentage points: positive is more crops in the top 3 than the naive stitching.
    pub r_precision_top3_difference: f64,
    pub r_precision_top3_standard_error: f64,
    /// Negative is nearer to its own prompt than the naive stitching.
    pub matching_score_difference: f64,
    pub matching_score_standard_error: f64,
    pub boundaries: usize,
    /// Metres: negative is a smaller transition than the joined text's.
    /// `None` for a row measured at other points (step 1's prompts).
    pub transition_difference_m: Option<f64>,
    pub transition_standard_error_m: Option<f64>,
}

/// The mean of the paired differences `a - b` and its standard error.
fn paired_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let n = d.len().max(2) as f64;
    let m = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

impl Paired {
    fn of(name: &str, row: &PerCrop, naive: &PerCrop, joined: &PerCrop) -> Self {
        let top3 = |c: &PerCrop| c.ranks.iter().map(|&r| 100.0 * f64::from(u8::from(r < 3))).collect::<Vec<_>>();
        let (r3, r3_se) = paired_difference(&top3(row), &top3(naive));
        let (mm, mm_se) = paired_difference(&row.own, &naive.own);
        let boundaries = row.transitions.as_ref().zip(joined.transitions.as_ref());
        let transition = boundaries.map(|(a, b)| paired_difference(a, b));
        Paired {
            name: name.into(),
            crops: row.ranks.len(),
            r_precision_top3_difference: r3,
            r_precision_top3_standard_error: r3_se,
            matching_score_difference: mm,
            matching_score_standard_error: mm_se,
            boundaries: boundaries.map_or(0, |(a, _)| a.len()),
            transition_difference_m: transition.map(|t| t.0),
            transition_standard_error_m: transition.map(|t| t.1),
        }
    }
}

/// The figures of one row, its crops against `texts` (and `truth` for FID).
fn row(name: &str, evaluator: &Evaluator, texts: &[Vec<f64>], truth: &[Vec<f64>], m: &Measured, seconds: f64) -> (Row, PerCrop) {
    let motion = evaluator.motions(&m.crops);
    let ranks = r_precision_ranks(texts, &motion);
    let own = matching_distances(texts, &motion);
    let r = r_precision_of_ranks(&ranks);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let row = Row {
        name: name.into(),
        crops: m.crops.len(),
        r_precision_top1: r.map(|r| r[0]),
        r_precision_top3: r.map(|r| r[2]),
        matching_score: (!own.is_empty()).then(|| mean(&own)),
        fid: if truth.len() >= 2 { fid(truth, &motion).max(0.0) } else { 0.0 },
        transition_distance_m: mean(&m.transitions),
        mean_step_m: mean(&m.steps),
        transitions_m: m.transitions.clone(),
        foot_skating_ratio: mean(&m.realism.iter().map(|r| r.foot_skating_ratio).collect::<Vec<_>>()),
        bone_range_worst_m: mean(&m.realism.iter().map(|r| r.bone_range_worst_m).collect::<Vec<_>>()),
        speed_p999_m_per_s: quantile(&m.speeds, 0.999).unwrap_or(0.0),
        target_error_m: (!m.target_errors.is_empty()).then(|| mean(&m.target_errors)),
        seconds,
    };
    (row, PerCrop { ranks, own, transitions: Some(m.transitions.clone()) })
}

/// How ours is run: the pad, the pinned joints, the final pass's text and the first seed.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    pub pad_frames: usize,
    pub pins: Pins,
    pub final_text: FinalText,
    /// Whether step 2 aligns the prompts' clocks ([`maskcontrol_pipeline::timeline::align`]).
    pub align: bool,
    pub seed: u64,
}

/// Run the benchmark: the ground truth, ours with no and merge pads, the joined text, the naive
/// stitching. `progress` hears of every optimisation iteration.
#[allow(clippy::too_many_arguments)]
pub fn run(
    generator: &Generator,
    evaluator: &Evaluator,
    dataset: &Dataset,
    benchmark: &Benchmark,
    name: &str,
    settings: Settings,
    config: &GenerationConfig,
    optimization: &OptimizationConfig,
    progress: maskcontrol_control::Progress<'_>,
) -> Result<Report> {
    let Settings { pad_frames, pins, final_text, align, seed } = settings;
    let bench = &benchmark.timelines;
    let crop_texts: Vec<&str> = bench.iter().flat_map(|t| t.tracks.iter().map(|x| x.text.as_str())).collect();
    let texts = evaluator.texts(generator.embed(&crop_texts)?);
    // The ground truth: each track's own clip, cut to the track's length.
    let clips = bench.iter().flat_map(|t| &t.tracks).map(|t| {
        let mut joints = dataset.joints(&t.clip)?;
        joints.frames.truncate(t.end - t.start);
        Ok(joints)
    });
    let gt = measure_crops(clips.collect::<Result<Vec<_>>>()?)?;
    let truth = evaluator.motions(&gt.crops);
    let (gt_row, _) = row("ground truth (each track's clip)", evaluator, &texts, &truth, &gt, 0.0);
    let mut rows = vec![gt_row];
    let mut per_crop = Vec::new();
    let mut measure = |name: &str, motions: &[Joints], target_errors: Vec<f64>, seconds: f64| -> Result<Row> {
        let mut m = Measured { target_errors, ..Measured::default() };
        for (t, joints) in bench.iter().zip(motions) {
            for track in &t.tracks {
                m.crops.push(crop_features(joints, track.start, track.end)?);
            }
            m.transitions.extend(transition_distance(joints, &t.boundaries()));
            m.steps.extend(frame_steps(joints));
            m.realism.push(Realism::of(joints, FPS));
            m.speeds.extend(max_joint_speed(joints, FPS));
        }
        let (r, c) = row(name, evaluator, &texts, &truth, &m, seconds);
        per_crop.push((name.to_string(), c));
        Ok(r)
    };
    let (mut naive, mut merge_targets): (Vec<Joints>, Vec<Joints>) = (Vec::new(), Vec::new());
    let mut alone = Vec::new();
    for (label, mode) in [("ours, no control pad", Pad::None), ("ours, merge control pad", Pad::Merge)] {
        let requests: Vec<TimelineRequest> = bench
            .iter()
            .enumerate()
            .map(|(k, t)| TimelineRequest {
                timeline: t.timeline(),
                control: None,
                seed: seed + 1000 * k as u64,
                pad: pad_frames,
                mode,
                pins,
                final_text,
                align,
            })
            .collect();
        let clock = std::time::Instant::now();
        let out = generator.generate_timelines(&requests, config, true, optimization, &mut *progress)?;
        let seconds = clock.elapsed().as_secs_f64() / bench.len() as f64;
        let motions: Vec<Joints> = out.iter().map(|m| m.motion.joints.clone()).collect();
        let errors = out.iter().map(|m| m.motion.report.metrics.avg_err_m).collect();
        rows.push(measure(label, &motions, errors, seconds)?);
        // Step 2 alone: the raw stitching of the no-pad pass (the baseline), and the merge
        // pad's cross-faded one the final pass is steered towards (what a perfect final pass
        // would reproduce).
        match mode {
            Pad::None => {
                // Step 1 is the same in both passes (the same seeds and spans).
                for (t, m) in bench.iter().zip(&out) {
                    alone.extend(t.tracks.iter().zip(&m.prompts).zip(&m.spans).map(|((track, f), span)| {
                        let mut joints = recover_from_ric(f);
                        let (a, b) = (track.start - span.start, track.end - span.start);
                        joints.frames = joints.frames[a.min(joints.len())..b.min(joints.len())].to_vec();
                        joints
                    }));
                }
                // The baseline stitches the prompts as generated: no alignment.
                naive = bench
                    .iter()
                    .zip(&out)
                    .map(|(t, m)| compose(&t.timeline(), &m.prompts, &m.spans, &vec![0; m.prompts.len()], pad_frames, Pad::None))
                    .collect();
            }
            Pad::Merge => merge_targets = out.into_iter().map(|m| m.targets).collect(),
        }
    }
    rows.push(measure(NAIVE, &naive, vec![], 0.0)?);
    rows.push(measure("the merge pad's targets (step 2 on one skeleton, no generation)", &merge_targets, vec![], 0.0)?);
    let clock = std::time::Instant::now();
    let joined: Vec<LongRequest> = bench
        .iter()
        .enumerate()
        .map(|(k, t)| LongRequest {
            frames: t.length,
            segments: vec![Segment { text: t.joined_text(), start: 0, end: t.length }],
            control: Default::default(),
            seed: seed + 1000 * k as u64,
        })
        .collect();
    let out = generator.generate_long(&joined, config, true, optimization, &mut *progress)?;
    let seconds = clock.elapsed().as_secs_f64() / bench.len() as f64;
    rows.push(measure(JOINED, &out.into_iter().map(|m| m.joints).collect::<Vec<_>>(), vec![], seconds)?);
    // The text fidelity step 1 hands on: each prompt's own motion over its track's frames,
    // the whole body and nothing stitched (compared with the naive stitching crop by crop, it
    // says how much putting the parts together costs).
    let (alone_row, alone_crops) = row(ALONE, evaluator, &texts, &truth, &measure_crops(alone)?, 0.0);
    rows.push(alone_row);
    per_crop.push((ALONE.to_string(), PerCrop { transitions: None, ..alone_crops }));
    let of = |name: &str| per_crop.iter().find(|(n, _)| n == name).map(|(_, c)| c).expect("both baselines are measured");
    let (naive, joined) = (of(NAIVE), of(JOINED));
    let paired = per_crop.iter().filter(|(n, _)| n != NAIVE && n != JOINED).map(|(n, c)| Paired::of(n, c, naive, joined)).collect();
    Ok(Report {
        benchmark: name.into(),
        timelines: bench.len(),
        pad_frames,
        pins: pins.name(),
        final_text: final_text.name(),
        align,
        preset: optimization.preset.name(),
        seed,
        rows,
        paired,
    })
}

/// The report's Markdown table.
pub fn markdown(report: &Report) -> String {
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v));
    let mut s = String::from(
        "| Method | crops | R@1 | R@3 | MM-Dist | FID | Transition (cm) | Mean step (cm) | Foot skating | Worst bone range (cm) | Speed p99.9 (m/s) | Target error (cm) | s / timeline |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &report.rows {
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.3} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {} | {:.1} |\n",
            r.name,
            r.crops,
            pct(r.r_precision_top1),
            pct(r.r_precision_top3),
            r.matching_score.map_or("-".to_string(), |m| format!("{m:.3}")),
            r.fid,
            100.0 * r.transition_distance_m,
            100.0 * r.mean_step_m,
            r.foot_skating_ratio,
            100.0 * r.bone_range_worst_m,
            r.speed_p999_m_per_s,
            r.target_error_m.map_or("-".to_string(), |e| format!("{:.2}", 100.0 * e)),
            r.seconds
        );
    }
    s += "\nPaired against the baselines' bars (mean difference ± its standard error): R@3 and MM-Dist \
          against the naive stitching crop by crop, the transition against the joined text boundary by boundary:\n\n";
    s += "| Method | crops | R@3 (points) | MM-Dist | boundaries | Transition (cm) |\n|---|---|---|---|---|---|\n";
    for p in &report.paired {
        s += &format!(
            "| {} | {} | {:+.1} ± {:.1} | {:+.3} ± {:.3} | {} | {} |\n",
            p.name,
            p.crops,
            p.r_precision_top3_difference,
            p.r_precision_top3_standard_error,
            p.matching_score_difference,
            p.matching_score_standard_error,
            p.boundaries,
            match (p.transition_difference_m, p.transition_standard_error_m) {
                (Some(d), Some(se)) => format!("{:+.2} ± {:.2}", 100.0 * d, 100.0 * se),
                _ => "-".into(),
            }
        );
    }
    s
}

/// The 99.9th percentile of the fastest joint's frame step over the train split's real clips
/// (m/s): the scale a seam or a window's join is judged on.
pub fn train_speed_p999(dataset: &Dataset) -> Result<f64> {
    let mut data = Vec::new();
    for id in dataset.ids(Split::Train)?.into_iter().filter(|id| !id.starts_with('M')) {
        data.extend(max_joint_speed(&dataset.joints(&id)?, FPS));
    }
    Ok(quantile(&data, 0.999).unwrap_or(0.0))
}

/// What a prompt asks of its body part, as the physical checks can tell from its words: a
/// walk, or waving or raising the hand of a named side.
pub fn expectation_of_text(text: &str) -> Option<Expectation> {
    let t = text.to_lowercase();
    let side = if t.contains("right") {
        Some(Side::Right)
    } else if t.contains("left") {
        Some(Side::Left)
    } else {
        None
    };
    if t.contains("wave") || t.contains("waving") {
        side.map(Expectation::Wave)
    } else if t.contains("raise") || t.contains("lift") {
        side.map(Expectation::RaiseHand)
    } else if t.contains("walk") {
        Some(Expectation::Walk)
    } else {
        None
    }
}

/// One track of a generated timeline against its prompt.
#[derive(Clone, Debug, Serialize)]
pub struct TrackCheck {
    pub text: String,
    pub start: usize,
    pub end: usize,
    pub expectation: Option<Expectation>,
    pub measures: Measures,
    /// `None` where the words name no check.
    pub pass: Option<bool>,
    /// The same check on the prompt's own motion (step 1, over the same frames), when given.
    pub alone: Option<(Measures, Option<bool>)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MotionCheck {
    pub frames: usize,
    pub thresholds: Thresholds,
    pub tracks: Vec<TrackCheck>,
    /// The 99.9th percentile of the train split's frame steps (fastest joint, m/s).
    pub data_speed_p999_m_per_s: f64,
    pub fastest_m_per_s: f64,
    /// Frame steps above the data's 99.9th percentile.
    pub steps_above: usize,
    pub realism: Realism,
}

/// A generated timeline's motion checked track by track: each track's crop by the physical
/// checks of its words (an arm's wave or raise on its own, whatever the legs do: the pass marks
/// of the wrist, not the "stays in place" of a whole-body check), and every frame step's fastest
/// joint against the train split's 99.9th percentile.
///
/// `alone[i]`, when given, is track `i`'s own motion from step 1 (over its span widened by
/// `pad` frames each side): checked the same way, it tells a prompt the model does not follow
/// from a timeline that loses it.
pub fn check_motion(
    dataset: &Dataset,
    joints: &Joints,
    timeline: &Timeline,
    alone: &[Joints],
    pad: usize,
    max_frames: usize,
) -> Result<MotionCheck> {
    let thresholds = crate::text_checks::train_pass_marks(dataset, max_frames)?;
    let p999 = train_speed_p999(dataset)?;
    let tracks = timeline
        .tracks
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let e = expectation_of_text(&t.text);
            let judge = |frames: &[Pose]| {
                let m = Measures::of(&Joints { frames: frames.to_vec() }, FPS);
                let pass = e.map(|e| match e {
                    Expectation::Walk => thresholds.pass(e, &m),
                    Expectation::Wave(side) => {
                        let i = usize::from(side == Side::Right);
                        m.activity[i] >= thresholds.wave_activity && m.activity[i] > m.activity[1 - i]
                    }
                    Expectation::RaiseHand(side) => m.lift[usize::from(side == Side::Right)] >= thresholds.raise_lift,
                });
                (m, pass)
            };
            let (measures, pass) = judge(&joints.frames[t.start..t.end.min(joints.len())]);
            let alone = alone.get(k).map(|own| {
                let from = t.start - t.start.saturating_sub(pad);
                judge(&own.frames[from.min(own.len())..(from + t.end - t.start).min(own.len())])
            });
            TrackCheck { text: t.text.clone(), start: t.start, end: t.end, expectation: e, measures, pass, alone }
        })
        .collect();
    let speeds = max_joint_speed(joints, FPS);
    Ok(MotionCheck {
        frames: joints.len(),
        thresholds,
        tracks,
        data_speed_p999_m_per_s: p999,
        fastest_m_per_s: speeds.iter().copied().fold(0.0, f64::max),
        steps_above: speeds.iter().filter(|v| **v > p999).count(),
        realism: Realism::of(joints, FPS),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_still_pose_has_no_transition_and_a_jump_has_one() {
        let mut pose = [[0.0; 3]; NUM_JOINTS];
        pose[1] = [0.1, 0.9, 0.0];
        pose[2] = [-0.1, 0.9, 0.0];
        pose[16] = [0.2, 1.4, 0.0];
        pose[17] = [-0.2, 1.4, 0.0];
        pose[0] = [0.0, 0.9, 0.0];
        let mut frames = vec![pose; 4];
        // Frame 2 walks 1 m forward: the body's own frame does not see it.
        for p in frames[2..].iter_mut().flatten() {
            p[2] += 1.0;
        }
        let joints = Joints { frames: frames.clone() };
        assert!(transition_distance(&joints, &[1, 2, 3]).iter().all(|d| d.abs() < 1e-12));
        // A wrist that jumps 22 cm moves the mean over 22 joints by 1 cm.
        frames[3][21][1] += 0.22;
        let d = transition_distance(&Joints { frames }, &[3]);
        assert!((d[0] - 0.01).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn the_paired_comparison_counts_the_crops_that_differ() {
        // Ranks 0 and 5 against 2 and 2: one crop gains the top 3, one loses it; the second
        // method is 0.1 nearer on every crop.
        let a = PerCrop { ranks: vec![0, 5, 1, 4], own: vec![1.0, 1.0, 1.0, 1.0], transitions: Some(vec![0.01, 0.03]) };
        let b = PerCrop { ranks: vec![2, 2, 7, 4], own: vec![1.1, 1.1, 1.1, 1.1], transitions: Some(vec![0.02, 0.04]) };
        let p = Paired::of("a", &a, &b, &b);
        assert_eq!(p.crops, 4);
        assert!((p.r_precision_top3_difference - 0.0).abs() < 1e-12, "{p:?}");
        assert!(p.r_precision_top3_standard_error > 0.0);
        let (d, se) = (p.transition_difference_m.unwrap(), p.transition_standard_error_m.unwrap());
        assert!((d + 0.01).abs() < 1e-12 && se < 1e-12, "{p:?}");
        let p = Paired::of("b", &b, &a, &a);
        assert!((p.matching_score_difference - 0.1).abs() < 1e-12 && p.matching_score_standard_error < 1e-12, "{p:?}");
        let same = Paired::of("a", &a, &a, &a);
        assert_eq!((same.r_precision_top3_difference, same.r_precision_top3_standard_error), (0.0, 0.0));
    }

    #[test]
    fn prompts_name_their_checks() {
        assert_eq!(expectation_of_text("a person waves the right hand"), Some(Expectation::Wave(Side::Right)));
        assert_eq!(expectation_of_text("someone lifts the left arm up"), Some(Expectation::RaiseHand(Side::Left)));
        assert_eq!(expectation_of_text("a person walks forward"), Some(Expectation::Walk));
        assert_eq!(expectation_of_text("a person bows"), None);
    }

    #[test]
    fn labels_map_to_the_parts_they_move() {
        assert_eq!(parts_of_label("walk-turn-left"), Some(&[BodyPart::Legs][..]));
        assert_eq!(parts_of_label("wave-both-hands"), Some(&[BodyPart::LeftArm, BodyPart::RightArm][..]));
        assert_eq!(parts_of_label("bow"), None);
    }
}
