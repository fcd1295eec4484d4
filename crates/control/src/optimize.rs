//! Gradient descent on the logits after each unmasking step (reference §6.2) and on the final
//! continuous latent (§6.3).

use std::time::Instant;

use burn::optim::{AdamWConfig, Optimizer};
use burn::prelude::*;
use maskcontrol_mmm::generate::{padding_mask, StepHook, StepState};
use maskcontrol_mmm::SampleRngs;
use maskcontrol_rvq::DifferentiableExpectation;

use crate::lbfgs::minimize_lbfgs;
use crate::objective::{host, Objective};
use crate::stage::{met, ErrorTrace, Evaluated, Progress, StageReport, StepTrace, Tick};
use crate::{AdamSettings, OptimizationConfig};

fn adamw(s: &AdamSettings) -> burn::optim::AdamW {
    AdamWConfig::new().with_beta_1(s.beta1).with_beta_2(s.beta2).with_epsilon(s.epsilon).with_weight_decay(s.weight_decay).build()
}

/// The objective at the latent `x` and its gradient. Summed, not averaged, over the batch: each
/// sample's gradient is its own. The decoder's backward is the hand-written one
/// ([`DifferentiableExpectation::latent_gradient`]); autodiff runs only from the features on.
pub(crate) fn latent_pass(des: &DifferentiableExpectation, objective: &Objective, x: Tensor<3>) -> Evaluated<3> {
    let taped = des.taped_joints(x);
    let evaluation = objective.evaluate(taped.joints.clone());
    let losses = host(evaluation.loss.clone());
    let gradient = des.latent_gradient(taped, evaluation.loss.sum());
    Evaluated { losses, terms: evaluation.terms, gradient }
}

/// Minimise the objective over `start` `[b, ...]` with a fresh AdamW; `pass(x, iteration)`
/// evaluates it and its gradient at `x`. Each sample stops on its own once it meets the
/// tolerance (its values are kept as they are from then on), so a sample's result does not
/// depend on the others of its batch.
fn minimize<const D: usize>(
    start: Tensor<D>,
    iterations: usize,
    config: &OptimizationConfig,
    objective: &Objective,
    mut pass: impl FnMut(Tensor<D>, usize) -> Evaluated<D>,
    progress: Progress,
) -> (Tensor<D>, StageReport) {
    let clock = Instant::now();
    let b = objective.batch();
    let has_targets = objective.has_targets();
    let mut done: Vec<bool> = (0..b).map(|k| !objective.is_active(k, has_targets[k])).collect();
    let mut ran = vec![0usize; b];
    let optimizer = adamw(&config.adam);
    let mut state = None;
    let mut x = start.inner().detach();
    let device = x.device();
    let mut last_terms = None;
    let mut traces = vec![ErrorTrace::default(); b];
    for it in 0..iterations {
        let evaluated = pass(x.clone(), it);
        for (k, terms) in evaluated.terms.iter().enumerate() {
            done[k] |= met(terms, config.tolerance);
            traces[k].push(terms);
        }
        let tick = Tick::after(1, &evaluated.terms);
        last_terms = Some(evaluated.terms);
        if done.iter().all(|d| *d) {
            progress(tick);
            progress(Tick::skipped((iterations - it - 1) as u64));
            break;
        }
        let (next, s) = optimizer.step(config.adam.lr, x.clone(), evaluated.gradient, state);
        state = s;
        let frozen = Tensor::<1, Bool>::from_data(burn::tensor::TensorData::new(done.clone(), [b]), &device);
        let mut shape = [1usize; D];
        shape[0] = b;
        x = next.mask_where(frozen.reshape(shape).expand(x.dims()), x);
        for (k, r) in ran.iter_mut().enumerate() {
            *r += usize::from(!done[k]);
        }
        progress(tick);
    }
    // The terms of what is returned: the loop's last evaluation holds them only when no
    // update followed it.
    let stopped_early = done.iter().all(|d| *d);
    let terms = match last_terms {
        Some(terms) if ran.iter().all(|r| *r == 0) => terms,
        _ => pass(x.clone(), iterations).terms,
    };
    if !stopped_early {
        for (trace, t) in traces.iter_mut().zip(&terms) {
            trace.push(t);
        }
    }
    (x, StageReport { iterations: ran, terms, seconds: clock.elapsed().as_secs_f64(), traces })
}

