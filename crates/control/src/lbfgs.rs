//! L-BFGS for the final-latent stage, an alternative to the reference's AdamW (issue 18: "a
//! better optimiser for the final latent").
//!
//! Why: the final stage is deterministic (no Gumbel noise, §6.3), and AdamW moves each latent
//! coordinate by about its rate per update, so a target far from where the text put the joint
//! costs hundreds of passes, and a fixed rate leaves centimetres of jitter at the end
//! (docs/results/control.md, "Fewer decoder passes"). A quasi-Newton step takes the curvature of the last
//! few updates into account and its backtracking line search shrinks the step as it nears the
//! goal.
//!
//! Each sample is its own problem, with its own history and line search, stepped on the host
//! (the latent of one sample is 49 x 512 floats; the two-loop recursion costs microseconds
//! beside a decoder pass). Every decoder pass evaluates every sample at its own next point, so a
//! sample's path does not depend on the batch it runs in. The budget counts decoder passes
//! (forward and backward), the unit every other figure of the project uses.

use std::collections::VecDeque;
use std::time::Instant;

use burn::prelude::*;
use burn::tensor::TensorData;
use serde::{Deserialize, Serialize};

use crate::objective::{host, Objective, TermValues};
use crate::stage::{met, ErrorTrace, Evaluated, Progress, StageReport, Tick};
use crate::OptimizationConfig;

/// Limited-memory BFGS with a backtracking (Armijo) line search. The defaults were chosen on
/// the validation split (docs/results/control.md, "L-BFGS on the final latent"): a first step of 0.2 was the
/// best of 0.02 / 0.06 / 0.2 up to 20 passes and within 0.02 cm of the best after; 20 pairs
/// beat 5 and 10 from 20 passes on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LbfgsSettings {
    /// Curvature pairs kept per sample.
    pub history: usize,
    /// The largest coordinate change of a steepest-descent step (the first one, and after a
    /// reset): the scale Adam's rate gives its updates.
    pub first_step: f32,
    /// Sufficient decrease: a step of length `t` along `d` is taken when the loss falls by at
    /// least `armijo * t * g.d`.
    pub armijo: f32,
    /// Halvings of a rejected step before the direction is given up for steepest descent.
    pub max_halvings: usize,
}

impl Default for LbfgsSettings {
    fn default() -> Self {
        Self { history: 20, first_step: 0.2, armijo: 1e-4, max_halvings: 10 }
    }
}

struct Pair {
    s: Vec<f32>,
    y: Vec<f32>,
    rho: f32,
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

/// One sample's optimisation state: the accepted point with its loss and gradient, and the
/// step being tried from it.
struct Sample {
    x: Vec<f32>,
    f: f32,
    g: Vec<f32>,
    terms: TermValues,
    history: VecDeque<Pair>,
    /// The initial inverse-Hessian scale `s.y / y.y` of the newest pair.
    gamma: f32,
    direction: Vec<f32>,
    /// `g . direction` (negative for a descent direction).
    slope: f32,
    t: f32,
    halvings: usize,
    /// Consecutive steepest-descent steps that found no decrease: two mean the sample is as
    /// close as float precision lets it get.
    failures: usize,
    done: bool,
    passes: usize,
    first_step: f32,
}

impl Sample {
    fn new(x: Vec<f32>, f: f32, g: Vec<f32>, terms: TermValues, done: bool, first_step: f32) -> Self {
        let mut s = Sample {
            x,
            f,
            g,
            terms,
            history: VecDeque::new(),
            gamma: 1.0,
            direction: vec![],
            slope: 0.0,
            t: 1.0,
            halvings: 0,
            failures: 0,
            done,
            passes: 1,
            first_step,
        };
        s.steepest_descent_from_scratch();
        s
    }

    /// Forget the curvature and step down the gradient, its largest coordinate by `first_step`.
    fn steepest_descent_from_scratch(&mut self) {
        self.history.clear();
        let largest = self.g.iter().fold(0f32, |m, v| m.max(v.abs()));
        if largest == 0.0 || !largest.is_finite() {
            self.done = true;
            return;
        }
        self.gamma = self.first_step / largest;
        self.direction = self.g.iter().map(|v| -self.gamma * v).collect();
        self.slope = dot(&self.g, &self.direction);
        self.t = 1.0;
        self.halvings = 0;
    }

    /// `-H g` by the two-loop recursion over the kept pairs.
    fn quasi_newton_direction(&self) -> Vec<f32> {
        let mut q = self.g.clone();
        let mut alphas = Vec::with_capacity(self.history.len());
        for p in self.history.iter().rev() {
            let a = p.rho * dot(&p.s, &q);
            axpy(-a, &p.y, &mut q);
            alphas.push(a);
        }
        q.iter_mut().for_each(|v| *v *= self.gamma);
        for (p, a) in self.history.iter().zip(alphas.iter().rev()) {
            let b = p.rho * dot(&p.y, &q);
            axpy(a - b, &p.s, &mut q);
        }
        q.iter_mut().for_each(|v| *v = -*v);
        q
    }

    /// Where the next decoder pass evaluates this sample.
    fn trial(&self) -> Vec<f32> {
        if self.done {
            return self.x.clone();
        }
        let mut x = self.x.clone();
        axpy(self.t, &self.direction, &mut x);
        x
    }

