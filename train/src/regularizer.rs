//! Training the Logits Regularizer (`train regularizer`; reference §5.3): the tokenizer and the
//! base masked transformer frozen, the control branch trained on
//! `xent * cross-entropy + ctrl * L1(decoded joints, targets)`.

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_mmm::masking::{cross_entropy, LossTokens};
use maskcontrol_mmm::{MaskTransformer, MaskTransformerConfig, SampleRngs};
use maskcontrol_motion::tensor::recover_from_ric;
use maskcontrol_motion::ControlTargets;
use maskcontrol_motion::FEATURE_DIM;
use maskcontrol_pipeline::model_dir::{copy_component, set_base, set_text_encoder, write_component, Component, ModelDir};
use maskcontrol_regularizer::masks::sample_masks;
use maskcontrol_regularizer::signal::current_from_ids;
use maskcontrol_regularizer::{control_signal, ControlBranch, ControlGuidance, ControlMode, LogitsRegularizerConfig};
use maskcontrol_rvq::DifferentiableExpectation;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::config::CaptionedData;
use crate::config::{self, OptimSection, RunSection};
use crate::harness::{self, RunOptions, Step, Task, TrainSummary};
use crate::rng::{generator, Stream};
use crate::t2m::Batch;
use crate::transformers::{corrupted, ids_tensor, Shared, T2mTrainConfig};
use crate::{Result, TrainError};

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RegularizerLoss {
    /// Weight of the cross-entropy on all tokens ("Logits Consistency Loss").
    pub xent: f64,
    /// Weight of the L1 control loss through the differentiable expectation ("Motion
    /// Consistency Loss").
    pub ctrl: f64,
    /// How the control loss decodes the logits (issue 37, hypothesis 1).
    #[serde(default)]
    pub decode: ControlDecode,
    /// Of the straight-through Gumbel softmax's backward pass.
    #[serde(default = "one")]
    pub temperature: f64,
    /// The classifier-free guidance scale the control loss sees (1: none, the reference's). At
    /// `s > 1` the control loss decodes `c_r + (s - 1) (c - u)`, the logits guidance `once`
    /// samples from at scale `s`, with the frozen base's text direction `c - u` held fixed; the
    /// cross-entropy stays on the branch's own `c_r`. Issue 37: CFG 4 drowns the change of a
    /// branch trained at scale 1, even one that has memorised its clips.
    #[serde(default = "one")]
    pub guidance: f64,
}

fn one() -> f64 {
    1.0
}

/// [`RegularizerLoss::decode`].
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ControlDecode {
    /// The reference's: the expectation `softmax(logits) @ codebook` at temperature 1, no
    /// noise. A flat mixture whose expectation lands on the target lowers it as much as a sharp
    /// prediction does, though the codes sampled from it do not land there.
    #[default]
    Expectation,
    /// One code per position drawn by Gumbel-max, as the sampler commits it, with the Gumbel
    /// softmax's gradient (straight-through): the loss of what sampling would give.
    StraightThrough,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    /// How each sample's controlled joints and frames are drawn.
    pub mode: ControlMode,
    /// The share of samples whose every token is masked, as the sampler's first step sees them
    /// (not in the reference, whose cosine ratio masks every token of a 49-token sequence only
    /// for about one sample in eleven). The first step lays out the whole motion, so a branch
    /// that cannot steer from a blank sequence cannot steer at all (docs/results/regularizer.md, "The pelvis
    /// regularizer"). 0 is the reference's corruption.
    #[serde(default)]
    pub full_mask: f64,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegularizerTrainConfig {
    /// A preset (`paper`, `paper-trajectory`, `cpu`, `tiny`) and overrides of the branch's
    /// sizes; the base's sizes come from the model folder.
    #[serde(default)]
    pub model: toml::Table,
    /// `vq` names the model folder holding the tokenizer and the base masked transformer.
    pub data: CaptionedData,
    pub control: ControlSection,
    pub loss: RegularizerLoss,
    pub optim: OptimSection,
    pub run: RunSection,
}

impl RegularizerTrainConfig {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Self = config::parse(text, origin)?;
        if c.data.batch_size == 0 || c.run.iterations == 0 {
            return Err(TrainError::Config(format!("{origin}: batch_size and iterations must be positive")));
        }
        c.data.check(true, origin)?;
        if !(c.loss.guidance >= 1.0 && c.loss.guidance.is_finite()) {
            return Err(TrainError::Config(format!("{origin}: [loss] guidance is {}; give a scale of at least 1", c.loss.guidance)));
        }
        Ok(c)
    }
}

pub const REGULARIZER_PRESETS: fn() -> Vec<(&'static str, LogitsRegularizerConfig)> = || {
    vec![
        ("paper", LogitsRegularizerConfig::paper()),
        ("paper-trajectory", LogitsRegularizerConfig::paper_trajectory()),
        ("cpu", LogitsRegularizerConfig::cpu()),
        ("tiny", LogitsRegularizerConfig::tiny()),
    ]
};

