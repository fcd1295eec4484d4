//! Does generated motion follow the text? Physical checks on captions from a dataset split:
//! "walk" prompts must move the pelvis more than 1 m, "wave"/"raise hands" prompts less than
//! 0.3 m, "raise up the right hand" must lift the right wrist 0.2 m above the left (and the
//! mirror). The same checks on the ground-truth clips show that they are fair.

use maskcontrol_data::bandai::parse_bandai_name;
use maskcontrol_data::humanml3d::{Dataset, Split, FPS};
use maskcontrol_eval::physical::{check, expectation_of_label, pelvis_speed, Check, Expectation, Side};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::recover_from_ric;
use serde::Serialize;

use crate::generator::{Generator, Request};
use crate::lengths::LengthRule;
use crate::Result;

/// One prompt: a caption of a clip, that clip's length, and what the checks expect.
#[derive(Clone, Debug, Serialize)]
pub struct Case {
    pub clip: String,
    pub caption: String,
    pub frames: usize,
    pub expectation: Expectation,
}

#[derive(Clone, Debug, Serialize)]
pub struct CaseResult {
    pub case: Case,
    pub ground_truth: Check,
    /// One check per seed.
    pub generated: Vec<Check>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub seeds: Vec<u64>,
    pub results: Vec<CaseResult>,
    pub generated_pass_rate: f64,
    pub ground_truth_pass_rate: f64,
}

const CATEGORIES: [Expectation; 4] =
    [Expectation::Walk, Expectation::Wave, Expectation::RaiseHand(Side::Right), Expectation::RaiseHand(Side::Left)];

/// Up to `per_category` clips of each checked kind from `split` (original clips, not mirrored
/// copies), spread over the split. The k-th clip of a kind is prompted with its k-th caption
/// (cycling), so every caption template of the split is used, the test split's held-out
/// wordings included. Lengths are the clips', rounded to the nearest legal length.
pub fn select(dataset: &Dataset, split: Split, per_category: usize, lengths: LengthRule) -> Result<Vec<Case>> {
    let ids = dataset.ids(split)?;
    let mut cases = Vec::new();
    for category in CATEGORIES {
        let matching: Vec<&String> = ids
            .iter()
            .filter(|id| !id.starts_with('M'))
            .filter(|id| {
                let stem = id.split("-w").next().unwrap_or(id);
                parse_bandai_name(stem).and_then(|(content, _)| expectation_of_label(&content)) == Some(category)
            })
            .collect();
        let step = (matching.len() as f64 / per_category.max(1) as f64).max(1.0);
        for k in 0..per_category.min(matching.len()) {
            let id = matching[(k as f64 * step) as usize];
            let captions = dataset.captions(id)?;
            let Some(caption) = captions.get(k % captions.len().max(1)) else { continue };
            let frames = dataset.features(id)?.len();
            cases.push(Case { clip: id.clone(), caption: caption.text.clone(), frames: lengths.nearest(frames), expectation: category });
        }
    }
    Ok(cases)
}

pub fn run(generator: &Generator, dataset: &Dataset, cases: &[Case], seeds: &[u64], config: &GenerationConfig) -> Result<Report> {
    let requests: Vec<Request> = seeds
        .iter()
        .flat_map(|seed| cases.iter().map(move |c| Request { text: c.caption.clone(), frames: c.frames, seed: *seed }))
        .collect();
    let mut generated: Vec<Vec<Check>> = vec![Vec::new(); cases.len()];
    for (i, motion) in generator.generate(&requests, config)?.iter().enumerate() {
        let k = i % cases.len();
        generated[k].push(check(&recover_from_ric(motion), cases[k].expectation));
    }
    let mut results = Vec::with_capacity(cases.len());
    for (case, generated) in cases.iter().zip(generated) {
        let truth = check(&dataset.joints(&case.clip)?, case.expectation);
        results.push(CaseResult { case: case.clone(), ground_truth: truth, generated });
    }
    let total = (results.len() * seeds.len()).max(1) as f64;
    let generated_pass_rate = results.iter().flat_map(|r| &r.generated).filter(|c| c.pass).count() as f64 / total;
    let ground_truth_pass_rate = results.iter().filter(|r| r.ground_truth.pass).count() as f64 / results.len().max(1) as f64;
    Ok(Report { seeds: seeds.to_vec(), results, generated_pass_rate, ground_truth_pass_rate })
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

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    }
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
