//! Motion -> tokens -> motion through a trained tokenizer.

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_motion::{Features, Normalizer, FEATURE_DIM};
use maskcontrol_rvq::RvqVae;

use crate::tensors::floats;
use crate::{PipelineError, Result};

/// Reconstruct raw (un-normalised) features through the tokenizer: encode, quantize with every
/// layer, decode. The motion is cropped to whole tokens.
pub fn reconstruct(model: &RvqVae, normalizer: &Normalizer, features: &Features, device: &Device) -> Result<Features> {
    let frames = features.len() / model.downsampling() * model.downsampling();
    if frames == 0 {
        return Err(PipelineError::Input(format!("a motion of {} frames is too short to tokenize", features.len())));
    }
    let cropped = Features { frames: features.frames[..frames].to_vec() };
    let x = Tensor::<3>::from_data(TensorData::new(normalizer.normalize(&cropped).to_flat(), [1, frames, FEATURE_DIM]), device);
    let y = model.decode_ids(model.encode(x));
    let out = Features::from_flat(&floats(y)?).map_err(|e| PipelineError::Model(e.to_string()))?;
    Ok(normalizer.denormalize(&out))
}