/// The regularizer as a [`Task`]: the model the optimiser sees is the branch alone.
pub struct RegularizerTask {
    shared: Shared,
    config: RegularizerTrainConfig,
    model_config: LogitsRegularizerConfig,
    /// Frozen (no gradients, dropout off; reference §5.3 runs it in eval mode).
    base: MaskTransformer,
    des: DifferentiableExpectation,
    base_sha256: String,
}

impl RegularizerTask {
    pub fn new(config: &RegularizerTrainConfig, device: &Device) -> Result<Self> {
        let folder = ModelDir::open(config.data.tokenizer()?)?;
        folder.check_consistency()?;
        let base_config: MaskTransformerConfig = folder.config::<MaskTransformer>()?;
        let mut model_config: LogitsRegularizerConfig = config::model_from_section(&config.model, &REGULARIZER_PRESETS())?;
        model_config.base = base_config.clone();
        // The control loss under guidance decodes `c_r + (s - 1) (c - u)` = `u + s (c - u) + (c_r - c)`:
        // the logits guidance `once` samples from, which the folder then names for generation.
        if config.loss.guidance > 1.0 {
            model_config.guidance.get_or_insert(ControlGuidance::Once);
        }
        if model_config.joints.is_empty() || model_config.joints.iter().any(|j| *j >= 22) {
            return Err(TrainError::Config(format!("[model] joints {:?}: give HumanML3D joint indices 0..=21", model_config.joints)));
        }
        let t2m = T2mTrainConfig {
            model: Default::default(),
            data: config.data.clone(),
            optim: config.optim.clone(),
            loss: Default::default(),
            finetune: None,
            run: config.run.clone(),
        };
        let shared = Shared::load(&t2m, ControlBranch::NAME, base_config.num_codes, base_config.text_dim, true, device)?;
        let base = folder.load::<MaskTransformer>(device)?.freeze();
        let des = DifferentiableExpectation::new(folder.load_vq(device)?, &shared.normalizer, device);
        let base_sha256 = folder.entry(MaskTransformer::NAME)?.sha256.clone().map_or_else(
            || maskcontrol_pipeline::weights::sha256_file(&folder.root.join(&folder.entry(MaskTransformer::NAME)?.weights)),
            Ok,
        )?;
        Ok(Self { shared, config: config.clone(), model_config, base, des, base_sha256 })
    }

    /// Targets `[b, 4 n, 22, 3]`: the joints of each crop (recovered from the crop itself, so
    /// each starts at the origin as the generated motion does), and their control mask.
    fn targets(&self, batch: &Batch, uniform: &mut dyn FnMut() -> f64, device: &Device) -> ControlTargets {
        let per = self.shared.train.frames_per_token;
        let (b, frames) = (batch.size(), batch.n * per);
        let features = batch.features.clone().expect("the regularizer's samples keep their features");
        let joints = recover_from_ric(Tensor::from_data(TensorData::new(features, [b, frames, FEATURE_DIM]), device));
        let lengths: Vec<usize> = batch.lens.iter().map(|l| l * per).collect();
        let max_frames = self.shared.config.data.max_frames;
        let mask = sample_masks(self.config.control.mode, &lengths, frames, &self.model_config.joints, max_frames, uniform);
        ControlTargets::new(joints, Tensor::from_data(TensorData::new(mask, [b, frames, 22]), device))
    }

    /// The loss terms of one batch: (cross-entropy, accuracy, control L1 in metres), and the
    /// targets they were computed against.
    fn losses(
        &self,
        frozen: (&MaskTransformer, &DifferentiableExpectation),
        branch: &ControlBranch,
        batch: &Batch,
        rng: &mut rand_chacha::ChaCha8Rng,
        device: &Device,
    ) -> Result<(Tensor<1>, Tensor<1>, Tensor<1>, ControlTargets)> {
        let (base, des) = frozen;
        let (input, labels, padding) =
            corrupted(batch, self.shared.train.layers, &self.model_config.base, LossTokens::All, &mut || rng.random::<f64>(), device);
        let input = self.blank_some(input, &padding, &mut || rng.random::<f64>());
        let targets = self.targets(batch, &mut || rng.random::<f64>(), device);
        // No text dropout: the reference trains the branch with the model in eval mode.
        let text = batch.text_tensor(self.shared.train.dim, device);
        let signal = control_signal(&targets, current_from_ids(des, input.clone()), &self.model_config.joints);
        let embeddings = base.embed_ids(input);
        let logits = branch.logits(base, embeddings.clone(), text.clone(), padding.clone(), signal);
        let steered = match self.config.loss.guidance {
            s if s > 1.0 => logits.clone() + text_direction(base, embeddings, text, padding.clone()) * (s - 1.0),
            _ => logits.clone(),
        };
        let joints = match self.config.loss.decode {
            ControlDecode::Expectation => des.joints_of_logits(steered, None, &padding, 1.0, None),
            ControlDecode::StraightThrough => {
                let [b, n, c] = steered.dims();
                let seeds: Vec<u64> = (0..b).map(|_| rng.random::<u64>()).collect();
                let gumbel = SampleRngs::new(&seeds).gumbel_tensor(n, c, device);
                des.joints(des.straight_through_latent(steered, &padding, self.config.loss.temperature, gumbel))
            }
        };
        let l1 = control_l1(joints, &targets);
        let (ce, accuracy) = cross_entropy(logits, labels);
        Ok((ce, accuracy, l1, targets))
    }

