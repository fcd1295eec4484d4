//! The regularized masked transformer: the frozen base plus its control branch.

use burn::prelude::*;
use maskcontrol_mmm::generate::{MaskedModel, StepInput};
use maskcontrol_mmm::nn::guided;
use maskcontrol_mmm::MaskTransformer;
use maskcontrol_rvq::DifferentiableExpectation;

use maskcontrol_motion::ControlTargets;

use crate::signal::{control_signal, current_from_logits};
use crate::{ControlBranch, ControlGuidance};

/// The base masked transformer and its trained control branch.
#[derive(Module, Debug)]
pub struct LogitsRegularizer {
    pub base: MaskTransformer,
    pub branch: ControlBranch,
}

impl LogitsRegularizer {
    pub fn new(base: MaskTransformer, branch: ControlBranch) -> Self {
        assert_eq!(base.trunk().layers().len(), branch.num_layers(), "branch and base have different layer counts");
        Self { base, branch }
    }

    /// Regularized logits `[b, n, codes]` (see [`ControlBranch::logits`]).
    pub fn forward(&self, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>, signal: Tensor<3>) -> Tensor<3> {
        self.branch.logits(&self.base, embeddings, text, padding, signal)
    }

    /// Classifier-free guidance with the control signal in both passes (reference §5.1: the
    /// signal is not dropped for the unconditional pass).
    pub fn forward_guided(
        &self,
        embeddings: Tensor<3>,
        text: Tensor<2>,
        padding: Tensor<2, Bool>,
        signal: Tensor<3>,
        scale: f64,
    ) -> Tensor<3> {
        guided(text, scale, |text, times| {
            let rep3 = |t: &Tensor<3>| Tensor::cat(vec![t.clone(); times], 0);
            self.forward(rep3(&embeddings), text, Tensor::cat(vec![padding.clone(); times], 0), rep3(&signal))
        })
    }

    /// Guided logits with the branch where `guidance` puts it ([`ControlGuidance`]).
    pub fn forward_guided_as(
        &self,
        guidance: ControlGuidance,
        embeddings: Tensor<3>,
        text: Tensor<2>,
        padding: Tensor<2, Bool>,
        signal: Tensor<3>,
        scale: f64,
    ) -> Tensor<3> {
        if guidance == ControlGuidance::Both || scale == 1.0 {
            return self.forward_guided(embeddings, text, padding, signal, scale);
        }
        let uncond = self.base.forward_null_text(embeddings.clone(), &text, padding.clone());
        let steered = self.forward(embeddings.clone(), text.clone(), padding.clone(), signal);
        match guidance {
            ControlGuidance::Conditional => uncond.clone() + (steered - uncond) * scale,
            _ => {
                let cond = self.base.forward_embeddings(embeddings, text, padding);
                uncond.clone() + (cond.clone() - uncond) * scale + (steered - cond)
            }
        }
    }
}

/// How a [`Regularized`] model reads its inputs at generation (the defaults are the
/// reference's; a model folder's branch may name its guidance).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegularizerSettings {
    pub guidance: ControlGuidance,
}

/// A regularizer bound to one request's targets, for the unmasking loop: each step decodes the
/// previous step's logits into the current estimate P and feeds `[(G - P) M ; G M]`.
pub struct Regularized<'a> {
    pub model: &'a LogitsRegularizer,
    pub des: &'a DifferentiableExpectation,
    /// On the generation canvas (`4 n` frames).
    pub targets: &'a ControlTargets,
    pub joints: &'a [usize],
    /// Of the softmax that turns the previous logits into P (reference: 1).
    pub temperature: f64,
    pub settings: RegularizerSettings,
}

