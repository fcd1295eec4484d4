//! One job's work: a request checked as the CLI checks a control file, then generated with the
//! model folder's [`Generator`] into everything the API hands out, all in memory.

use maskcontrol_control::{BodySettings, OptimizationConfig, Preset, Progress};
use maskcontrol_data::humanml3d::{features_npy, joints_npy, FPS};
use maskcontrol_data::viewer;
use maskcontrol_metrics::realism::Realism;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::Joints;
use maskcontrol_pipeline::control_file::ControlInput;
use maskcontrol_pipeline::report::markers;
use maskcontrol_pipeline::{Generator, LengthRule, PipelineError, Request};
use serde::{Deserialize, Serialize};

/// Frames of a request whose control file gives no length (the CLI's default).
pub const DEFAULT_FRAMES: usize = 120;
/// The CLI's default seed.
pub const DEFAULT_SEED: u64 = 10107;

/// What `POST /api/jobs` takes.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Body {
    /// A control file, version 1 (the README's "Control"), text included.
    control: serde_json::Value,
    #[serde(default)]
    preset: Option<String>,
    #[serde(default)]
    seed: Option<u64>,
    /// `false` generates without the Logits Regularizer, for comparison.
    #[serde(default = "yes")]
    regularizer: bool,
}

fn yes() -> bool {
    true
}

/// A checked job request.
#[derive(Clone, Debug)]
pub struct JobRequest {
    pub text: String,
    pub frames: usize,
    pub seed: u64,
    pub preset: Preset,
    pub regularizer: bool,
    pub control: ControlInput,
}

/// Why a request was refused: said back to the client as a 400.
#[derive(Debug, PartialEq)]
pub struct Refused(pub String);

impl JobRequest {
    /// A request body (JSON) checked against the models' lengths; the message of a refusal
    /// names the field and the problem, as the CLI's control-file errors do.
    pub fn parse(body: &[u8], lengths: &LengthRule) -> Result<Self, Refused> {
        // The path names the field at fault ("preset: invalid type: integer `3`, ...").
        let body: Body = serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_slice(body)).map_err(|e| {
            let at = e.path().to_string();
            let at = if at == "." { String::new() } else { format!(" {at}:") };
            Refused(format!("the request:{at} {}", e.into_inner()))
        })?;
        let control = ControlInput::from_json(&body.control.to_string(), "the request's control").map_err(|e| Refused(e.to_string()))?;
        let text = control.text.as_deref().map(str::trim).unwrap_or_default().to_string();
        if text.is_empty() {
            return Err(Refused("the request's control: give a \"text\" (what the person does)".into()));
        }
        let frames = control.length.unwrap_or(DEFAULT_FRAMES);
        if !(lengths.min_frames..=lengths.max_frames).contains(&frames) || frames % lengths.multiple != 0 {
            return Err(Refused(format!(
                "the request's control: length {frames} is not one the model generates ({}..={} frames, a multiple of {})",
                lengths.min_frames, lengths.max_frames, lengths.multiple
            )));
        }
        control.check_length(frames, "the request's control").map_err(|e| Refused(e.to_string()))?;
        let preset = match body.preset.as_deref() {
            None => Preset::Accurate,
            Some(name) => Preset::from_name(name).ok_or_else(|| {
                let names: Vec<&str> = Preset::OPTIMIZING.iter().chain(&[Preset::Off]).map(|p| p.name()).collect();
                Refused(format!("unknown preset \"{name}\" (presets: {})", names.join(", ")))
            })?,
        };
        Ok(Self { text, frames, seed: body.seed.unwrap_or(DEFAULT_SEED), preset, regularizer: body.regularizer, control })
    }

    /// The CLI's settings for this preset: tolerance 1 mm, the body stage on.
    pub fn optimization(&self) -> OptimizationConfig {
        let mut c = OptimizationConfig::preset(self.preset);
        c.tolerance = Some(0.001);
        c.body = BodySettings::default();
        c
    }
}

/// Everything a finished job hands out.
pub struct Artifacts {
    pub report_json: String,
    pub joints_npy: Vec<u8>,
    pub features_npy: Vec<u8>,
    pub bvh: String,
    pub control_json: String,
    pub motion_html: String,
    pub summary: Summary,
}

/// The figures the page shows and a script checks first.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub targets: usize,
    pub mean_error_m: f64,
    pub worst_error_m: f64,
    pub iterations: usize,
    pub seconds: f64,
    pub realism: Realism,
    /// What in the request a body cannot do, and targets given up to keep the body whole.
    pub beyond_a_body: Vec<String>,
    pub given_up: Vec<String>,
}

/// A request's optimisation budget: the per-step iterations come first, then the final
/// latent's, the polish's and the body stage's (each stage counts its unused iterations when it
/// stops early, so a count always falls in the right stage).
#[derive(Clone, Copy, Debug)]
pub struct Plan {
    /// Unmasking steps.
    pub steps: usize,
    /// Iterations at most, over all stages.
    pub planned: u64,
    per_step: u64,
    latent: u64,
    polish: u64,
}

impl Plan {
    /// The stage that `iterations` done so far are in.
    pub fn stage(&self, iterations: u64) -> &'static str {
        match iterations {
            n if n < self.per_step => "unmasking",
            n if n < self.latent => "final latent",
            n if n < self.polish => "polish",
            _ => "body",
        }
    }
}

