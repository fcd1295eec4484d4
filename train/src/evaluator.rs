//! Training the text-motion evaluator (`train evaluator`): motion and text embeddings pulled
//! together by a symmetric InfoNCE loss, captions that two motions share not counted as
//! negatives (on label-generated captions, the same label).

use std::collections::{HashMap, HashSet};
use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_evaluator::{
    contrastive_loss, embed_inputs, embedding_rows, evaluator_input, EvaluatorConfig, TextMotionEvaluator, MOTION_FEATURES,
};
use maskcontrol_metrics::text_motion::{matching_score, r_precision, EVALUATION_SEED};
use maskcontrol_motion::{Features, Normalizer};
use maskcontrol_pipeline::model_dir::{set_text_encoder, write_component};
use maskcontrol_pipeline::text::TextEncoder;
use maskcontrol_pipeline::LengthRule;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{self, CaptionedData, OptimSection, RunSection};
use crate::harness::{self, RunOptions, Step, Task, TrainSummary};
use crate::rng::{generator, Stream};
use crate::t2m::{captioned_parts, embed_cached, no_captioned_motion};
use crate::{Result, TrainError};

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorLoss {
    /// InfoNCE temperature on cosine similarities.
    pub temperature: f64,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorTrainConfig {
    /// A preset (`paper`, `cpu`, `tiny`) and overrides.
    #[serde(default)]
    pub model: toml::Table,
    pub data: CaptionedData,
    pub loss: EvaluatorLoss,
    pub optim: OptimSection,
    pub run: RunSection,
}

impl EvaluatorTrainConfig {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Self = config::parse(text, origin)?;
        if c.data.batch_size < 2 || c.run.iterations == 0 {
            return Err(TrainError::Config(format!("{origin}: batch_size must be at least 2 and iterations positive")));
        }
        c.data.check(false, origin)?;
        if c.data.train_share != 1.0 {
            return Err(TrainError::Config(format!("{origin}: [data] train_share: the evaluator trains on the whole split; remove it")));
        }
        if c.loss.temperature <= 0.0 {
            return Err(TrainError::Config(format!("{origin}: [loss] temperature must be positive")));
        }
        Ok(c)
    }
}

