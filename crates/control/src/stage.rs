//! What an optimisation stage reports, shared by the AdamW loop ([`crate::optimize`]) and
//! L-BFGS ([`crate::lbfgs`]).

use burn::prelude::*;
use serde::Serialize;

use crate::objective::TermValues;

/// Told after every optimisation iteration (a progress bar, a server's progress events).
pub type Progress<'a> = &'a mut dyn FnMut(Tick);

/// What just ran: how many iterations (over the batch; a stage that stops early reports its
/// unused ones at once, so the counts add up to the plan), and the batch's target errors after
/// them when the stage evaluated them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tick {
    pub iterations: u64,
    /// The mean over the batch of each sample's mean target error, and the worst target error
    /// of the batch (m); `None` for iterations that did not run (the unused rest of a stage).
    pub errors: Option<(f64, f64)>,
    /// `(step, steps)` when an unmasking step begins (with no iterations).
    pub unmasking: Option<(usize, usize)>,
}

impl Tick {
    /// `iterations` that ran, ending with `terms`.
    pub fn after(iterations: u64, terms: &[TermValues]) -> Self {
        let n = terms.len().max(1) as f64;
        let mean = terms.iter().map(|t| t.mean_target_m).sum::<f64>() / n;
        let worst = terms.iter().map(|t| t.worst_target_m).fold(0.0, f64::max);
        Self { iterations, errors: Some((mean, worst)), unmasking: None }
    }

    /// `iterations` a stage skipped (it met the tolerance before its budget ran out).
    pub fn skipped(iterations: u64) -> Self {
        Self { iterations, errors: None, unmasking: None }
    }

    /// Unmasking step `step` (from 0) of `steps` begins.
    pub fn unmasking(step: usize, steps: usize) -> Self {
        Self { iterations: 0, errors: None, unmasking: Some((step, steps)) }
    }
}

/// What one optimisation stage did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageReport {
    /// Iterations each sample ran before it met the tolerance (or ran out).
    pub iterations: Vec<usize>,
    /// Each sample's terms after the stage.
    pub terms: Vec<TermValues>,
    /// Wall time of the stage for the whole batch.
    pub seconds: f64,
    /// Each sample's target errors after 0, 1, 2, ... updates, up to where the batch stopped.
    #[serde(skip)]
    pub traces: Vec<ErrorTrace>,
}

/// One sample's target errors along an optimisation: entry `i` is after `i` updates; a sample
/// that met the tolerance keeps its values from then on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ErrorTrace {
    pub mean_m: Vec<f32>,
    pub worst_m: Vec<f32>,
}

impl ErrorTrace {
    pub(crate) fn push(&mut self, terms: &TermValues) {
        self.mean_m.push(terms.mean_target_m as f32);
        self.worst_m.push(terms.worst_target_m as f32);
    }

    /// `(mean, worst)` after `updates` updates: the last recorded values when the trace
    /// stopped earlier (every later update was skipped).
    pub fn at(&self, updates: usize) -> Option<(f32, f32)> {
        let i = updates.min(self.mean_m.len().checked_sub(1)?);
        Some((self.mean_m[i], self.worst_m[i]))
    }
}

/// One sample's state after each unmasking step (issue 37's `--trace`): the mean target
/// distance of the joints decoded from the step's logits alone (the base layer's expectation,
/// as the regularizer's P reads them; no residual codes) and the mean top probability of
/// those logits over the sample's tokens (the paper's appendix A.10, Fig. 11).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StepTrace {
    pub mean_target_m: Vec<f32>,
    pub top_probability: Vec<f32>,
}

/// Whether a sample has met its goals: every target within `tolerance` and no penalty left.
pub(crate) fn met(terms: &TermValues, tolerance: Option<f64>) -> bool {
    tolerance.is_some_and(|tol| terms.worst_target_m <= tol && terms.obstacles <= 1e-7 && terms.floor <= 1e-7)
}

/// What one decoder pass gives the optimisers: each sample's loss and terms, and the gradient
/// of the summed loss with respect to the optimised tensor (inner device).
pub(crate) struct Evaluated<const D: usize> {
    pub losses: Vec<f32>,
    pub terms: Vec<TermValues>,
    pub gradient: Tensor<D>,
}
