//! Text-to-motion generation with a model folder: text -> base tokens (iterative unmasking on
//! a fixed canvas) -> residual tokens -> latent -> decoder -> features.
//!
//! Every request carries its own seed and is generated on the same 49-token canvas with its own
//! random stream, so its motion depends on its text, length and seed alone: not on the other
//! requests of the batch, nor on what ran before in the process.

use std::path::Path;
use std::time::Instant;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_control::{
    optimize_latent, polish_features, settle_body, BodySettings, ErrorTrace, LogitsOptimization, Objective, OptimizationConfig,
    StageReport, StepTrace,
};
use maskcontrol_mmm::generate::{
    generate_residual, padding_mask, unmask, BaseOutput, GenerationConfig, MaskedModel, NoHook, Sampling, StepHook,
};
use maskcontrol_mmm::{MaskTransformer, ResidualTransformer, SampleRngs};
use maskcontrol_motion::features::FOOT_CONTACTS;
use maskcontrol_motion::process::features_in_place;
use maskcontrol_motion::tensor::recover_from_ric;
use maskcontrol_motion::ControlTargets;
use maskcontrol_motion::{recover_from_ric as recover_from_ric_host, Features, Joints, FEATURE_DIM, NUM_JOINTS};
use maskcontrol_regularizer::{ControlBranch, LogitsRegularizer, Regularized, RegularizerSettings};
use maskcontrol_rvq::{DifferentiableExpectation, RvqVae};

use crate::control_file::ControlInput;
use crate::lengths::LengthRule;
use crate::model_dir::{Component, ModelDir};
use crate::report::{ControlReport, Iterations, Run, Seconds};
use crate::tensors::floats;
use crate::text::TextEncoder;
use crate::{PipelineError, Result};

/// One motion to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    pub text: String,
    /// Length in frames (legal for [`Generator::lengths`]).
    pub frames: usize,
    /// Seed of this motion's random stream.
    pub seed: u64,
}

/// A motion generated under control: its features (HumanML3D's canonical frame), its joints
/// in the control input's frame, and what its control did.
#[derive(Clone, Debug)]
pub struct ControlledMotion {
    pub features: Features,
    pub joints: Joints,
    pub report: ControlReport,
    /// The target errors along the final optimisation (empty when it is off).
    pub final_trace: ErrorTrace,
    /// What each unmasking step's logits gave (empty unless [`Generator::with_step_trace`]).
    pub step_trace: StepTrace,
    /// With the body stage on, the motion as decoded before it (features and joints, in the
    /// same frame): the paper's method, for the evaluation's row without the stage.
    pub decoded: Option<(Features, Joints)>,
}

/// Requests per forward pass: they do not influence each other, this only bounds memory.
const CHUNK: usize = 32;

/// The models a [`Generator`] runs.
pub struct Parts {
    pub vq: RvqVae,
    pub mmm: MaskTransformer,
    pub residual: Option<ResidualTransformer>,
    /// The regularizer's branch and the joints its control signal carries.
    pub regularizer: Option<(ControlBranch, Vec<usize>)>,
    pub normalizer: maskcontrol_motion::Normalizer,
    pub encoder: TextEncoder,
}

/// Everything generation needs, loaded once.
pub struct Generator {
    mmm: MaskTransformer,
    residual: Option<ResidualTransformer>,
    /// The Logits Regularizer and the joints its control signal carries, when the folder has one.
    regularizer: Option<(LogitsRegularizer, Vec<usize>)>,
    decode: DifferentiableExpectation,
    encoder: TextEncoder,
    lengths: LengthRule,
    device: Device,
    regularizer_settings: RegularizerSettings,
    trace_steps: bool,
}

