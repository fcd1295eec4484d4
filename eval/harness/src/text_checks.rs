//! Does generated motion follow the text? Physical checks of prompts that no training caption
//! contains, with pass marks from real clips of the same label (`maskcontrol_metrics::physical`:
//! half the median real travel, wrist activity or lift), the same checks on the real clips of a
//! split to show they are fair, and two negative controls that must score clearly lower: the
//! prompts shuffled across kinds, and generation without the text (guidance scale 0).

use std::collections::{BTreeMap, HashSet};

use maskcontrol_data::bandai::parse_bandai_name;
use maskcontrol_data::humanml3d::{Dataset, Split, FPS};
use maskcontrol_metrics::physical::{expectation_of_label, median, pelvis_speed, Expectation, Measures, Side, Thresholds};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::{recover_from_ric, Joints};
use serde::Serialize;

use maskcontrol_pipeline::{Generator, PipelineError, Request, Result};

/// The kinds checked, in the order the shuffled control rotates their prompts.
pub const KINDS: [Expectation; 5] = [
    Expectation::Walk,
    Expectation::Wave(Side::Right),
    Expectation::Wave(Side::Left),
    Expectation::RaiseHand(Side::Right),
    Expectation::RaiseHand(Side::Left),
];

/// Prompts per kind, worded unlike the dataset's captions (the report says whether any training
/// caption is identical).
pub fn prompts(kind: Expectation) -> [&'static str; 4] {
    match kind {
        Expectation::Walk => [
            "a person strolls forward at an easy pace",
            "someone goes for a steady walk straight ahead",
            "the man keeps taking steps forward, walking on",
            "a woman walks ahead for a few meters",
        ],
        Expectation::Wave(Side::Right) => [
            "someone greets a friend by waving their right hand",
            "the person waves hello with the right hand",
            "standing still, a man waves his right arm",
            "a woman waves goodbye using her right hand",
        ],
        Expectation::Wave(Side::Left) => [
            "someone greets a friend by waving their left hand",
            "the person waves hello with the left hand",
            "standing still, a man waves his left arm",
            "a woman waves goodbye using her left hand",
        ],
        Expectation::RaiseHand(Side::Right) => [
            "someone lifts their right arm high into the air",
            "the person puts the right hand up above the head",
            "a man raises his right arm straight up",
            "standing in place, a woman holds her right hand up high",
        ],
        Expectation::RaiseHand(Side::Left) => [
            "someone lifts their left arm high into the air",
            "the person puts the left hand up above the head",
            "a man raises his left arm straight up",
            "standing in place, a woman holds her left hand up high",
        ],
    }
}

/// The kind's name in reports.
pub fn kind_name(kind: Expectation) -> &'static str {
    match kind {
        Expectation::Walk => "walk",
        Expectation::Wave(Side::Right) => "wave right",
        Expectation::Wave(Side::Left) => "wave left",
        Expectation::RaiseHand(Side::Right) => "raise right",
        Expectation::RaiseHand(Side::Left) => "raise left",
    }
}

/// The real clips of the checked labels in `split` (not the mirrored copies, whose names keep
/// the original side), cut to the generator's longest motion.
fn labelled_clips(dataset: &Dataset, split: Split, max_frames: usize) -> Result<Vec<(String, Expectation, Joints)>> {
    let mut out = Vec::new();
    for id in dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M')) {
        let stem = id.split("-w").next().unwrap_or(&id).to_string();
        let Some(kind) = parse_bandai_name(&stem).and_then(|(content, _)| expectation_of_label(&content)) else { continue };
        let mut joints = dataset.joints(&id)?;
        joints.frames.truncate(max_frames);
        out.push((id, kind, joints));
    }
    Ok(out)
}

/// One prompt and its measures, one per seed.
#[derive(Clone, Debug, Serialize)]
pub struct PromptResult {
    pub kind: Expectation,
    pub prompt: String,
    pub frames: usize,
    /// Whether a training caption is this very text (it should not be).
    pub in_training_captions: bool,
    pub measures: Vec<Measures>,
    pub passes: usize,
}