    /// Take in the loss and gradient at `trial()`.
    fn observe(&mut self, f: f32, g: Vec<f32>, terms: TermValues, settings: &LbfgsSettings, tolerance: Option<f64>) {
        if self.done {
            return;
        }
        self.passes += 1;
        if f.is_finite() && f <= self.f + settings.armijo * self.t * self.slope {
            self.accept(f, g, terms, settings, tolerance);
        } else if self.halvings < settings.max_halvings {
            self.halvings += 1;
            self.t *= 0.5;
        } else {
            self.failures += 1;
            if self.failures >= 2 {
                self.done = true;
            } else {
                self.steepest_descent_from_scratch();
            }
        }
    }

    fn accept(&mut self, f: f32, g: Vec<f32>, terms: TermValues, settings: &LbfgsSettings, tolerance: Option<f64>) {
        let s: Vec<f32> = self.direction.iter().map(|d| self.t * d).collect();
        let y: Vec<f32> = g.iter().zip(&self.g).map(|(a, b)| a - b).collect();
        axpy(1.0, &s, &mut self.x);
        let (sy, yy) = (dot(&s, &y), dot(&y, &y));
        (self.f, self.g, self.terms) = (f, g, terms);
        self.failures = 0;
        // Only pairs of positive curvature keep the inverse-Hessian estimate positive definite.
        if sy > 1e-10 && yy > 0.0 {
            self.gamma = sy / yy;
            self.history.push_back(Pair { s, y, rho: 1.0 / sy });
            if self.history.len() > settings.history {
                self.history.pop_front();
            }
        }
        if met(&self.terms, tolerance) {
            self.done = true;
            return;
        }
        self.direction = self.quasi_newton_direction();
        self.slope = dot(&self.g, &self.direction);
        (self.t, self.halvings) = (1.0, 0);
        // Not a descent direction (or NaN): start the curvature estimate over.
        if self.slope.is_nan() || self.slope >= 0.0 {
            self.steepest_descent_from_scratch();
        }
    }
}

fn terms_of(samples: &[Sample]) -> Vec<TermValues> {
    samples.iter().map(|s| s.terms.clone()).collect()
}

/// Minimise the objective over `start` `[b, n, d]` by L-BFGS (`pass(x)` evaluates it and its
/// gradient at `x`), `passes` decoder passes at most (the first evaluates the start). Each
/// sample stops once it meets the tolerance, as with AdamW.
pub(crate) fn minimize_lbfgs(
    start: Tensor<3>,
    passes: usize,
    config: &OptimizationConfig,
    settings: &LbfgsSettings,
    objective: &Objective,
    pass: impl Fn(Tensor<3>) -> Evaluated<3>,
    progress: Progress,
) -> (Tensor<3>, StageReport) {
    let clock = Instant::now();
    let dims = start.dims();
    let [b, n, d] = dims;
    let start = start.inner().detach();
    let device = start.device();
    if passes == 0 {
        let terms = pass(start.clone()).terms;
        return (start, StageReport { iterations: vec![0; b], terms, seconds: clock.elapsed().as_secs_f64(), traces: vec![] });
    }
    let evaluate = |x: Vec<f32>| -> (Vec<f32>, Vec<f32>, Vec<TermValues>) {
        let evaluated = pass(Tensor::<3>::from_data(TensorData::new(x, dims), &device));
        (evaluated.losses, host(evaluated.gradient), evaluated.terms)
    };
    let x0 = host(start);
    let (f, g, terms) = evaluate(x0.clone());
    let has_targets = objective.has_targets();
    let per = n * d;
    let mut samples: Vec<Sample> = (0..b)
        .map(|k| {
            let done = !objective.is_active(k, has_targets[k]) || met(&terms[k], config.tolerance);
            Sample::new(
                x0[k * per..(k + 1) * per].to_vec(),
                f[k],
                g[k * per..(k + 1) * per].to_vec(),
                terms[k].clone(),
                done,
                settings.first_step,
            )
        })
        .collect();
    let mut traces = vec![ErrorTrace::default(); b];
    let record = |traces: &mut Vec<ErrorTrace>, samples: &[Sample]| traces.iter_mut().zip(samples).for_each(|(t, s)| t.push(&s.terms));
    record(&mut traces, &samples);
    progress(Tick::after(1, &terms_of(&samples)));
    let mut used = 1;
    while used < passes && samples.iter().any(|s| !s.done) {
        let trial: Vec<f32> = samples.iter().flat_map(Sample::trial).collect();
        let (f, g, terms) = evaluate(trial);
        for (k, (s, t)) in samples.iter_mut().zip(terms).enumerate() {
            s.observe(f[k], g[k * per..(k + 1) * per].to_vec(), t, settings, config.tolerance);
        }
        record(&mut traces, &samples);
        used += 1;
        progress(Tick::after(1, &terms_of(&samples)));
    }
    progress(Tick::skipped((passes - used) as u64));
    let x: Vec<f32> = samples.iter().flat_map(|s| s.x.iter().copied()).collect();
    let report = StageReport {
        iterations: samples.iter().map(|s| s.passes).collect(),
        terms: samples.iter().map(|s| s.terms.clone()).collect(),
        seconds: clock.elapsed().as_secs_f64(),
        traces,
    };
    (Tensor::from_data(TensorData::new(x, dims), &device), report)
}