/// The loaded models and the generation settings every job shares.
pub struct Engine {
    generator: Generator,
    config: GenerationConfig,
}

impl Engine {
    /// The CLI's sampler defaults (10 steps, guidance 4 and 5, soft embedding).
    pub fn new(generator: Generator) -> Self {
        Self { generator, config: GenerationConfig::default() }
    }

    pub fn lengths(&self) -> LengthRule {
        self.generator.lengths()
    }

    /// The joints the folder's regularizer steers (none without one).
    pub fn regularizer_joints(&self) -> Vec<usize> {
        self.generator.regularizer_joints().map(<[usize]>::to_vec).unwrap_or_default()
    }

    /// What a request will run: the iterations `progress` counts up to, stage by stage.
    pub fn plan(&self, request: &JobRequest) -> Plan {
        let c = request.optimization();
        let per_step = (c.step_iters * self.config.steps) as u64;
        let latent = per_step + c.final_iters as u64;
        let polish = latent + c.polish_iters as u64;
        Plan { steps: self.config.steps, planned: c.planned_iterations(self.config.steps), per_step, latent, polish }
    }

    /// Generate `request`; `progress` hears of every optimisation iteration (it may unwind to
    /// stop the job: nothing here holds a lock or leaves state behind).
    pub fn run(&self, request: &JobRequest, progress: Progress<'_>) -> Result<Artifacts, PipelineError> {
        let requests = [Request { text: request.text.clone(), frames: request.frames, seed: request.seed }];
        let controls = [request.control.clone()];
        let optimization = request.optimization();
        let motion = self
            .generator
            .generate_controlled(&requests, &controls, &self.config, request.regularizer, &optimization, progress)?
            .pop()
            .expect("one motion per request");
        let report = &motion.report;
        let summary = Summary {
            targets: report.targets.len(),
            mean_error_m: report.metrics.avg_err_m,
            worst_error_m: report.metrics.max_err_m,
            iterations: report.iterations.total,
            seconds: report.seconds.total,
            realism: Realism::of(&motion.joints, FPS),
            beyond_a_body: report.beyond_a_body.clone(),
            given_up: report.given_up.clone(),
        };
        let marks = markers(Some(&request.control), Some(report));
        Ok(Artifacts {
            report_json: report.to_json(),
            joints_npy: joints_npy(&motion.joints),
            features_npy: features_npy(&motion.features),
            bvh: bvh_text(&motion.joints)?,
            control_json: request.control.to_json(),
            motion_html: viewer::render(&motion.joints, &request.text, FPS, &marks),
            summary,
        })
    }
}

/// The motion as BVH (the SMPL-named 22-joint skeleton, rotations solved from the joints).
fn bvh_text(joints: &Joints) -> Result<String, PipelineError> {
    let rig = maskcontrol_motion::rig::solve(joints).map_err(|e| PipelineError::Input(format!("the motion's BVH: {e}")))?;
    Ok(maskcontrol_data::bvh::write_bvh(&rig, FPS))
}

/// An uploaded BVH file as joints at 20 fps in the control files' frame (start at the origin
/// facing +Z, on the floor), for the page to make targets of.
pub fn joints_of_bvh(text: &str, preset: &str) -> Result<Joints, Refused> {
    let map = maskcontrol_data::jointmap::JointMap::preset(preset).map_err(Refused)?;
    let (_, joints) =
        maskcontrol_data::prepare::convert_one(text, &map, &Default::default()).map_err(|e| Refused(format!("the BVH file: {e}")))?;
    Ok(joints)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(body: &str) -> Result<JobRequest, Refused> {
        JobRequest::parse(body.as_bytes(), &LengthRule::humanml3d(4))
    }

    #[test]
    fn a_request_is_checked_like_a_control_file() {
        let ok = parse(r#"{"control": {"version": 1, "text": "a person walks", "length": 80, "targets": [{"joint": "pelvis", "frame": 79, "position": [0, 0.9, 1]}]}, "preset": "fast", "seed": 3}"#).unwrap();
        assert_eq!((ok.frames, ok.seed, ok.preset, ok.control.targets.len()), (80, 3, Preset::Fast, 1));
        let refused = |body: &str| parse(body).unwrap_err().0;
        assert!(refused("{").contains("the request"));
        assert!(refused(r#"{"control": {"version": 1, "length": 80}}"#).contains("\"text\""));
        assert!(refused(r#"{"control": {"version": 1, "text": "x", "length": 81}}"#).contains("length 81"));
        assert!(refused(r#"{"control": {"version": 1, "text": "x", "length": 1000}}"#).contains("length 1000"));
        assert!(refused(r#"{"control": {"version": 1, "text": "x"}, "preset": "slow"}"#).contains("unknown preset \"slow\""));
        assert!(refused(r#"{"control": {"version": 1, "text": "x"}, "path": "/etc/passwd"}"#).contains("unknown field"));
        assert!(refused(r#"{"control": {"version": 1, "text": "x", "targets": [{"joint": "tail", "frame": 0, "position": [0, 0, 0]}]}}"#)
            .contains("tail"));
        assert!(refused(
            r#"{"control": {"version": 1, "text": "x", "length": 40, "targets": [{"joint": 0, "frame": 40, "position": [0, 0, 0]}]}}"#
        )
        .contains("frame 40"));
        assert!(refused(r#"{"control": {"version": 1, "text": "x"}, "seed": 1e400}"#).contains("the request"));
    }
}