impl Generator {
    /// Load a model folder (it must hold `vq` and `mmm`; `residual` is used when present) and
    /// the sentence encoder its transformers were trained with.
    pub fn load(model: &Path, text_encoder: &Path, device: &Device) -> Result<Self> {
        let dir = ModelDir::open(model)?;
        dir.check_consistency()?;
        let encoder = TextEncoder::load(text_encoder, device)?;
        if let Some(info) = &dir.manifest.text_encoder {
            if info.dim != encoder.dim() {
                return Err(PipelineError::Model(format!(
                    "{}: the model was trained on {}-d {} embeddings, but {} gives {}-d ones",
                    model.display(),
                    info.dim,
                    info.name,
                    text_encoder.display(),
                    encoder.dim()
                )));
            }
        }
        let residual = if dir.has("residual") { Some(dir.load::<ResidualTransformer>(device)?) } else { None };
        let vq = dir.load::<RvqVae>(device)?;
        let mmm = dir.load::<MaskTransformer>(device)?;
        let mut settings = RegularizerSettings::default();
        let regularizer = match dir.has(ControlBranch::NAME) {
            true => {
                let config = dir.config::<ControlBranch>()?;
                settings.guidance = config.guidance.unwrap_or_default();
                Some((dir.load_as::<ControlBranch>(&config, device)?, config.joints))
            }
            false => None,
        };
        let parts = Parts { vq, mmm, residual, regularizer, normalizer: dir.normalizer()?, encoder };
        // The folder's branch says how guidance applies it (chosen on val for that branch).
        Ok(Self::from_parts(parts, device).with_regularizer_settings(settings))
    }

    /// A generator from models in memory (random weights for benchmarks, or trained ones), in
    /// inference mode.
    pub fn from_parts(parts: Parts, device: &Device) -> Self {
        let Parts { vq, mmm, residual, regularizer, normalizer, encoder } = parts;
        let (vq, mmm) = (vq.valid(), mmm.valid());
        let regularizer = regularizer.map(|(branch, joints)| (LogitsRegularizer::new(mmm.clone(), branch.valid()), joints));
        Self {
            lengths: LengthRule::humanml3d(vq.downsampling()),
            residual: residual.map(|r| r.valid()),
            regularizer,
            decode: DifferentiableExpectation::new(vq, &normalizer, device),
            mmm,
            encoder,
            device: device.clone(),
            regularizer_settings: RegularizerSettings::default(),
            trace_steps: false,
        }
    }

    /// How the Logits Regularizer reads its inputs: the model folder's guidance, otherwise the
    /// reference's.
    pub fn regularizer_settings(&self) -> RegularizerSettings {
        self.regularizer_settings
    }

    /// How the Logits Regularizer reads its inputs (the reference's by default).
    pub fn with_regularizer_settings(mut self, settings: RegularizerSettings) -> Self {
        self.regularizer_settings = settings;
        self
    }

    /// Record what every unmasking step's logits give in each [`ControlledMotion::step_trace`]
    /// (a decoder pass per step).
    pub fn with_step_trace(mut self, on: bool) -> Self {
        self.trace_steps = on;
        self
    }

    /// The Logits Regularizer bound to `targets` (`None` without one), as the unmasking loop
    /// runs it.
    pub fn regularized<'a>(&'a self, targets: &'a ControlTargets) -> Option<Regularized<'a>> {
        let settings = self.regularizer_settings;
        self.regularizer.as_ref().map(|(model, joints)| Regularized {
            model,
            des: &self.decode,
            targets,
            joints,
            temperature: 1.0,
            settings,
        })
    }

    pub fn residual(&self) -> Option<&ResidualTransformer> {
        self.residual.as_ref()
    }

    /// The joints the folder's Logits Regularizer controls; `None` without one.
    pub fn regularizer_joints(&self) -> Option<&[usize]> {
        self.regularizer.as_ref().map(|(_, j)| j.as_slice())
    }

