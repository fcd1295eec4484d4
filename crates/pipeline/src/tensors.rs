//! Reading tensor values back on the host.

use burn::prelude::*;

use crate::{PipelineError, Result};

/// A float tensor's values as f32 (whatever its float type).
pub fn floats<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().map_err(|e| PipelineError::Model(format!("cannot read tensor values: {e:?}")))
}

/// An int tensor's values as i64 (whatever its int type).
pub fn ints<const D: usize>(t: Tensor<D, Int>) -> Result<Vec<i64>> {
    t.into_data().convert::<i64>().try_into_vec::<i64>().map_err(|e| PipelineError::Model(format!("cannot read tensor values: {e:?}")))
}