    /// `input` `[b, n]` with every non-pad token of a `full_mask` share of the samples masked.
    fn blank_some(&self, input: Tensor<2, Int>, padding: &Tensor<2, Bool>, uniform: &mut dyn FnMut() -> f64) -> Tensor<2, Int> {
        let share = self.config.control.full_mask;
        if share <= 0.0 {
            return input;
        }
        let blank: Vec<bool> = (0..input.dims()[0]).map(|_| uniform() < share).collect();
        mask_samples(input, padding, &blank, self.model_config.base.mask_id())
    }

    /// The control L1 of the ground-truth base-layer codes of `batch`, decoded as the
    /// differentiable expectation decodes a perfect prediction: the floor the regularizer's
    /// control loss can reach without the residual layers.
    fn true_codes_l1(&self, des: &DifferentiableExpectation, batch: &Batch, targets: &ControlTargets, device: &Device) -> f64 {
        let (b, n) = (batch.size(), batch.n);
        let ids = ids_tensor(batch.layer(0, self.shared.train.layers, 0), b, n, device);
        let padding = maskcontrol_mmm::generate::padding_mask(&batch.lens, n, device);
        let latent = maskcontrol_rvq::expectation::zero_padding(des.code_latent(&[ids], 0), &padding);
        control_l1(des.joints(latent), targets).into_scalar::<f32>() as f64
    }
}

/// The frozen base's text direction `c - u` `[b, n, codes]`: its logits with the caption less
/// its logits with the null text, detached (guidance's pull, which the branch does not change).
fn text_direction(base: &MaskTransformer, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
    let uncond = base.forward_null_text(embeddings.clone(), &text, padding.clone());
    (base.forward_embeddings(embeddings, text, padding) - uncond).detach()
}

/// `input` `[b, n]` with the mask id at every non-pad position of the samples `blank` names.
fn mask_samples(input: Tensor<2, Int>, padding: &Tensor<2, Bool>, blank: &[bool], mask_id: usize) -> Tensor<2, Int> {
    let [b, n] = input.dims();
    let rows = Tensor::<1, Bool>::from_data(TensorData::new(blank.to_vec(), [b]), &input.device()).reshape([b, 1]).expand([b, n]);
    input.mask_fill(rows.bool_and(padding.clone().bool_not()), mask_id as i64)
}

/// Mean |joints - G| over the controlled entries (metres), `joints` `[b, frames, 22, 3]`.
fn control_l1(joints: Tensor<4>, targets: &ControlTargets) -> Tensor<1> {
    let w = targets.weights();
    ((joints - targets.positions.clone()).abs() * w.clone()).sum() / (w.sum() * 3.0).clamp_min(1.0)
}

impl Task for RegularizerTask {
    type Model = ControlBranch;

    fn init(&self, device: &Device) -> Result<ControlBranch> {
        Ok(ControlBranch::from_base(&self.base, &self.model_config, device))
    }

    fn step(&self, model: &ControlBranch, iteration: u64, seed: u64, device: &Device) -> Result<Step<ControlBranch>> {
        let batch = self.shared.train.random_batch(&mut generator(seed, iteration, Stream::Data), self.shared.config.data.batch_size);
        let mut rng = generator(seed, iteration, Stream::Model);
        let (ce, accuracy, l1, _) = self.losses((&self.base, &self.des), model, &batch, &mut rng, device)?;
        let loss = ce.clone() * self.config.loss.xent + l1.clone() * self.config.loss.ctrl;
        Ok(Step { loss, logs: vec![("accuracy", accuracy), ("cross_entropy", ce.detach()), ("control_l1", l1.detach())], after: None })
    }

