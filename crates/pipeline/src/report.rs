//! What a controlled generation did, as `report.json` holds it: every target's error, each
//! objective term, iterations and seconds per stage, and the paper's metrics (reference §7.2)
//! under `metrics`.

use maskcontrol_control::{OptimizationConfig, Sphere, TermValues, Weights};
use maskcontrol_data::humanml3d::FPS;
use maskcontrol_metrics::control::{control_errors, distance, foot_skating_ratio, Averaging, JointTarget};
use maskcontrol_metrics::realism::Realism;
use maskcontrol_motion::{Joints, JOINT_NAMES};
use serde::Serialize;

use crate::control_file::ControlInput;

/// The report of one controlled motion (`report.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ControlReport {
    pub text: String,
    pub frames: usize,
    pub seed: u64,
    /// Whether the Logits Regularizer steered the unmasking.
    pub regularizer: bool,
    /// The Logits Optimization preset the settings started from.
    pub preset: &'static str,
    pub optimization: OptimizationConfig,
    /// Every target and where the motion put its joint, in the control input's frame.
    pub targets: Vec<Reached>,
    pub obstacles: Vec<Sphere>,
    pub floor: bool,
    pub weights: Weights,
    pub terms: Terms,
    pub iterations: Iterations,
    pub seconds: Seconds,
    pub metrics: Metrics,
    /// What in the request a body cannot do ([`crate::feasibility::beyond_a_body`]).
    pub beyond_a_body: Vec<String>,
    /// The targets left farther than 1 cm, each as "joint at frame F: E cm": with the body
    /// stage on, those it gave up to keep the body whole (the weights decide which wins).
    pub given_up: Vec<String>,
}

/// A target farther than this (m) counts as given up.
pub const GIVEN_UP_M: f64 = 0.01;

/// A target and where the motion put its joint.
#[derive(Clone, Debug, Serialize)]
pub struct Reached {
    pub joint: &'static str,
    pub frame: usize,
    pub target: [f64; 3],
    pub reached: [f64; 3],
    pub error_m: f64,
}

/// The objective's terms on the returned motion.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Terms {
    /// Mean squared distance (m²) of the targets.
    pub targets_mse: f64,
    pub obstacles: f64,
    pub floor: f64,
    /// Mean squared deviation of the bone lengths from HumanML3D's (m²).
    pub bones_mse: f64,
}

/// Optimisation iterations per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Iterations {
    /// Logits-optimisation iterations after each unmasking step (empty when off).
    pub per_step: Vec<usize>,
    /// Iterations (or L-BFGS passes) on the final latent.
    #[serde(rename = "final")]
    pub final_latent: usize,
    /// Iterations of the feature polish after it (0 when off, or when the latent met every
    /// target: the polish's first evaluation alone counts 1).
    pub polish: usize,
    /// L-BFGS passes of the body stage (rigid bones, planted feet; 0 when off).
    pub body: usize,
    /// The per-step and final-latent iterations together (the decoder passes).
    pub total: usize,
}

/// Wall time per stage: the batch's time divided by its size (its requests run together).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Seconds {
    /// Text encoding, unmasking (with the regularizer) and the residual layers.
    pub generation: f64,
    pub step_optimization: f64,
    pub final_optimization: f64,
    /// The decoder-free polish of the decoded features.
    pub polish: f64,
    /// The body stage (rigid bones, planted feet).
    pub body: f64,
    pub total: f64,
}

/// The paper's control metrics (MaskControl's per-frame averaging), the foot skating ratio and
/// the other realism figures (ours).
#[derive(Clone, Debug, Serialize)]
pub struct Metrics {
    pub traj_err_50cm: f64,
    pub loc_err_50cm: f64,
    pub traj_err_20cm: f64,
    pub loc_err_20cm: f64,
    pub avg_err_m: f64,
    pub max_err_m: f64,
    pub foot_skating_ratio: f64,
    pub realism: Realism,
}

/// What the generator measured while it ran, before the motion is judged.
pub(crate) struct Run {
    pub text: String,
    pub frames: usize,
    pub seed: u64,
    pub regularized: bool,
    pub terms: TermValues,
    pub iterations: Iterations,
    pub seconds: Seconds,
}

/// The targets of a control input, for the metrics.
pub fn joint_targets(control: &ControlInput) -> Vec<JointTarget> {
    control.targets.iter().map(|t| JointTarget { frame: t.frame, joint: t.joint, position: t.position.map(f64::from) }).collect()
}

impl ControlReport {
    /// The report of `joints` (in `control`'s frame) generated as `run` says.
    pub(crate) fn new(control: &ControlInput, joints: &Joints, optimization: &OptimizationConfig, run: Run) -> Self {
        let targets = joint_targets(control);
        let reached: Vec<Reached> = targets
            .iter()
            .map(|t| {
                let position = joints.frames[t.frame][t.joint];
                Reached {
                    joint: JOINT_NAMES[t.joint],
                    frame: t.frame,
                    target: t.position,
                    reached: position,
                    error_m: distance(position, t.position),
                }
            })
            .collect();
        let at = |threshold: f64| control_errors(joints, &targets, threshold, Averaging::PerFrame);
        let (e50, e20) = (at(0.5), at(0.2));
        let given_up = reached
            .iter()
            .filter(|r| r.error_m > GIVEN_UP_M)
            .map(|r| format!("{} at frame {}: {:.1} cm", r.joint, r.frame, r.error_m * 100.0))
            .collect();
        Self {
            text: run.text,
            frames: run.frames,
            seed: run.seed,
            regularizer: run.regularized,
            preset: optimization.preset.name(),
            optimization: *optimization,
            targets: reached,
            obstacles: control.obstacles.clone(),
            floor: control.floor,
            weights: control.weights,
            terms: Terms {
                targets_mse: run.terms.targets,
                obstacles: run.terms.obstacles,
                floor: run.terms.floor,
                bones_mse: run.terms.bones,
            },
            beyond_a_body: crate::feasibility::beyond_a_body(control, FPS),
            given_up,
            iterations: run.iterations,
            seconds: run.seconds,
            metrics: Metrics {
                traj_err_50cm: e50.traj_err,
                loc_err_50cm: e50.loc_err,
                traj_err_20cm: e20.traj_err,
                loc_err_20cm: e20.loc_err,
                avg_err_m: e50.avg_err_m,
                max_err_m: e50.max_err_m,
                foot_skating_ratio: foot_skating_ratio(joints, FPS),
                realism: Realism::of(joints, FPS),
            },
        }
    }

    /// The report as `report.json` holds it.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("plain data serialises")
    }
}

/// The viewer's and the picture's markers: each target coloured by its error, each obstacle.
pub fn markers(control: Option<&ControlInput>, report: Option<&ControlReport>) -> Vec<maskcontrol_data::viewer::Marker> {
    use maskcontrol_data::viewer::Marker;
    let targets = report.into_iter().flat_map(|r| &r.targets).map(|r| Marker {
        frame: Some(r.frame),
        position: r.target,
        error_m: Some(r.error_m),
        radius: None,
    });
    let spheres = control.into_iter().flat_map(|c| &c.obstacles).map(|o| Marker {
        frame: None,
        position: o.center.map(f64::from),
        error_m: None,
        radius: Some(o.radius as f64),
    });
    targets.chain(spheres).collect()
}