pub const EVALUATOR_PRESETS: fn() -> Vec<(&'static str, EvaluatorConfig)> =
    || vec![("paper", EvaluatorConfig::paper()), ("cpu", EvaluatorConfig::cpu()), ("tiny", EvaluatorConfig::tiny())];

/// Captioned motions of one split, normalised, without the foot contacts.
pub struct CaptionedMotions {
    /// `[frames][MOTION_FEATURES]`, flattened.
    pub motions: Vec<Vec<f32>>,
    /// Indices into `embeddings` of each motion's captions.
    pub captions: Vec<Vec<usize>>,
    /// `[captions][dim]`, flattened.
    pub embeddings: Vec<f32>,
    pub dim: usize,
}

/// One batch: motions `[b, frames, MOTION_FEATURES]` zero-padded, their lengths, the chosen
/// captions' embeddings `[b, dim]` and which pairs share a caption.
pub struct EvalBatch {
    pub motion: Vec<f32>,
    pub frames: usize,
    pub lengths: Vec<usize>,
    pub text: Vec<f32>,
    pub excluded: Vec<bool>,
}

impl CaptionedMotions {
    pub fn load(
        dataset: &Dataset,
        split: Split,
        normalizer: &Normalizer,
        encoder: &TextEncoder,
        lengths: LengthRule,
        cache: &Path,
        device: &Device,
    ) -> Result<Self> {
        let mut index: HashMap<String, usize> = HashMap::new();
        let mut texts: Vec<String> = Vec::new();
        let mut index_of = |text: &str| -> usize {
            *index.entry(text.to_string()).or_insert_with(|| {
                texts.push(text.to_string());
                texts.len() - 1
            })
        };
        let (mut motions, mut captions) = (Vec::new(), Vec::new());
        for id in dataset.ids(split)? {
            let features = dataset.features(&id)?;
            for (_, range, caps) in captioned_parts(&id, features.len(), dataset.captions(&id)?, &mut index_of) {
                if caps.is_empty() || !lengths.keeps_clip(range.len()) {
                    continue;
                }
                let part = Features { frames: features.frames[range].to_vec() };
                motions.push(evaluator_input(&normalizer.normalize(&part)));
                captions.push(caps);
            }
        }
        if motions.is_empty() {
            return Err(no_captioned_motion(dataset, split, lengths));
        }
        let embeddings = embed_cached(encoder, &texts, Some(cache), device)?;
        Ok(Self { motions, captions, embeddings, dim: encoder.dim() })
    }

    pub fn len(&self) -> usize {
        self.motions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.motions.is_empty()
    }

    fn frames(&self, i: usize) -> usize {
        self.motions[i].len() / MOTION_FEATURES
    }

    /// `(motion, caption, start, length)` picks assembled into a batch.
    fn assemble(&self, picks: &[(usize, usize, usize, usize)]) -> EvalBatch {
        let frames = picks.iter().map(|p| p.3).max().unwrap_or(0);
        let b = picks.len();
        let mut motion = vec![0.0; b * frames * MOTION_FEATURES];
        let mut text = Vec::with_capacity(b * self.dim);
        for (k, &(i, caption, start, len)) in picks.iter().enumerate() {
            let src = &self.motions[i][start * MOTION_FEATURES..(start + len) * MOTION_FEATURES];
            motion[k * frames * MOTION_FEATURES..][..src.len()].copy_from_slice(src);
            text.extend_from_slice(&self.embeddings[caption * self.dim..(caption + 1) * self.dim]);
        }
        let sets: Vec<HashSet<usize>> = picks.iter().map(|p| self.captions[p.0].iter().copied().collect()).collect();
        let excluded = (0..b * b).map(|e| e / b != e % b && !sets[e / b].is_disjoint(&sets[e % b])).collect();
        EvalBatch { motion, frames, lengths: picks.iter().map(|p| p.3).collect(), text, excluded }
    }

    /// Random motions with a random caption each, cropped half the time to a random window of
    /// at least half the motion (and `min_frames`), so that the evaluator does not tell a motion
    /// by its length.
    pub fn random_batch(&self, rng: &mut ChaCha8Rng, batch: usize, min_frames: usize) -> EvalBatch {
        let picks: Vec<_> = (0..batch)
            .map(|_| {
                let i = rng.random_range(0..self.len());
                let caption = self.captions[i][rng.random_range(0..self.captions[i].len())];
                let frames = self.frames(i);
                let shortest = (frames / 2).max(min_frames).min(frames);
                let len = if rng.random::<f64>() < 0.5 { frames } else { rng.random_range(shortest..=frames) };
                (i, caption, rng.random_range(0..=frames - len), len)
            })
            .collect();
        self.assemble(&picks)
    }

    /// Every motion once, in a fixed shuffled order (as the literature's shuffled test loader):
    /// batches of 32 in this order mix labels.
    pub fn fixed_order(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(EVALUATION_SEED));
        order
    }
}

impl EvalBatch {
    pub fn size(&self) -> usize {
        self.lengths.len()
    }

    pub fn tensors(&self, text_dim: usize, device: &Device) -> (Tensor<3>, Tensor<2>, Tensor<2, Bool>) {
        let b = self.size();
        (
            Tensor::from_data(TensorData::new(self.motion.clone(), [b, self.frames, MOTION_FEATURES]), device),
            Tensor::from_data(TensorData::new(self.text.clone(), [b, text_dim]), device),
            Tensor::from_data(TensorData::new(self.excluded.clone(), [b, b]), device),
        )
    }
}

/// Text and motion embeddings of every motion of `set`, whole, with its first caption, in
/// [`CaptionedMotions::fixed_order`].
pub fn embed_all(model: &TextMotionEvaluator, set: &CaptionedMotions, device: &Device) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let order = set.fixed_order();
    let inputs: Vec<Vec<f32>> = order.iter().map(|&i| set.motions[i].clone()).collect();
    let text: Vec<f32> = order.iter().flat_map(|&i| set.embeddings[set.captions[i][0] * set.dim..][..set.dim].iter().copied()).collect();
    let text = Tensor::<2>::from_data(TensorData::new(text, [order.len(), set.dim]), device);
    (embedding_rows(model.embed_text(text)), embed_inputs(model, &inputs, device))
}