    /// One motion per request, steered towards its control input: by the Logits Regularizer
    /// when `regularize` and the folder has one (else the plain base follows the text alone),
    /// then by Logits Optimization as `optimization` says (per-step logits, final latent,
    /// polish). Targets are in the control input's frame: a frame-0 pelvis target moves the
    /// canonical start there ([`ControlInput::start_offset`]), and the joints come back in that
    /// frame. `progress` hears of every optimisation iteration.
    pub fn generate_controlled(
        &self,
        requests: &[Request],
        controls: &[ControlInput],
        config: &GenerationConfig,
        regularize: bool,
        optimization: &OptimizationConfig,
        progress: maskcontrol_control::Progress<'_>,
    ) -> Result<Vec<ControlledMotion>> {
        assert_eq!(requests.len(), controls.len(), "one control input per request");
        for (r, c) in requests.iter().zip(controls) {
            c.check_length(r.frames, &format!("the control of \"{}\"", r.text))?;
        }
        let offsets: Vec<[f32; 3]> = controls.iter().map(ControlInput::start_offset).collect();
        let canonical: Vec<ControlInput> = controls.iter().zip(&offsets).map(|(c, o)| c.shifted(*o)).collect();
        self.check_lengths(requests)?;
        let frames = self.lengths.canvas_tokens() * self.lengths.multiple;
        let mut out = Vec::with_capacity(requests.len());
        for (first, (chunk, shifted)) in (0..).step_by(CHUNK).zip(requests.chunks(CHUNK).zip(canonical.chunks(CHUNK))) {
            let objective = Objective {
                targets: self.targets(shifted, frames),
                obstacles: shifted.iter().map(|c| c.obstacles.clone()).collect(),
                floor: shifted.iter().map(|c| c.floor).collect(),
                weights: shifted.iter().map(|c| c.weights).collect(),
                lengths: chunk.iter().map(|r| r.frames).collect(),
            };
            let regularizer = self.regularizer.as_ref().filter(|_| regularize);
            let clock = Instant::now();
            let mut hook = LogitsOptimization {
                des: &self.decode,
                objective: &objective,
                config: *optimization,
                seeds: chunk.iter().map(|r| r.seed).collect(),
                progress: &mut *progress,
                reports: vec![],
                step_traces: self.trace_steps.then(|| vec![StepTrace::default(); chunk.len()]),
            };
            let latent = match self.regularized(&objective.targets).filter(|_| regularize) {
                Some(regularized) => self.chunk_latent(&regularized, &mut hook, chunk, config)?,
                None => self.chunk_latent(&self.mmm, &mut hook, chunk, config)?,
            };
            let steps = std::mem::take(&mut hook.reports);
            let mut step_traces = hook.step_traces.take().unwrap_or_default().into_iter();
            drop(hook);
            // f64's `sum` of no steps is -0.0, which the report printed as such.
            let step_seconds = if steps.is_empty() { 0.0 } else { steps.iter().map(|r| r.seconds).sum() };
            let generation_seconds = clock.elapsed().as_secs_f64() - step_seconds;
            let (latent, last) = match optimization.final_iters {
                0 => (latent, StageReport::default()),
                _ => optimize_latent(&self.decode, latent, &objective, &optimization.latent_stage(), &mut *progress),
            };
            let raw = self.decode.raw_features(latent);
            let (raw, polish) = match optimization.polish_iters {
                0 => (raw, StageReport::default()),
                _ => polish_features(raw, &objective, optimization, &mut *progress),
            };
            let decoded = match optimization.body.is_on() {
                true => Some(self.crop(floats(raw.clone())?, &objective.lengths)?),
                false => None,
            };
            let mut decoded = decoded.into_iter().flatten();
            let (settled, body) = self.settle_batch(raw, &objective, optimization, &mut *progress)?;
            let terms = body.terms;
            let share = 1.0 / chunk.len() as f64;
            for (k, (features, joints)) in settled.into_iter().enumerate() {
                let step_iterations: Vec<usize> = steps.iter().map(|r| r.iterations[k]).collect();
                let final_latent = last.iterations.get(k).copied().unwrap_or(0);
                let request = &chunk[k];
                let run = Run {
                    text: request.text.clone(),
                    frames: request.frames,
                    seed: request.seed,
                    regularized: regularizer.is_some(),
                    terms: terms[k].clone(),
                    iterations: Iterations {
                        total: step_iterations.iter().sum::<usize>() + final_latent,
                        per_step: step_iterations,
                        final_latent,
                        polish: polish.iterations.get(k).copied().unwrap_or(0),
                        body: body.report.iterations.get(k).copied().unwrap_or(0),
                    },
                    seconds: Seconds {
                        generation: generation_seconds * share,
                        step_optimization: step_seconds * share,
                        final_optimization: last.seconds * share,
                        polish: polish.seconds * share,
                        body: body.report.seconds * share,
                        total: (generation_seconds + step_seconds + last.seconds + polish.seconds + body.report.seconds) * share,
                    },
                };
                let joints = in_frame_of(joints, offsets[first + k]);
                let report = ControlReport::new(&controls[first + k], &joints, optimization, run);
                out.push(ControlledMotion {
                    features,
                    joints,
                    report,
                    final_trace: last.traces.get(k).cloned().unwrap_or_default(),
                    step_trace: step_traces.next().unwrap_or_default(),
                    decoded: decoded.next().map(|f| (in_frame_of(recover_from_ric_host(&f), offsets[first + k]), f)).map(|(j, f)| (f, j)),
                });
            }
        }
        Ok(out)
    }

