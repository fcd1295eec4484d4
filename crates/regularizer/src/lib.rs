//! The Logits Regularizer of MaskControl (Pinyoanuntapong et al., ICCV 2025,
//! <https://arxiv.org/abs/2410.10780>, §3.1; reference §5): a ControlNet-style branch that steers
//! the frozen masked transformer towards joint targets.
//!
//! ```text
//! s    = [ (G - P) M ; G M ]                  control signal, 6 channels per control joint (§5.2)
//! c    = ZeroLinear_0( Encoder_ctrl(s) )      196 frames -> 49 tokens, model width
//! h_0  = [text ; PE(tokens)] + [0 ; c]        the base's own input sequence, injected
//! o_k  = CopyLayer_k(o_{k-1}),  o_0 = h_0     trainable copy of the base's layers
//! h_k  = BaseLayer_k(h_{k-1}) + ZeroLinear_k(o_k)
//! logits = BaseHead(h_L)
//! ```
//!
//! All zero linears start at zero, so an untrained branch leaves the base's logits unchanged.
//!
//! - [`ControlBranch`]: the trainable part (copy, control encoder, zero linears), the component
//!   a model folder stores next to the base;
//! - [`LogitsRegularizer`]: base and branch together, with [`Regularized`] binding a request's
//!   targets so that the unmasking loop can run it (`maskcontrol_mmm::generate::MaskedModel`);
//! - [`signal`]: control targets, the current estimate P and the control signal s;
//! - [`masks`]: the training-time control masks (`trajectory`, `random`, `cross`; §5.3).

pub mod branch;
pub mod config;
pub mod masks;
pub mod model;
pub mod signal;

pub use branch::ControlBranch;
pub use config::{ControlGuidance, LogitsRegularizerConfig};
pub use masks::ControlMode;
pub use model::{LogitsRegularizer, Regularized, RegularizerSettings};
pub use signal::{control_signal, CONTROL_JOINTS};