impl MaskedModel for Regularized<'_> {
    fn base(&self) -> &MaskTransformer {
        &self.model.base
    }

    fn guided_logits(&self, input: &StepInput) -> Tensor<3> {
        // P decodes the padding's logits too: reading it as masked, as training does, changed
        // nothing (issue 37, hypothesis 5: 0.425 against 0.426 m on 130 val clips).
        let current = current_from_logits(self.des, input.previous_logits, input.is_mask, self.temperature);
        let signal = control_signal(self.targets, current, self.joints);
        let (embeddings, text, padding) = (input.embeddings.clone(), input.text.clone(), input.padding.clone());
        self.model.forward_guided_as(self.settings.guidance, embeddings, text, padding, signal, input.cond_scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::current_from_ids;
    use crate::LogitsRegularizerConfig;
    use burn::module::{ModuleVisitor, Param, ParamId};
    use burn::optim::GradientsParams;
    use burn::tensor::Distribution;
    use maskcontrol_mmm::generate::{padding_mask, unmask, GenerationConfig, NoHook};
    use maskcontrol_mmm::masking::cross_entropy;
    use maskcontrol_mmm::SampleRngs;
    use maskcontrol_mmm::TransformerSizes;
    use maskcontrol_motion::{Normalizer, FEATURE_DIM};
    use maskcontrol_rvq::RvqVaeConfig;

    fn tokenizer(device: &Device) -> DifferentiableExpectation {
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 32, FEATURE_DIM], Distribution::Normal(0.0, 1.0), device);
        let vq = config.init(device).initialize_codebooks(x);
        let mean = (0..FEATURE_DIM).map(|i| if i == 3 { 0.9 } else { 0.0 }).collect();
        DifferentiableExpectation::new(vq, &Normalizer::new(mean, vec![0.1; FEATURE_DIM]).unwrap(), device)
    }

    /// Tiny config whose base matches the tiny tokenizer's codes.
    fn config() -> LogitsRegularizerConfig {
        let mut c = LogitsRegularizerConfig::tiny();
        c.base.sizes = TransformerSizes { num_codes: RvqVaeConfig::tiny().num_codes, code_dim: 16, dropout: 0.0, ..c.base.sizes };
        c
    }

    fn random_targets(b: usize, frames: usize, density: f64, scale: f64, device: &Device) -> ControlTargets {
        let g = Tensor::<4>::random([b, frames, 22, 3], Distribution::Normal(0.0, scale), device);
        let m = Tensor::<3>::random([b, frames, 22], Distribution::Uniform(0.0, 1.0), device).lower_elem(density);
        ControlTargets::new(g, m)
    }

    fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn an_untrained_branch_leaves_the_base_logits_unchanged() {
        let device = Device::flex();
        device.seed(1);
        let config = config();
        let base = config.base.init(&device);
        let branch = ControlBranch::from_base(&base, &config, &device);
        let des = tokenizer(&device);
        let model = LogitsRegularizer::new(base, branch);
        let (b, n) = (3, 8);
        let ids = Tensor::<2>::random([b, n], Distribution::Uniform(0.0, 34.0), &device).int();
        let emb = model.base.embed_ids(ids);
        let text = Tensor::<2>::random([b, config.base.text_dim], Distribution::Normal(0.0, 1.0), &device);
        let padding = padding_mask(&[8, 5, 1], n, &device);
        let plain = model.base.forward_embeddings(emb.clone(), text.clone(), padding.clone());
        let plain_guided = model.base.forward_guided(emb.clone(), text.clone(), padding.clone(), 4.0, &maskcontrol_mmm::Injections::none());
        // Any control input: sparse or dense, near or far (up to 100 m), and raw noise.
        for (density, scale) in [(0.01, 1.0), (0.5, 10.0), (1.0, 100.0)] {
            let targets = random_targets(b, 4 * n, density, scale, &device);
            let current = des.joints(Tensor::random([b, n, 16], Distribution::Normal(0.0, 1.0), &device));
            let signal = control_signal(&targets, current, &config.joints);
            assert!(signal.clone().abs().max().into_scalar::<f32>() > 0.0);
            let reg = model.forward(emb.clone(), text.clone(), padding.clone(), signal.clone());
            assert!(max_diff(reg, plain.clone()) <= 1e-5);
            let reg_guided = model.forward_guided(emb.clone(), text.clone(), padding.clone(), signal.clone(), 4.0);
            assert!(max_diff(reg_guided, plain_guided.clone()) <= 1e-5);
            for guidance in [ControlGuidance::Conditional, ControlGuidance::Once] {
                let g = model.forward_guided_as(guidance, emb.clone(), text.clone(), padding.clone(), signal.clone(), 4.0);
                assert!(max_diff(g, plain_guided.clone()) <= 1e-5, "{guidance:?}");
            }
        }
        // The whole sampler: the same ids and logits with and without the branch.
        let targets = random_targets(b, 4 * n, 0.2, 1.0, &device);
        let regularized = Regularized {
            model: &model,
            des: &des,
            targets: &targets,
            joints: &config.joints,
            temperature: 1.0,
            settings: RegularizerSettings::default(),
        };
        let lens = [8, 5, 2];
        let generation = GenerationConfig::default();
        let a = unmask(&model.base, text.clone(), &lens, n, &generation, &mut SampleRngs::new(&[1, 2, 3]), &mut NoHook);
        let r = unmask(&regularized, text, &lens, n, &generation, &mut SampleRngs::new(&[1, 2, 3]), &mut NoHook);
        assert!(max_diff(a.logits, r.logits) <= 1e-5);
        assert_eq!(a.ids.into_data(), r.ids.into_data());
    }

    /// The ids of every float parameter of a module.
    struct Ids(Vec<ParamId>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id);
        }
    }
    /// Summed |gradient| over a module's parameters.
    struct GradSum<'a> {
        params: &'a GradientsParams,
        total: f32,
    }
    impl ModuleVisitor for GradSum<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self.params.get::<D>(param.id).expect("every branch parameter has a gradient");
            self.total += g.abs().sum().into_scalar::<f32>();
        }
    }
    fn ids<M: Module>(m: &M) -> Vec<ParamId> {
        let mut v = Ids(Vec::new());
        m.visit(&mut v);
        v.0
    }

    /// One training loss (reference §5.3) on random data: cross-entropy plus the L1 control
    /// loss through the differentiable expectation.
    fn loss(model: &LogitsRegularizer, des: &DifferentiableExpectation, device: &Device) -> Tensor<1> {
        let (b, n) = (2, 6);
        let ids = Tensor::<2>::random([b, n], Distribution::Uniform(0.0, 32.0), device).int();
        let padding = padding_mask(&[6, 4], n, device);
        let text = Tensor::<2>::random([b, 384], Distribution::Normal(0.0, 1.0), device);
        let targets = random_targets(b, 4 * n, 0.3, 1.0, device);
        let signal = control_signal(&targets, current_from_ids(des, ids.clone()), &CONTROL);
        let logits = model.forward(model.base.embed_ids(ids.clone()), text, padding.clone(), signal);
        let joints = des.joints_of_logits(logits.clone(), None, &padding, 1.0, None);
        let w = targets.weights();
        let l1 = ((joints - targets.positions.clone()).abs() * w.clone()).sum() / (w.sum() * 3.0).clamp_min(1.0);
        let labels = ids.mask_fill(padding, -1);
        cross_entropy(logits, labels).0 * 0.5 + l1 * 0.5
    }
    const CONTROL: [usize; 6] = crate::CONTROL_JOINTS;

    /// The linear with small random weights instead of zeros (same parameter id).
    fn nudge(l: burn::nn::Linear) -> burn::nn::Linear {
        let w = l.weight.val();
        let d = w.dims();
        burn::nn::Linear {
            weight: Param::initialized(l.weight.id, Tensor::random(d, Distribution::Normal(0.0, 0.1), &w.device()).require_grad()),
            ..l
        }
    }

    #[test]
    fn a_text_free_copy_does_not_read_the_caption() {
        let device = Device::flex().autodiff();
        device.seed(3);
        let (b, n) = (2, 6);
        let ids = Tensor::<2>::random([b, n], Distribution::Uniform(0.0, 32.0), &device).int();
        let padding = padding_mask(&[6, 4], n, &device);
        let texts: Vec<Tensor<2>> = (0..2).map(|_| Tensor::random([b, 384], Distribution::Normal(0.0, 1.0), &device)).collect();
        let targets = random_targets(b, 4 * n, 0.3, 1.0, &device);
        for reads in [true, false] {
            let config = config().with_branch_text(reads).with_encoder_dropout(0.0);
            let base = config.base.init(&device);
            let mut branch = ControlBranch::from_base(&base, &config, &device);
            let des = tokenizer(&device);
            let signal = control_signal(&targets, current_from_ids(&des, ids.clone()), &CONTROL);
            let emb = base.embed_ids(ids.clone());
            let untrained = branch.logits(&base, emb.clone(), texts[0].clone(), padding.clone(), signal.clone());
            let plain = base.forward_embeddings(emb, texts[0].clone(), padding.clone());
            assert!(max_diff(untrained, plain) <= 1e-5, "zero layers are zero whatever the copy reads");
            // Trained-looking zero linears, so that the copy's outputs show.
            branch.first_zero = nudge(branch.first_zero.clone());
            branch.mid_zero = branch.mid_zero.clone().into_iter().map(nudge).collect();
            let after = |text: &Tensor<2>| {
                let (_, _, inj) = branch.inject(&base, base.embed_ids(ids.clone()), text.clone(), padding.clone(), signal.clone());
                inj.after_layer.last().expect("layers").clone()
            };
            let diff = (after(&texts[0]) - after(&texts[1])).abs().max().into_scalar::<f32>();
            if reads {
                assert!(diff > 1e-3, "the reference's copy reads the caption ({diff})");
            } else {
                assert!(diff <= 1e-6, "a text-free copy gives the same injections for any caption ({diff})");
            }
        }
    }

    #[test]
    fn gradients_reach_the_branch_and_nothing_else() {
        let device = Device::flex().autodiff();
        device.seed(2);
        let config = config().with_encoder_dropout(0.0);
        let base = config.base.init(&device);
        // Copy first, then freeze the base (reference §5.1 freezes before copying; the copy must
        // stay trainable either way).
        let branch = ControlBranch::from_base(&base, &config, &device);
        let base = base.freeze();
        let des = tokenizer(&device);
        let (branch_ids, base_ids) = (ids(&branch), ids(&base));
        assert!(branch_ids.iter().all(|id| !base_ids.contains(id)), "the copy has parameter ids of its own");
        let mut model = LogitsRegularizer::new(base, branch);

        let mut grads = loss(&model, &des, &device).backward();
        assert_eq!(GradientsParams::from_module(&mut grads, &model.base).len(), 0, "no gradient reaches the base");
        assert_eq!(GradientsParams::from_module(&mut grads, des.tokenizer()).len(), 0, "none the tokenizer");
        let params = GradientsParams::from_grads(grads, &model.branch);
        assert!(!params.is_empty());
        // At zero init only the zero linears can move (their inputs are non-zero; everything
        // behind them sees a zero weight).
        let zero_weight = model.branch.first_zero.weight.id;
        let g = params.get::<2>(zero_weight).expect("first zero linear has a gradient");
        assert!(g.abs().max().into_scalar::<f32>() > 0.0);

        // Once the zero linears are no longer zero, every parameter of the branch learns.
        model.branch.first_zero = nudge(model.branch.first_zero.clone());
        model.branch.mid_zero = model.branch.mid_zero.clone().into_iter().map(nudge).collect();
        let grads = loss(&model, &des, &device).backward();
        let params = GradientsParams::from_grads(grads, &model.branch);
        assert_eq!(params.len(), branch_ids.len(), "every branch parameter has a gradient");
        // Summed |gradient| over the copied layers and over the control encoder: both move.
        let total = |m: &dyn Fn(&mut GradSum)| {
            let mut sum = GradSum { params: &params, total: 0.0 };
            m(&mut sum);
            sum.total
        };
        assert!(total(&|v| model.branch.layers.visit(v)) > 0.0, "the copied layers learn");
        assert!(total(&|v| model.branch.encoder.visit(v)) > 0.0, "the control encoder learns");
    }
}