    /// The body stage ([`settle_body`]) on decoded features `raw` `[b, canvas frames, 263]`
    /// under `objective`: each sample's features and joints (canonical frame, cropped to its
    /// length), what the stage did and the objective's terms on the result. With the stage on,
    /// the features are re-derived from the settled joints ([`features_in_place`]) so that
    /// they describe the motion returned; off, they and the joints are the decoder's.
    fn settle_batch(
        &self,
        raw: Tensor<3>,
        objective: &Objective,
        optimization: &OptimizationConfig,
        progress: maskcontrol_control::Progress<'_>,
    ) -> Result<(Vec<(Features, Joints)>, Settled)> {
        let contacts = raw.clone().narrow(2, FOOT_CONTACTS.start, FOOT_CONTACTS.len());
        let body = &optimization.body;
        let (joints, report) = settle_body(recover_from_ric(raw.clone()), contacts, objective, body, optimization, progress);
        let terms = objective.evaluate(joints.clone()).terms;
        let motions = if body.is_on() {
            let frames = joints.dims()[1];
            let flat = floats(joints)?;
            let model_error = |e: maskcontrol_motion::MotionError| PipelineError::Model(format!("the settled motion: {e}"));
            objective
                .lengths
                .iter()
                .enumerate()
                .map(|(k, len)| {
                    let start = k * frames * NUM_JOINTS * 3;
                    let joints = Joints::from_flat(&flat[start..start + len * NUM_JOINTS * 3]).map_err(model_error)?;
                    Ok((features_in_place(&joints).map_err(model_error)?, joints))
                })
                .collect::<Result<Vec<_>>>()?
        } else {
            self.crop(floats(raw)?, &objective.lengths)?.into_iter().map(|f| (recover_from_ric_host(&f), f)).map(|(j, f)| (f, j)).collect()
        };
        Ok((motions, Settled { report, terms }))
    }

    /// The body stage ([`settle_body`]) on text-only motions `features` (the decoder's, as
    /// [`Generator::generate`] returns them): each one's features and joints, with no targets
    /// to keep (the floor always holds).
    pub fn settle(
        &self,
        features: &[Features],
        body: &BodySettings,
        progress: maskcontrol_control::Progress<'_>,
    ) -> Result<Vec<(Features, Joints)>> {
        let mut out = Vec::with_capacity(features.len());
        for chunk in features.chunks(CHUNK) {
            let frames = chunk.iter().map(Features::len).max().unwrap_or(0).max(2);
            let mut flat = vec![0f32; chunk.len() * frames * FEATURE_DIM];
            for (k, f) in chunk.iter().enumerate() {
                for (t, row) in f.frames.iter().enumerate() {
                    flat[(k * frames + t) * FEATURE_DIM..][..FEATURE_DIM].iter_mut().zip(row).for_each(|(a, b)| *a = *b as f32);
                }
            }
            let b = chunk.len();
            let raw = Tensor::<3>::from_data(TensorData::new(flat, [b, frames, FEATURE_DIM]), &self.device);
            let objective = Objective {
                targets: ControlTargets::new(
                    Tensor::zeros([b, frames, NUM_JOINTS, 3], &self.device),
                    Tensor::<3>::zeros([b, frames, NUM_JOINTS], &self.device).equal_elem(1.0),
                ),
                obstacles: vec![vec![]; b],
                floor: vec![true; b],
                weights: vec![Default::default(); b],
                lengths: chunk.iter().map(Features::len).collect(),
            };
            let optimization = OptimizationConfig { body: *body, ..OptimizationConfig::preset(maskcontrol_control::Preset::Accurate) };
            out.extend(self.settle_batch(raw, &objective, &optimization, &mut *progress)?.0);
        }
        Ok(out)
    }

    /// Control targets `[b, frames, 22, 3]` on the canvas.
    pub fn targets(&self, controls: &[ControlInput], frames: usize) -> ControlTargets {
        let (mut positions, mut mask) = (Vec::new(), Vec::new());
        for c in controls {
            let (p, m) = c.dense(frames);
            positions.extend(p);
            mask.extend(m);
        }
        let b = controls.len();
        ControlTargets::new(
            Tensor::from_data(TensorData::new(positions, [b, frames, NUM_JOINTS, 3]), &self.device),
            Tensor::from_data(TensorData::new(mask, [b, frames, NUM_JOINTS]), &self.device),
        )
    }

