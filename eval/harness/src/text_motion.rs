//! The text-motion metrics of a set of motions (FID against ground truth, R-precision, the
//! matching score, diversity; reference §7.3), computed with the model folder's evaluator
//! network (`maskcontrol_evaluator`, trained by `train evaluator`).

use std::path::Path;

use burn::prelude::*;
use maskcontrol_evaluator::{embed_inputs, embedding_rows, evaluator_input, TextMotionEvaluator};
use maskcontrol_metrics::text_motion::{diversity, fid, matching_score, r_precision, EVALUATION_SEED};
use maskcontrol_motion::{Features, Normalizer};
use maskcontrol_pipeline::model_dir::{Component, ModelDir};
use maskcontrol_pipeline::Result;
use serde::Serialize;

/// A model folder's evaluator with the normalisation it was trained on.
pub struct Evaluator {
    model: TextMotionEvaluator,
    normalizer: Normalizer,
    device: Device,
}

impl Evaluator {
    /// The folder's evaluator, or `None` when it has none.
    pub fn load(model: &Path, device: &Device) -> Result<Option<Self>> {
        let dir = ModelDir::open(model)?;
        if !dir.has(TextMotionEvaluator::NAME) {
            return Ok(None);
        }
        Ok(Some(Self { model: dir.load::<TextMotionEvaluator>(device)?.valid(), normalizer: dir.normalizer()?, device: device.clone() }))
    }

    /// One embedding per motion (raw features, at least 4 frames).
    pub fn motions(&self, motions: &[Features]) -> Vec<Vec<f64>> {
        let inputs: Vec<Vec<f32>> = motions.iter().map(|m| evaluator_input(&self.normalizer.normalize(m))).collect();
        embed_inputs(&self.model, &inputs, &self.device)
    }

    /// One embedding per sentence embedding (`[n, text_dim]`).
    pub fn texts(&self, sentences: Tensor<2>) -> Vec<Vec<f64>> {
        embedding_rows(self.model.embed_text(sentences.to_device(&self.device)))
    }
}

/// The text-motion figures of one set of motions.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct TextMotionScores {
    /// Against the ground-truth motions of the same cases.
    pub fid: f64,
    /// `None` with fewer than 32 motions (R-precision and the matching score use full batches).
    pub r_precision_top1: Option<f64>,
    pub r_precision_top2: Option<f64>,
    pub r_precision_top3: Option<f64>,
    pub matching_score: Option<f64>,
    pub diversity: f64,
}

/// Figures of `motion` embeddings against their captions' `text` embeddings (same order),
/// FID against the ground truth's `truth` embeddings. R-precision and the matching score use
/// full batches of 32 only (`None` with fewer than 32 cases); FID needs at least 2 (else 0).
pub fn scores(truth: &[Vec<f64>], text: &[Vec<f64>], motion: &[Vec<f64>]) -> TextMotionScores {
    let r = r_precision(text, motion);
    TextMotionScores {
        // FID is never negative; a set against itself comes out at -1e-15 or so from rounding.
        fid: if truth.len() >= 2 && motion.len() >= 2 { fid(truth, motion).max(0.0) } else { 0.0 },
        r_precision_top1: r.map(|r| r[0]),
        r_precision_top2: r.map(|r| r[1]),
        r_precision_top3: r.map(|r| r[2]),
        matching_score: matching_score(text, motion),
        diversity: diversity(motion, EVALUATION_SEED),
    }
}

/// The negative control of the ground truth: each motion against the next motion's caption
/// (R-precision at chance; FID 0 since the motions are the ground truth themselves).
pub fn shuffled_captions(truth: &[Vec<f64>], text: &[Vec<f64>]) -> TextMotionScores {
    let mut shifted = text.to_vec();
    shifted.rotate_left(1);
    scores(truth, &shifted, truth)
}

/// The ground truth of a dataset split as the evaluator sees it, beside two negative controls
/// that must score clearly lower.
#[derive(Clone, Debug, Serialize)]
pub struct GroundTruthReport {
    pub split: String,
    pub motions: usize,
    /// Each clip against its own caption; FID of the set against itself.
    pub ground_truth: TextMotionScores,
    /// Each clip against the next clip's caption: R-precision at chance (3/32 for top-3).
    pub shuffled_captions: TextMotionScores,
    /// Every clip replaced by the split's mean pose held for its length.
    pub mean_motion: TextMotionScores,
}

/// Every clip of `split` with at least the generator's shortest length (cut to its longest),
/// with its first caption, in an order shuffled with the reference's evaluation seed so that
/// each batch of 32 mixes labels.
pub fn ground_truth(
    dataset: &maskcontrol_data::humanml3d::Dataset,
    split: maskcontrol_data::humanml3d::Split,
    evaluator: &Evaluator,
    generator: &maskcontrol_pipeline::Generator,
) -> Result<GroundTruthReport> {
    use rand::SeedableRng;
    let lengths = generator.lengths();
    let mut ids = dataset.ids(split)?;
    rand::seq::SliceRandom::shuffle(ids.as_mut_slice(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(EVALUATION_SEED));
    let (mut motions, mut captions) = (Vec::new(), Vec::new());
    for id in &ids {
        let Some(caption) = dataset.captions(id)?.into_iter().find(|c| c.is_whole_clip()) else { continue };
        let mut features = dataset.features(id)?;
        if features.len() < lengths.min_frames {
            continue;
        }
        features.frames.truncate(lengths.max_frames);
        motions.push(features);
        captions.push(caption.text);
    }
    let refs: Vec<&str> = captions.iter().map(String::as_str).collect();
    let text = evaluator.texts(generator.embed(&refs)?);
    let truth = evaluator.motions(&motions);
    let frames: usize = motions.iter().map(Features::len).sum();
    let mut mean = [0.0; maskcontrol_motion::FEATURE_DIM];
    for frame in motions.iter().flat_map(|m| &m.frames) {
        mean.iter_mut().zip(frame).for_each(|(m, v)| *m += v / frames as f64);
    }
    let still: Vec<Features> = motions.iter().map(|m| Features { frames: vec![mean; m.len()] }).collect();
    Ok(GroundTruthReport {
        split: split.to_string(),
        motions: motions.len(),
        ground_truth: scores(&truth, &text, &truth),
        shuffled_captions: shuffled_captions(&truth, &text),
        mean_motion: scores(&truth, &text, &evaluator.motions(&still)),
    })
}