/// Optimise the continuous latent `[b, n, code_dim]` (the expectation of the last logits plus
/// the residual codes) so that its decoded joints meet `objective` (reference §6.3: decoded
/// directly, no softmax or noise any more): by AdamW as the reference, or by L-BFGS when
/// `config.lbfgs` says so (`final_iters` then counts decoder passes).
pub fn optimize_latent(
    des: &DifferentiableExpectation,
    latent: Tensor<3>,
    objective: &Objective,
    config: &OptimizationConfig,
    progress: Progress,
) -> (Tensor<3>, StageReport) {
    match &config.lbfgs {
        Some(settings) => {
            minimize_lbfgs(latent, config.final_iters, config, settings, objective, |x| latent_pass(des, objective, x), progress)
        }
        None => minimize(latent, config.final_iters, config, objective, |x, _| latent_pass(des, objective, x), progress),
    }
}

/// The per-step logits optimisation as a hook of the unmasking loop (reference §6.2): after
/// each step's (regularized, guided) forward, all positions' logits are optimised through the
/// expectation with fresh Gumbel noise each iteration; the optimised logits drive the step's
/// sampling and the next step's regularizer input.
pub struct LogitsOptimization<'a> {
    pub des: &'a DifferentiableExpectation,
    pub objective: &'a Objective,
    pub config: OptimizationConfig,
    /// One per sample: the Gumbel noise of step `s` comes from a stream of its own per sample
    /// and step, so it does not depend on the batch.
    pub seeds: Vec<u64>,
    pub progress: Progress<'a>,
    /// One per step, filled as the loop runs.
    pub reports: Vec<StageReport>,
    /// One per sample when asked for (a decoder pass per step): what each step's logits give.
    pub step_traces: Option<Vec<StepTrace>>,
}

impl LogitsOptimization<'_> {
    /// Append what `logits` `[b, n, codes]` give to each sample's step trace.
    fn observe(&mut self, state: &StepState, logits: &Tensor<3>) {
        let Some(traces) = self.step_traces.as_mut() else { return };
        let [b, n, _] = logits.dims();
        let padding = padding_mask(state.token_lens, n, &logits.device());
        let joints = self.des.joints_of_logits(logits.clone(), None, &padding, 1.0, None);
        let terms = self.objective.evaluate(joints).terms;
        let top = host(burn::tensor::activation::softmax(logits.clone(), 2).max_dim(2).reshape([b, n]));
        for (k, trace) in traces.iter_mut().enumerate() {
            let len = state.token_lens[k];
            trace.mean_target_m.push(terms[k].mean_target_m as f32);
            trace.top_probability.push(top[k * n..k * n + len].iter().sum::<f32>() / len as f32);
        }
    }
}