    /// The lengths this model generates.
    pub fn lengths(&self) -> LengthRule {
        self.lengths
    }

    pub fn mmm(&self) -> &MaskTransformer {
        &self.mmm
    }

    /// The frozen decode path (Differentiable Expectation Sampling).
    pub fn decode(&self) -> &DifferentiableExpectation {
        &self.decode
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Text embeddings `[n, dim]`.
    pub fn embed(&self, texts: &[&str]) -> Result<Tensor<2>> {
        let embeddings: Vec<f32> = self.encoder.embed(texts, 64, &self.device)?.into_iter().flatten().collect();
        Ok(Tensor::from_data(TensorData::new(embeddings, [texts.len(), self.encoder.dim()]), &self.device))
    }

    /// The requests' text embeddings, zeros (the unconditional input, as text dropout trained
    /// it) for a blank text: only a controlled request may have one, where the targets alone
    /// steer (a timeline's final pass on its blank canvas).
    fn embed_or_blank(&self, requests: &[Request]) -> Result<Tensor<2>> {
        let given: Vec<usize> = (0..requests.len()).filter(|&k| !requests[k].text.trim().is_empty()).collect();
        let texts: Vec<&str> = given.iter().map(|&k| requests[k].text.trim()).collect();
        let dim = self.encoder.dim();
        let mut rows = vec![0f32; requests.len() * dim];
        for (&k, e) in given.iter().zip(self.encoder.embed(&texts, 64, &self.device)?) {
            rows[k * dim..(k + 1) * dim].copy_from_slice(&e);
        }
        Ok(Tensor::from_data(TensorData::new(rows, [requests.len(), dim]), &self.device))
    }

    /// Raw features of one motion per request, each `frames` long.
    pub fn generate(&self, requests: &[Request], config: &GenerationConfig) -> Result<Vec<Features>> {
        self.generate_with(&self.mmm, &mut NoHook, requests, config)
    }

    /// [`Self::generate`] with another model in the unmasking loop (the regularized one) and a
    /// hook on each step's logits.
    pub fn generate_with(
        &self,
        model: &dyn MaskedModel,
        hook: &mut dyn StepHook,
        requests: &[Request],
        config: &GenerationConfig,
    ) -> Result<Vec<Features>> {
        self.check_requests(requests)?;
        let mut out = Vec::with_capacity(requests.len());
        for chunk in requests.chunks(CHUNK) {
            out.extend(self.generate_chunk(model, hook, chunk, config)?);
        }
        Ok(out)
    }

    /// An oracle for the Logits Regularizer: each request's motion with the base layer set to
    /// the codes of its clip `truth` (raw features, `frames` long) and the residual layers
    /// generated from them and the text as usual. The branch steers the base layer only, so no
    /// branch gets closer to a clip than its own codes with these residual layers: their
    /// control error bounds what a regularizer can reach without optimisation.
    pub fn generate_on_true_base(&self, requests: &[Request], truth: &[Features], config: &GenerationConfig) -> Result<Vec<Features>> {
        self.check_requests(requests)?;
        if truth.len() != requests.len() {
            return Err(PipelineError::Input(format!("{} clips for {} requests", truth.len(), requests.len())));
        }
        let codes = self.decode.num_codes();
        let mut out = Vec::with_capacity(requests.len());
        for (request, clip) in requests.iter().zip(truth) {
            let frames = request.frames;
            if clip.len() < frames {
                return Err(PipelineError::Input(format!("\"{}\": its clip has {} frames, not {frames}", request.text, clip.len())));
            }
            let clip = Features { frames: clip.frames[..frames].to_vec() };
            let raw = Tensor::<3>::from_data(TensorData::new(clip.to_flat(), [1, frames, FEATURE_DIM]), &self.device);
            let ids = self.decode.tokenizer().encode(self.decode.normalize(raw));
            let n = ids.dims()[1];
            let base_ids = ids.slice([0..1, 0..n, 0..1]).reshape([1, n]);
            // Logits whose softmax is the code itself: the latent decodes exactly these codes.
            let logits = base_ids.clone().reshape([n]).one_hot::<2>(codes).float().reshape([1, n, codes]) * 1e4;
            let base = BaseOutput { ids: base_ids, logits };
            let text = self.embed_or_blank(std::slice::from_ref(request))?;
            let mut rngs = SampleRngs::new(&[request.seed]);
            let residual = match &self.residual {
                Some(r) => generate_residual(r, &base, text, &[n], config, &mut rngs),
                None => vec![],
            };
            let latent = self.latent(&base, &residual, &[n], config);
            out.extend(self.crop(floats(self.decode.raw_features(latent))?, &[frames])?);
        }
        Ok(out)
    }

    fn check_requests(&self, requests: &[Request]) -> Result<()> {
        if requests.iter().any(|r| r.text.trim().is_empty()) {
            return Err(PipelineError::Input("a prompt's text is empty".into()));
        }
        self.check_lengths(requests)
    }

    fn check_lengths(&self, requests: &[Request]) -> Result<()> {
        for r in requests {
            if let Some(problem) = self.lengths.problem(r.frames) {
                return Err(PipelineError::Input(format!("\"{}\": {problem}", r.text)));
            }
        }
        Ok(())
    }

    fn generate_chunk(
        &self,
        model: &dyn MaskedModel,
        hook: &mut dyn StepHook,
        requests: &[Request],
        config: &GenerationConfig,
    ) -> Result<Vec<Features>> {
        let latent = self.chunk_latent(model, hook, requests, config)?;
        self.crop(floats(self.decode.raw_features(latent))?, &requests.iter().map(|r| r.frames).collect::<Vec<_>>())
    }

    /// The latent `[b, canvas, code_dim]` of a chunk (base layer, then residual layers).
    fn chunk_latent(
        &self,
        model: &dyn MaskedModel,
        hook: &mut dyn StepHook,
        requests: &[Request],
        config: &GenerationConfig,
    ) -> Result<Tensor<3>> {
        let text = self.embed_or_blank(requests)?;
        let seeds: Vec<u64> = requests.iter().map(|r| r.seed).collect();
        let mut rngs = SampleRngs::new(&seeds);
        let token_lens: Vec<usize> = requests.iter().map(|r| r.frames / self.lengths.multiple).collect();
        let canvas = self.lengths.canvas_tokens();
        let base = unmask(model, text.clone(), &token_lens, canvas, config, &mut rngs, hook);
        let residual = match &self.residual {
            Some(r) => generate_residual(r, &base, text, &token_lens, config, &mut rngs),
            None => vec![],
        };
        Ok(self.latent(&base, &residual, &token_lens, config))
    }

    /// Each request's frames of the decoded canvas (flat `[b, canvas frames, 263]`).
    fn crop(&self, decoded: Vec<f32>, lengths: &[usize]) -> Result<Vec<Features>> {
        let frames_total = decoded.len() / FEATURE_DIM / lengths.len().max(1);
        lengths
            .iter()
            .enumerate()
            .map(|(k, frames)| {
                let start = k * frames_total * FEATURE_DIM;
                Features::from_flat(&decoded[start..start + frames * FEATURE_DIM]).map_err(|e| PipelineError::Model(e.to_string()))
            })
            .collect()
    }

    /// The latent to decode: MaskControl decodes the expectation of the last logits (plus the
    /// residual codes), MoMask the sampled ids' codes.
    fn latent(&self, base: &BaseOutput, residual: &[Tensor<2, Int>], token_lens: &[usize], config: &GenerationConfig) -> Tensor<3> {
        let n = base.logits.dims()[1];
        let padding = padding_mask(token_lens, n, &self.device);
        let residual_latent = (!residual.is_empty()).then(|| self.decode.code_latent(residual, 1));
        match config.sampling {
            Sampling::SoftEmbedding => {
                self.decode.latent(base.logits.clone(), residual_latent.as_ref(), &padding, config.temperature, None)
            }
            Sampling::Ids => {
                let mut layers = vec![base.ids.clone()];
                layers.extend(residual.iter().cloned());
                maskcontrol_rvq::expectation::zero_padding(self.decode.code_latent(&layers, 0), &padding)
            }
        }
    }
}

/// What the body stage did to one batch, and the objective's terms after it.
struct Settled {
    report: StageReport,
    terms: Vec<maskcontrol_control::TermValues>,
}

/// `joints` moved by `offset`: from the canonical start frame back into a control input's.
fn in_frame_of(mut joints: Joints, offset: [f32; 3]) -> Joints {
    for p in joints.frames.iter_mut().flat_map(|pose| pose.iter_mut()) {
        p.iter_mut().zip(offset).for_each(|(v, o)| *v += f64::from(o));
    }
    joints
}