/// One way of generating the prompts: the model as it is, or a negative control.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub name: String,
    pub results: Vec<PromptResult>,
    /// Share of (prompt, seed) pairs that pass, per kind and over all.
    pub pass_rate_by_kind: BTreeMap<String, f64>,
    pub pass_rate: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Pass marks, from the training split's real clips.
    pub thresholds: Thresholds,
    pub seeds: Vec<u64>,
    /// The checks on the real clips of the evaluated split.
    pub ground_truth_clips: usize,
    pub ground_truth_pass_rate_by_kind: BTreeMap<String, f64>,
    pub ground_truth_pass_rate: f64,
    /// The model; its prompts shuffled across kinds (each kind checked on the next kind's
    /// prompts); the model without its text (guidance scale 0).
    pub rows: Vec<Row>,
}

fn rates(passes: &[(Expectation, usize, usize)]) -> (BTreeMap<String, f64>, f64) {
    let mut by_kind = BTreeMap::new();
    for kind in KINDS {
        let (p, n) = passes.iter().filter(|(k, _, _)| *k == kind).fold((0, 0), |(p, n), (_, a, b)| (p + a, n + b));
        by_kind.insert(kind_name(kind).to_string(), p as f64 / n.max(1) as f64);
    }
    let (p, n) = passes.iter().fold((0, 0), |(p, n), (_, a, b)| (p + a, n + b));
    (by_kind, p as f64 / n.max(1) as f64)
}

fn pass_marks(train: &[(String, Expectation, Joints)], dataset: &Dataset) -> Result<Thresholds> {
    let measured: Vec<(Expectation, Measures)> = train.iter().map(|(_, k, j)| (*k, Measures::of(j, FPS))).collect();
    Thresholds::from_ground_truth(&measured).ok_or_else(|| {
        PipelineError::Input(format!(
            "{}: the train split lacks walk, wave or raise-hand clips to set the pass marks",
            dataset.root.display()
        ))
    })
}

/// The pass marks from the train split's real clips (cut to `max_frames`), as [`run`] sets them.
pub fn train_pass_marks(dataset: &Dataset, max_frames: usize) -> Result<Thresholds> {
    pass_marks(&labelled_clips(dataset, Split::Train, max_frames)?, dataset)
}

/// Run the checks: thresholds and prompt lengths (the median real length of each kind) from the
/// training split, the ground truth of `split`, `seeds` per prompt.
pub fn run(generator: &Generator, dataset: &Dataset, split: Split, seeds: &[u64], config: &GenerationConfig) -> Result<Report> {
    let lengths = generator.lengths();
    let train = labelled_clips(dataset, Split::Train, lengths.max_frames)?;
    let thresholds = pass_marks(&train, dataset)?;
    let frames_of = |kind: Expectation| {
        let mut v: Vec<usize> = train.iter().filter(|(_, k, _)| *k == kind).map(|(_, _, j)| j.frames.len()).collect();
        v.sort_unstable();
        lengths.nearest(v.get(v.len() / 2).copied().unwrap_or(lengths.max_frames))
    };
    let mut training_captions = HashSet::new();
    for id in dataset.ids(Split::Train)? {
        training_captions.extend(dataset.captions(&id)?.into_iter().map(|c| c.text.trim().to_lowercase()));
    }
    let truth = labelled_clips(dataset, split, lengths.max_frames)?;
    let truth_passes: Vec<(Expectation, usize, usize)> =
        truth.iter().map(|(_, k, j)| (*k, usize::from(thresholds.pass(*k, &Measures::of(j, FPS))), 1)).collect();
    let (ground_truth_pass_rate_by_kind, ground_truth_pass_rate) = rates(&truth_passes);

    let unconditional = GenerationConfig { cond_scale: 0.0, res_cond_scale: 0.0, ..config.clone() };
    let mut rows = Vec::new();
    for (name, shift, config) in
        [("model", 0, config.clone()), ("shuffled prompts", 1, config.clone()), ("no text (guidance scale 0)", 0, unconditional)]
    {
        // Kind k is checked on the prompts of kind k + shift, at kind k's length.
        let cases: Vec<(Expectation, &str, usize)> = KINDS
            .iter()
            .enumerate()
            .flat_map(|(i, &kind)| prompts(KINDS[(i + shift) % KINDS.len()]).map(|p| (kind, p, frames_of(kind))))
            .collect();
        let requests: Vec<Request> = seeds
            .iter()
            .flat_map(|seed| cases.iter().map(move |(_, text, frames)| Request { text: text.to_string(), frames: *frames, seed: *seed }))
            .collect();
        let mut measures: Vec<Vec<Measures>> = vec![Vec::new(); cases.len()];
        for (i, motion) in generator.generate(&requests, &config)?.iter().enumerate() {
            measures[i % cases.len()].push(Measures::of(&recover_from_ric(motion), FPS));
        }
        let results: Vec<PromptResult> = cases
            .iter()
            .zip(measures)
            .map(|((kind, prompt, frames), measures)| PromptResult {
                kind: *kind,
                prompt: prompt.to_string(),
                frames: *frames,
                in_training_captions: training_captions.contains(&prompt.to_lowercase()),
                passes: measures.iter().filter(|m| thresholds.pass(*kind, m)).count(),
                measures,
            })
            .collect();
        let passes: Vec<(Expectation, usize, usize)> = results.iter().map(|r| (r.kind, r.passes, r.measures.len())).collect();
        let (pass_rate_by_kind, pass_rate) = rates(&passes);
        rows.push(Row { name: name.to_string(), results, pass_rate_by_kind, pass_rate });
    }
    Ok(Report {
        thresholds,
        seeds: seeds.to_vec(),
        ground_truth_clips: truth.len(),
        ground_truth_pass_rate_by_kind,
        ground_truth_pass_rate,
        rows,
    })
}