    fn validate(&self, model: &ControlBranch, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        let Some(val) = &self.shared.val else { return Ok(None) };
        let model = model.valid();
        let inner = device.clone().inner();
        let (base, des) =
            (self.base.valid(), DifferentiableExpectation::new(self.des.tokenizer().valid(), &self.shared.normalizer, &inner));
        // The same corruption and masks at every validation.
        let mut rng = generator(0, 0, Stream::Model);
        let (mut ce, mut acc, mut l1, mut floor, mut count) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for batch in val.fixed_batches(32) {
            let (c, a, l, targets) = self.losses((&base, &des), &model, &batch, &mut rng, &inner)?;
            let w = batch.size() as f64;
            floor += self.true_codes_l1(&des, &batch, &targets, &inner) * w;
            ce += c.into_scalar::<f32>() as f64 * w;
            acc += a.into_scalar::<f32>() as f64 * w;
            l1 += l.into_scalar::<f32>() as f64 * w;
            count += w;
        }
        let (ce, acc, l1, floor) = (ce / count, acc / count, l1 / count, floor / count);
        Ok(Some((
            serde_json::json!({ "cross_entropy": ce, "accuracy": acc, "control_l1_m": l1, "true_codes_control_l1_m": floor, "samples": val.samples.len() }),
            format!(
                "val cross-entropy {ce:.3}, accuracy {:.1}%, control L1 {:.1} mm (true base codes {:.1} mm)",
                acc * 100.0,
                l1 * 1000.0,
                floor * 1000.0
            ),
        )))
    }

    fn save(&self, out: &Path, model: &ControlBranch) -> Result<()> {
        let from = self.config.data.tokenizer()?;
        copy_component(from, out, "vq")?;
        copy_component(from, out, MaskTransformer::NAME)?;
        if ModelDir::open(from)?.has("residual") {
            copy_component(from, out, "residual")?;
        }
        write_component(
            out,
            &self.model_config,
            model,
            &self.shared.normalizer,
            Some(&self.config.data.dataset),
            Some(self.shared.tokenizer.clone()),
        )?;
        set_base(out, ControlBranch::NAME, &self.base_sha256)?;
        Ok(set_text_encoder(out, &self.shared.text_encoder, self.shared.train.dim)?)
    }
}

pub fn train_regularizer(text: &str, config: &RegularizerTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = RegularizerTask::new(config, &options.device)?;
    harness::train(&task, text, &config.optim, &config.run, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blank_sample_is_masked_everywhere_but_its_padding() {
        let device = Device::flex();
        let input = Tensor::<2, Int>::from_data(TensorData::new(vec![1i64, 2, 9, 4, 5, 6], [2, 3]), &device);
        let padding = maskcontrol_mmm::generate::padding_mask(&[2, 3], 3, &device);
        let out = mask_samples(input, &padding, &[true, false], 7);
        assert_eq!(out.into_data().convert::<i64>().try_to_vec::<i64>().unwrap(), vec![7, 7, 9, 4, 5, 6]);
    }

    #[test]
    fn the_committed_regularizer_configs_parse() {
        for (name, text) in [
            ("regularizer.toml", include_str!("../../configs/cpu/regularizer.toml")),
            ("regularizer-straight-through.toml", include_str!("../../configs/cpu/regularizer-straight-through.toml")),
            ("regularizer-guided.toml", include_str!("../../configs/cpu/regularizer-guided.toml")),
            ("paper/regularizer.toml", include_str!("../../configs/paper/regularizer.toml")),
        ] {
            let c = RegularizerTrainConfig::parse(text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
            let straight = name.contains("straight") || name.contains("guided");
            assert_eq!(c.loss.decode == ControlDecode::StraightThrough, straight, "{name}");
            assert_eq!(c.loss.guidance, if name.contains("guided") { 4.0 } else { 1.0 }, "{name}");
        }
    }

    /// The straight-through config with `key = value` added after the text `after`: refused
    /// for each bad value, with the file and `key` named; accepted for `good`.
    fn check_refusals(after: &str, key: &str, bad: &[&str], good: &str) -> RegularizerTrainConfig {
        let text = include_str!("../../configs/cpu/regularizer-straight-through.toml");
        let with = |value: &str| text.replacen(after, &format!("{after}\n{key} = {value}"), 1);
        for value in bad {
            let e = RegularizerTrainConfig::parse(&with(value), "bad.toml").expect_err(value).to_string();
            assert!(e.contains("bad.toml") && e.contains(key), "{value}: {e}");
        }
        RegularizerTrainConfig::parse(&with(good), "good.toml").unwrap()
    }

    #[test]
    fn a_guidance_below_one_is_refused() {
        assert_eq!(check_refusals("temperature = 1.0", "guidance", &["0.5", "nan", "inf"], "4.0").loss.guidance, 4.0);
    }

    #[test]
    fn a_share_outside_zero_to_one_is_refused() {
        assert_eq!(check_refusals("max_frames = 196", "train_share", &["0", "1.5", "nan"], "0.5").data.train_share, 0.5);
    }
}