pub struct EvaluatorTask {
    config: EvaluatorTrainConfig,
    model_config: EvaluatorConfig,
    normalizer: Normalizer,
    text_encoder: String,
    train: CaptionedMotions,
    val: Option<CaptionedMotions>,
}

impl EvaluatorTask {
    pub fn new(config: &EvaluatorTrainConfig, device: &Device) -> Result<Self> {
        let inner = device.clone().inner();
        let mut model_config: EvaluatorConfig = config::model_from_section(&config.model, &EVALUATOR_PRESETS())?;
        model_config.max_frames = config.data.max_frames;
        let dataset = Dataset::open(&config.data.dataset)?;
        let normalizer = dataset.normalizer()?;
        let encoder_dir = config.data.text_encoder.clone().unwrap_or_else(maskcontrol_pipeline::home::default_text_encoder);
        let encoder = TextEncoder::load(&encoder_dir, &inner)?;
        if encoder.dim() != model_config.text_dim {
            return Err(TrainError::Config(format!(
                "the text encoder {} gives {}-d embeddings, but [model] text_dim is {}",
                encoder_dir.display(),
                encoder.dim(),
                model_config.text_dim
            )));
        }
        let lengths = LengthRule { min_frames: config.data.min_frames.max(4), max_frames: config.data.max_frames, multiple: 1 };
        let cache = config.run.out.join("text-cache");
        let train = CaptionedMotions::load(&dataset, Split::Train, &normalizer, &encoder, lengths, &cache.join("train"), &inner)?;
        let val = CaptionedMotions::load(&dataset, Split::Val, &normalizer, &encoder, lengths, &cache.join("val"), &inner).ok();
        Ok(Self { config: config.clone(), model_config, normalizer, text_encoder: encoder.name.clone(), train, val })
    }
}

impl Task for EvaluatorTask {
    type Model = TextMotionEvaluator;

    fn init(&self, device: &Device) -> Result<TextMotionEvaluator> {
        Ok(self.model_config.init(device))
    }

    fn step(&self, model: &TextMotionEvaluator, iteration: u64, seed: u64, device: &Device) -> Result<Step<TextMotionEvaluator>> {
        let mut rng = generator(seed, iteration, Stream::Data);
        let batch = self.train.random_batch(&mut rng, self.config.data.batch_size, self.config.data.min_frames.max(4));
        let (motion, text, excluded) = batch.tensors(self.train.dim, device);
        let loss =
            contrastive_loss(model.embed_text(text), model.embed_motion(motion, &batch.lengths), excluded, self.config.loss.temperature);
        Ok(Step { loss, logs: vec![], after: None })
    }

    fn validate(&self, model: &TextMotionEvaluator, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        let Some(val) = &self.val else { return Ok(None) };
        let model = model.valid();
        let (text, motion) = embed_all(&model, val, &device.clone().inner());
        let r = r_precision(&text, &motion).unwrap_or([0.0; 3]);
        let matching = matching_score(&text, &motion).unwrap_or(0.0);
        // The negative control: each text against the next text's motion.
        let mut shuffled = motion.clone();
        shuffled.rotate_left(1);
        let chance = r_precision(&text, &shuffled).unwrap_or([0.0; 3]);
        Ok(Some((
            serde_json::json!({
                "r_precision_top1": r[0], "r_precision_top2": r[1], "r_precision_top3": r[2],
                "matching_score": matching, "shuffled_r_precision_top3": chance[2], "motions": val.len(),
            }),
            format!("val R-precision top-1 {:.3} top-3 {:.3} (shuffled {:.3}), matching {matching:.3}", r[0], r[2], chance[2]),
        )))
    }

    fn save(&self, out: &Path, model: &TextMotionEvaluator) -> Result<()> {
        write_component(out, &self.model_config, model, &self.normalizer, Some(&self.config.data.dataset), None)?;
        Ok(set_text_encoder(out, &self.text_encoder, self.train.dim)?)
    }
}

pub fn train_evaluator(text: &str, config: &EvaluatorTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = EvaluatorTask::new(config, &options.device)?;
    harness::train(&task, text, &config.optim, &config.run, options)
}