/// One walking clip: its pelvis speed and the generated ones for its first caption.
#[derive(Clone, Debug, Serialize)]
pub struct WalkSpeed {
    pub clip: String,
    pub caption: String,
    pub frames: usize,
    /// m/s, over the clip's first `frames` frames.
    pub truth: f64,
    /// m/s, one per seed.
    pub generated: Vec<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct WalkSpeedReport {
    pub seeds: Vec<u64>,
    pub results: Vec<WalkSpeed>,
    pub truth_median: f64,
    pub generated_median: f64,
    /// `generated_median / truth_median`.
    pub ratio: f64,
}

/// Do generated walks go as fast as the real ones? Every straight-walk clip of `split`
/// (Bandai-Namco `_walk_` clips, not the mirrored copies) prompted with its first caption at its
/// own length (at most the canvas), against the clip's own pelvis speed over the same frames.
pub fn walk_speeds(
    generator: &Generator,
    dataset: &Dataset,
    split: Split,
    seeds: &[u64],
    config: &GenerationConfig,
) -> Result<WalkSpeedReport> {
    let lengths = generator.lengths();
    let mut cases = Vec::new();
    for id in dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M') && id.contains("_walk_")) {
        let Some(caption) = dataset.captions(&id)?.into_iter().next() else { continue };
        let frames = lengths.nearest(dataset.features(&id)?.len().min(lengths.max_frames));
        cases.push((id, caption.text, frames));
    }
    let requests: Vec<Request> = seeds
        .iter()
        .flat_map(|seed| cases.iter().map(move |(_, text, frames)| Request { text: text.clone(), frames: *frames, seed: *seed }))
        .collect();
    let mut generated: Vec<Vec<f64>> = vec![Vec::new(); cases.len()];
    for (i, motion) in generator.generate(&requests, config)?.iter().enumerate() {
        generated[i % cases.len()].push(pelvis_speed(&recover_from_ric(motion), FPS));
    }
    let mut results = Vec::with_capacity(cases.len());
    for ((clip, caption, frames), generated) in cases.into_iter().zip(generated) {
        let mut joints = dataset.joints(&clip)?;
        joints.frames.truncate(frames);
        results.push(WalkSpeed { truth: pelvis_speed(&joints, FPS), clip, caption, frames, generated });
    }
    let truth_median = median(results.iter().map(|r| r.truth).collect());
    let generated_median = median(results.iter().flat_map(|r| r.generated.iter().copied()).collect());
    Ok(WalkSpeedReport { seeds: seeds.to_vec(), results, truth_median, generated_median, ratio: generated_median / truth_median })
}