impl StepHook for LogitsOptimization<'_> {
    fn on_step(&mut self, state: &StepState, logits: Tensor<3>) -> Tensor<3> {
        (self.progress)(Tick::unmasking(state.step, state.steps));
        if self.config.step_iters == 0 {
            self.observe(state, &logits);
            return logits;
        }
        let [_, n, c] = logits.dims();
        let device = logits.device();
        let padding = padding_mask(state.token_lens, n, &device);
        let seeds: Vec<u64> = self.seeds.iter().map(|s| s ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(state.step as u64 + 1))).collect();
        let mut rngs = SampleRngs::new(&seeds);
        let (des, temperature) = (self.des, self.config.temperature);
        let objective = self.objective;
        // Autodiff from the logits to the latent, the hand-written decoder backward from there:
        // the latent's gradient is pulled back to the logits as the product's.
        let pass = |l: Tensor<3>, _| {
            let noise = rngs.gumbel_tensor(n, c, &device);
            let leaf = l.autodiff().require_grad();
            let latent = des.latent(leaf.clone(), None, &padding, temperature, Some(noise));
            let at_latent = latent_pass(des, objective, latent.clone().inner());
            let grads = (latent * at_latent.gradient).sum().backward();
            let gradient = leaf.grad(&grads).expect("the latent depends on the logits");
            Evaluated { losses: at_latent.losses, terms: at_latent.terms, gradient }
        };
        let (optimised, report) = minimize(logits, self.config.step_iters, &self.config, objective, pass, self.progress);
        self.reports.push(report);
        self.observe(state, &optimised);
        optimised
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Preset, Sphere, Weights};
    use burn::tensor::{Distribution, TensorData};
    use maskcontrol_mmm::generate::NoHook;
    use maskcontrol_motion::ControlTargets;
    use maskcontrol_motion::{Normalizer, FEATURE_DIM};
    use maskcontrol_rvq::RvqVaeConfig;

    /// A tiny untrained tokenizer whose decoded pelvis stands near 0.9 m; `std` scales how
    /// much the decoded motion varies with the codes.
    fn des_with(std: f32, device: &Device) -> DifferentiableExpectation {
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 32, FEATURE_DIM], Distribution::Normal(0.0, 1.0), device);
        let vq = config.init(device).initialize_codebooks(x);
        let mean = (0..FEATURE_DIM).map(|i| if i == 3 { 0.9 } else { 0.0 }).collect();
        DifferentiableExpectation::new(vq, &Normalizer::new(mean, vec![std; FEATURE_DIM]).unwrap(), device)
    }

    fn des(device: &Device) -> DifferentiableExpectation {
        des_with(0.1, device)
    }

    /// The device's random stream is shared by the tests of this process: one at a time, so
    /// that each test's seed gives it the same tokenizer and start on every run.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// `(frame, joint, position)` targets for a batch of `b` on `frames` frames.
    fn targets(b: usize, frames: usize, list: &[(usize, usize, usize, [f32; 3])], device: &Device) -> ControlTargets {
        let (mut p, mut m) = (vec![0f32; b * frames * 22 * 3], vec![false; b * frames * 22]);
        for (s, f, j, pos) in list {
            let i = (s * frames + f) * 22 + j;
            m[i] = true;
            p[i * 3..i * 3 + 3].copy_from_slice(pos);
        }
        ControlTargets::new(
            Tensor::from_data(TensorData::new(p, [b, frames, 22, 3]), device),
            Tensor::from_data(TensorData::new(m, [b, frames, 22]), device),
        )
    }

    /// Targets with the reference's terms only: the random tokenizer's skeleton has no
    /// particular bone lengths, so the bone term is tested on its own below.
    fn reference(targets: ControlTargets, lengths: Vec<usize>) -> Objective {
        let b = lengths.len();
        Objective { weights: vec![Weights { bones: 0.0, ..Weights::default() }; b], ..Objective::targets(targets, lengths) }
    }

    fn latent(b: usize, n: usize, device: &Device) -> Tensor<3> {
        Tensor::random([b, n, 16], Distribution::Normal(0.0, 0.3), device)
    }

    fn joint(j: &Tensor<4>, s: usize, f: usize, joint: usize) -> [f32; 3] {
        let v = j.clone().slice([s..s + 1, f..f + 1, joint..joint + 1, 0..3]).into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
        [v[0], v[1], v[2]]
    }

    fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
        (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt()
    }

    /// A pelvis target at frame 20 of 32, away from where the random start puts it.
    const GOAL: [f32; 3] = [0.4, 1.1, -0.3];

    fn single_target(device: &Device) -> (DifferentiableExpectation, Objective, Tensor<3>) {
        device.seed(3);
        let des = des(device);
        let frames = 32;
        let objective = reference(targets(1, frames, &[(0, 20, 0, GOAL)], device), vec![frames]);
        (des, objective, latent(1, 8, device))
    }

    #[test]
    fn the_final_latent_optimisation_reaches_a_single_target() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        let (des, objective, start) = single_target(&device);
        let goal = GOAL;
        let before = distance(joint(&des.joints(start.clone()), 0, 20, 0), goal);
        let config = OptimizationConfig { final_iters: 400, ..OptimizationConfig::preset(Preset::PaperMedium) };
        let mut calls = 0u64;
        let (x, report) = optimize_latent(&des, start, &objective, &config, &mut |t: Tick| calls += t.iterations);
        let after = distance(joint(&des.joints(x), 0, 20, 0), goal);
        assert!(before > 0.1, "the target starts away from the motion ({before} m)");
        assert!(after <= 1e-3 + 1e-5, "reached within the 1 mm tolerance: {after} m (from {before} m)");
        assert!(report.iterations[0] < 400, "stopped early at the tolerance: {:?}", report.iterations);
        assert!((report.terms[0].worst_target_m - after as f64).abs() < 1e-4);
        assert!((report.terms[0].mean_target_m - after as f64).abs() < 1e-4, "one target: its mean is its worst");
        assert_eq!(calls, 400, "the progress callback hears of every planned iteration");
        // The trace: the start, then one entry per update, ending where the optimisation did.
        let trace = &report.traces[0];
        assert_eq!(trace.mean_m.len(), report.iterations[0] + 1);
        assert!((trace.worst_m[0] - before).abs() < 1e-4 && (trace.at(10_000).unwrap().1 - after).abs() < 1e-4);
        assert_eq!(trace.at(10_000), trace.at(report.iterations[0]));
    }

    /// With AdamW and with L-BFGS: a sample's result does not depend on its batch.
    #[test]
    fn a_sample_optimises_the_same_alone_and_in_a_batch() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        device.seed(4);
        let des = des(&device);
        let (n, frames) = (8, 32);
        let start = latent(2, n, &device);
        let both = targets(2, frames, &[(0, 10, 0, [0.3, 1.0, 0.2]), (1, 25, 15, [0.0, 2.5, 1.0])], &device);
        let adam = OptimizationConfig { final_iters: 60, ..OptimizationConfig::preset(Preset::PaperFast) };
        let lbfgs = OptimizationConfig { final_iters: 40, tolerance: None, lbfgs: Some(crate::LbfgsSettings::default()), ..adam };
        for config in [adam, lbfgs] {
            let (batch, report) = optimize_latent(&des, start.clone(), &reference(both.clone(), vec![frames; 2]), &config, &mut |_| {});
            let alone_targets = targets(1, frames, &[(0, 10, 0, [0.3, 1.0, 0.2])], &device);
            let (alone, _) = optimize_latent(
                &des,
                start.clone().slice([0..1, 0..n, 0..16]),
                &reference(alone_targets, vec![frames]),
                &config,
                &mut |_| {},
            );
            let diff = (batch.slice([0..1, 0..n, 0..16]) - alone).abs().max().into_scalar::<f32>();
            assert!(
                diff < 1e-4,
                "sample 0 differs by {diff} between batch and alone ({:?}, iterations {:?})",
                config.lbfgs,
                report.iterations
            );
        }
    }

    /// L-BFGS meets the same single target within the tolerance, in fewer decoder passes than
    /// AdamW at the reference's rate needs, and its report counts the passes it ran.
    #[test]
    fn lbfgs_reaches_a_single_target_in_fewer_passes_than_adamw() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        let (des, objective, start) = single_target(&device);
        let goal = GOAL;
        let adam = OptimizationConfig { final_iters: 400, ..OptimizationConfig::preset(Preset::PaperMedium) };
        let lbfgs = OptimizationConfig { lbfgs: Some(crate::LbfgsSettings::default()), ..adam };
        let (_, by_adam) = optimize_latent(&des, start.clone(), &objective, &adam, &mut |_| {});
        let mut calls = 0u64;
        let (x, report) = optimize_latent(&des, start, &objective, &lbfgs, &mut |t: Tick| calls += t.iterations);
        let after = distance(joint(&des.joints(x), 0, 20, 0), goal);
        assert!(after <= 1e-3 + 1e-5, "L-BFGS reached {after} m");
        assert!((report.terms[0].worst_target_m - after as f64).abs() < 1e-4, "the report's terms are the returned latent's");
        let (passes, adam_passes) = (report.iterations[0], by_adam.iterations[0]);
        assert!(passes < adam_passes, "L-BFGS {passes} passes, AdamW {adam_passes}");
        assert_eq!(report.traces[0].mean_m.len(), passes, "one trace entry per pass");
        assert_eq!(calls, 400, "the progress callback hears of the whole budget");
    }

    #[test]
    fn obstacle_and_floor_terms_move_the_motion_where_they_should() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        device.seed(5);
        let des = des(&device);
        let (n, frames) = (8, 32);
        let start = latent(1, n, &device);
        let joints = des.joints(start.clone());
        // A sphere around the pelvis of frame 12 (0.3 m), which the pelvis must leave.
        let pelvis = joint(&joints, 0, 12, 0);
        let sphere = Sphere { center: pelvis, radius: 0.3, joints: vec![0] };
        let mut objective = reference(targets(1, frames, &[], &device), vec![frames]);
        objective.obstacles = vec![vec![sphere]];
        let config = OptimizationConfig { final_iters: 300, ..OptimizationConfig::preset(Preset::PaperFast) };
        let before = objective.evaluate(joints).terms[0].obstacles;
        let (x, report) = optimize_latent(&des, start.clone(), &objective, &config, &mut |_| {});
        let moved = des.joints(x);
        assert!(before > 0.0 && report.terms[0].obstacles < 0.05 * before, "penalty {before} -> {}", report.terms[0].obstacles);
        assert!(distance(joint(&moved, 0, 12, 0), pelvis) > 0.25, "the pelvis left the sphere");

        // The floor: lower everything by 1 m through a target on the pelvis, then ask for the
        // floor too: the feet come back above y = 0 although the target pulls down.
        let low = [pelvis[0], pelvis[1] - 1.0, pelvis[2]];
        let mut objective = reference(targets(1, frames, &[(0, 12, 0, low)], &device), vec![frames]);
        let (sunk, _) = optimize_latent(&des, start.clone(), &objective, &config, &mut |_| {});
        let floor_before = {
            let mut with_floor = objective.clone();
            with_floor.floor = vec![true];
            with_floor.evaluate(des.joints(sunk)).terms[0].floor
        };
        objective.floor = vec![true];
        objective.weights = vec![Weights { floor: 10.0, bones: 0.0, ..Weights::default() }];
        let (lifted, report) = optimize_latent(&des, start, &objective, &config, &mut |_| {});
        let feet_y = |j: &Tensor<4>| j.clone().slice([0..1, 0..frames, 7..12, 1..2]).min().into_scalar::<f32>();
        assert!(floor_before > 0.01, "the target alone sinks the feet ({floor_before})");
        assert!(report.terms[0].floor < 0.1 * floor_before, "floor penalty {floor_before} -> {}", report.terms[0].floor);
        assert!(feet_y(&des.joints(lifted)) > -0.05);
    }

    #[test]
    fn the_bone_term_pulls_the_bones_towards_humanml3d_lengths() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        device.seed(8);
        let des = des_with(1.0, &device);
        let (n, frames) = (8, 32);
        let objective = Objective::targets(targets(1, frames, &[], &device), vec![frames]);
        let start = latent(1, n, &device);
        let before = objective.evaluate(des.joints(start.clone())).terms[0].bones;
        // Bones alone are not a goal a motion "meets": give it a target so that it runs.
        let mut with_target = Objective::targets(targets(1, frames, &[(0, 0, 0, [0.0, 0.9, 0.0])], &device), vec![frames]);
        with_target.weights = vec![Weights { targets: 0.0, ..Weights::default() }];
        let config = OptimizationConfig { final_iters: 200, tolerance: None, ..OptimizationConfig::preset(Preset::PaperFast) };
        let (x, _) = optimize_latent(&des, start, &with_target, &config, &mut |_| {});
        let after = objective.evaluate(des.joints(x)).terms[0].bones;
        assert!(after < 0.4 * before, "bone term {before} -> {after}");
    }

    #[test]
    fn the_step_hook_optimises_every_position_and_reports_each_step() {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        device.seed(6);
        let des = des_with(1.0, &device);
        let (n, frames, c) = (8, 32, des.num_codes());
        let padding = padding_mask(&[n], n, &device);
        // A goal the expectation can reach: the pelvis of other, sharper logits.
        let other = Tensor::<3>::random([1, n, c], Distribution::Normal(0.0, 4.0), &device);
        let wrist = 21;
        let goal = joint(&des.joints_of_logits(other, None, &padding, 1.0, None), 0, 16, wrist);
        let objective = reference(targets(1, frames, &[(0, 16, wrist, goal)], &device), vec![frames]);
        let config = OptimizationConfig { step_iters: 50, tolerance: None, ..OptimizationConfig::preset(Preset::PaperAccurate) };
        let mut progress = |_| {};
        let mut hook = LogitsOptimization {
            des: &des,
            objective: &objective,
            config,
            seeds: vec![7],
            progress: &mut progress,
            reports: vec![],
            step_traces: None,
        };
        let logits = Tensor::<3>::random([1, n, c], Distribution::Normal(0.0, 1.0), &device);
        let is_mask = padding_mask(&[n], n, &device);
        let state = StepState { step: 0, steps: 10, token_lens: &[n], is_mask: &is_mask };
        let error = |l: Tensor<3>| {
            let j = des.joints_of_logits(l, None, &padding, 1.0, None);
            distance(joint(&j, 0, 16, wrist), goal)
        };
        let before = error(logits.clone());
        let after = error(hook.on_step(&state, logits.clone()));
        assert_eq!(hook.reports.len(), 1);
        assert_eq!(hook.reports[0].iterations, vec![50]);
        assert!(after < 0.7 * before, "the expectation's wrist moved towards the target: {before} -> {after} m");
        let mut none = NoHook;
        assert_eq!(none.on_step(&state, logits.clone()).into_data(), logits.into_data());
    }
}
