//! Text-to-motion generation with a model folder: text -> base tokens -> residual tokens ->
//! latent -> decoder -> features -> joints.

use std::path::Path;

use burn::prelude::*;
use maskcontrol_mmm::generate::{generate_base, generate_residual, latent, GenerationConfig};
use maskcontrol_mmm::{MaskTransformer, ResidualTransformer};
use maskcontrol_motion::{Features, Normalizer, FEATURE_DIM};
use maskcontrol_rvq::RvqVae;

use crate::model_dir::ModelDir;
use crate::text::TextEncoder;
use crate::{Result, TrainError};

/// Everything generation needs, loaded once.
pub struct Generator {
    vq: RvqVae,
    mmm: MaskTransformer,
    residual: Option<ResidualTransformer>,
    normalizer: Normalizer,
    encoder: TextEncoder,
    device: Device,
}

impl Generator {
    /// Load a model folder (it must hold `vq` and `mmm`; `residual` is used when present) and
    /// the sentence encoder its transformers were trained with.
    pub fn load(model: &Path, text_encoder: &Path, device: &Device) -> Result<Self> {
        let dir = ModelDir::open(model)?;
        let encoder = TextEncoder::load(text_encoder, device)?;
        if let Some(info) = &dir.manifest.text_encoder {
            if info.dim != encoder.dim() {
                return Err(TrainError::Config(format!(
                    "{}: the model was trained on {}-d {} embeddings, but {} gives {}-d ones",
                    model.display(),
                    info.dim,
                    info.name,
                    text_encoder.display(),
                    encoder.dim()
                )));
            }
        }
        let residual = if dir.has("residual") { Some(dir.load_residual(device)?.valid()) } else { None };
        Ok(Self {
            vq: dir.load_vq(device)?.valid(),
            mmm: dir.load_mmm(device)?.valid(),
            residual,
            normalizer: dir.normalizer()?,
            encoder,
            device: device.clone(),
        })
    }

    pub fn frames_per_token(&self) -> usize {
        self.vq.downsampling()
    }

    /// Raw features of one motion per `(caption, frames)` prompt (frames: a multiple of
    /// [`Self::frames_per_token`]). Deterministic for a seed.
    pub fn generate(&self, prompts: &[(String, usize)], config: &GenerationConfig, seed: u64) -> Result<Vec<Features>> {
        let down = self.frames_per_token();
        if let Some((_, f)) = prompts.iter().find(|(_, f)| *f == 0 || f % down != 0) {
            return Err(TrainError::Config(format!("a length of {f} frames is not a positive multiple of {down}")));
        }
        self.device.seed(seed);
        let texts: Vec<&str> = prompts.iter().map(|(t, _)| t.as_str()).collect();
        let embeddings: Vec<f32> = self.encoder.embed(&texts, 64, &self.device)?.into_iter().flatten().collect();
        let text = Tensor::<2>::from_data(burn::tensor::TensorData::new(embeddings, [prompts.len(), self.encoder.dim()]), &self.device);
        let token_lens: Vec<usize> = prompts.iter().map(|(_, f)| f / down).collect();
        let base = generate_base(&self.mmm, text.clone(), &token_lens, config, &mut |_, logits| logits);
        let residual = match &self.residual {
            Some(r) => generate_residual(r, &base, text, &token_lens, config),
            None => vec![],
        };
        let codebooks: Vec<Tensor<2>> = (0..self.vq.num_quantizers()).map(|l| self.vq.codebook(l)).collect();
        let z = latent(&codebooks, &base, &residual, &token_lens, config);
        let decoded = crate::vq::floats(self.vq.decode_latent(z).into_data())?;
        let frames_total = decoded.len() / prompts.len() / FEATURE_DIM;
        prompts
            .iter()
            .enumerate()
            .map(|(k, (_, frames))| {
                let start = k * frames_total * FEATURE_DIM;
                let f = Features::from_flat(&decoded[start..start + frames * FEATURE_DIM])
                    .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
                Ok(self.normalizer.denormalize(&f))
            })
            .collect()
    }
}
