//! Generation with the committed model: a motion depends on its text, length and seed alone,
//! and the command runs from any folder.

mod common;

use common::*;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::Features;
use maskcontrol_pipeline::{Generator, Request};

fn request(text: &str, frames: usize, seed: u64) -> Request {
    Request { text: text.into(), frames, seed }
}

fn largest_difference(a: &Features, b: &Features) -> f64 {
    assert_eq!(a.len(), b.len());
    a.frames.iter().zip(&b.frames).flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs())).fold(0.0, f64::max)
}

#[test]
fn a_prompt_gives_the_same_motion_alone_in_a_batch_and_after_other_work() {
    let device = burn::tensor::Device::flex();
    let generator = Generator::load(&repo().join("models/cpu"), &text_encoder(), &device).unwrap();
    for config in [GenerationConfig::default(), GenerationConfig::momask()] {
        let walk = request("a person walks forward", 120, 7);
        let alone = generator.generate(std::slice::from_ref(&walk), &config).unwrap();
        // Other work in between, the device's global generator drawn from too.
        let _ = generator.generate(&[request("someone bows", 80, 1)], &config).unwrap();
        let _ = burn::tensor::Tensor::<2>::random([8, 8], burn::tensor::Distribution::Default, &device);
        let batch = generator
            .generate(
                &[request("a person waves the right hand", 196, 1), walk.clone(), request("a person raises the left hand", 40, 2)],
                &config,
            )
            .unwrap();
        let again = generator.generate(std::slice::from_ref(&walk), &config).unwrap();
        assert_eq!(alone[0].len(), 120);
        assert_eq!(batch[2].len(), 40);
        assert_eq!(largest_difference(&alone[0], &again[0]), 0.0, "same seed, same process, another motion ({config:?})");
        let in_batch = largest_difference(&alone[0], &batch[1]);
        assert!(in_batch < 1e-4, "the batch changed the motion by {in_batch} ({config:?})");
        // The seed does matter.
        let other = generator.generate(&[request("a person walks forward", 120, 8)], &config).unwrap();
        assert!(largest_difference(&alone[0], &other[0]) > 1e-2);
    }
    let error = generator.generate(&[request("a person walks", 42, 0)], &GenerationConfig::default()).unwrap_err().to_string();
    assert!(error.contains("42 frames") && error.contains("40..=196"), "{error}");
}

#[test]
fn generate_runs_from_any_folder() {
    let elsewhere = tempfile::tempdir().unwrap();
    let run = |home: Option<&str>| {
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_maskcontrol"));
        command.current_dir(elsewhere.path()).args([
            "generate",
            "--text",
            "a person waves the right hand",
            "--length",
            "40",
            "--out",
            "out",
        ]);
        command.env_remove("MASKCONTROL_HOME").env_remove("MASKCONTROL_TEXT_ENCODER");
        if let Some(h) = home {
            command.env("MASKCONTROL_HOME", h);
        }
        command.output().unwrap()
    };
    let o = run(None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(elsewhere.path().join("out/joints.npy").is_file() && elsewhere.path().join("out/motion.html").is_file());
    let o = run(Some(path_str(&repo())));
    assert!(o.status.success(), "{}", stderr(&o));
    let missing = elsewhere.path().join("no-such-home");
    assert_clean_failure(&run(Some(path_str(&missing))), &format!("{}", missing.join("models/cpu").display()));
}

#[test]
fn control_files_from_a_motion_and_bad_control_input() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path();
    let encoder = text_encoder();
    let joints = repo().join("../shared/data/humanml3d-samples/012314_new_joints.npy");
    let control = dir.join("c.json");
    let o = maskcontrol(&[
        "control",
        "from-motion",
        "--joints",
        path_str(&joints),
        "--joint",
        "pelvis,r_hand",
        "--frames",
        "0,40",
        "--out",
        path_str(&control),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c = maskcontrol_pipeline::control_file::ControlInput::read(&control).unwrap();
    let source = maskcontrol_data::humanml3d::read_joints(&joints).unwrap();
    assert_eq!(c.targets.len(), 4);
    assert_eq!(c.targets[3].joint, 21);
    assert_eq!(c.targets[3].position, source.frames[40][21].map(|v| v as f32));
    let generate = |control: &std::path::Path, out: &str| {
        let out = dir.join(out);
        let o = maskcontrol(&[
            "generate",
            "--text",
            "a person walks forward",
            "--control",
            path_str(control),
            "--text-encoder",
            path_str(&encoder),
            "--out",
            path_str(&out),
        ]);
        (o, out)
    };
    let (o, out) = generate(&control, "ok");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("4 targets: mean error"), "{}", stderr(&o));
    assert!(out.join("control.json").is_file());
    // The default preset (accurate) hits targets taken from a real motion.
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(report["metrics"]["max_err_m"].as_f64().unwrap() < 0.02, "{}", report["metrics"]);
    // The targets are drawn in the viewer.
    let html = std::fs::read_to_string(out.join("motion.html")).unwrap();
    assert!(html.contains("\"targets\":[{"), "no targets in the page");

    let bad = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let cases = [
        (
            bad("joint.json", r#"{"version": 1, "targets": [{"joint": "left_toe", "frame": 0, "position": [0, 1, 0]}]}"#),
            "unknown joint \"left_toe\"",
        ),
        (
            bad("frame.json", r#"{"version": 1, "length": 80, "targets": [{"joint": "head", "frame": 80, "position": [0, 1, 0]}]}"#),
            "beyond the length 80",
        ),
        (bad("nan.json", r#"{"version": 1, "targets": [{"joint": "head", "frame": 8, "position": [0, NaN, 0]}]}"#), "no NaN"),
        (bad("version.json", r#"{"version": 7, "targets": []}"#), "version 7 is not supported"),
        (
            bad("late.json", r#"{"version": 1, "targets": [{"joint": "head", "frame": 150, "position": [0, 1, 0]}]}"#),
            "beyond the motion's 120 frames",
        ),
    ];
    for (path, needle) in &cases {
        let (o, _) = generate(path, "bad");
        assert_clean_failure(&o, needle);
        assert!(stderr(&o).contains(path_str(path)), "the error names the file: {}", stderr(&o));
    }
    let dense = dir.join("dense.npy");
    maskcontrol_data::npy::write_f32(&dense, &[4, 21, 3], &vec![f32::NAN; 4 * 21 * 3]).unwrap();
    let (o, _) = generate(&dense, "bad");
    assert_clean_failure(&o, "(frames, 22, 3)");
    assert!(stderr(&o).contains("dense.npy"));
    // An AdamW rate for a schedule that runs only L-BFGS would be ignored: refused instead.
    let o =
        maskcontrol(&["generate", "--text", "a walk", "--control", path_str(&control), "--lr", "0.1", "--out", path_str(&dir.join("lr"))]);
    assert_clean_failure(&o, "--final-optimizer adamw");
}

/// Generate with `control` and the given extra options; the report and the joints.
fn controlled(
    dir: &std::path::Path,
    control: &std::path::Path,
    name: &str,
    extra: &[&str],
) -> (serde_json::Value, maskcontrol_motion::Joints) {
    let out = dir.join(name);
    let encoder = text_encoder();
    let mut args = vec!["generate", "--text", "a person walks forward", "--length", "120", "--control", path_str(control)];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--text-encoder", path_str(&encoder), "--out", path_str(&out)]);
    let o = maskcontrol(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    (report, maskcontrol_data::humanml3d::read_joints(&out.join("joints.npy")).unwrap())
}

#[test]
fn logits_optimization_reaches_a_target_given_as_json_or_dense_and_avoids_an_obstacle() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path();
    let goal = [0.5f32, 0.9, 1.5];
    let json = dir.join("one.json");
    std::fs::write(&json, format!(r#"{{"version": 1, "targets": [{{"joint": "pelvis", "frame": 60, "position": {goal:?}}}]}}"#)).unwrap();
    let dense = dir.join("one.npy");
    let mut data = vec![f32::NAN; 120 * 22 * 3];
    data[60 * 22 * 3..60 * 22 * 3 + 3].copy_from_slice(&goal);
    maskcontrol_data::npy::write_f32(&dense, &[120, 22, 3], &data).unwrap();

    let max_err = |r: &serde_json::Value| r["metrics"]["max_err_m"].as_f64().unwrap();
    let (off, free) = controlled(dir, &json, "off", &["--preset", "off", "--no-regularizer"]);
    let (from_json, a) = controlled(dir, &json, "json", &["--preset", "medium"]);
    let (from_dense, b) = controlled(dir, &dense, "dense", &["--preset", "medium"]);
    assert!(max_err(&off) > 0.2, "the text alone does not put the pelvis there ({} m)", max_err(&off));
    assert!(max_err(&from_json) < 0.01, "medium reaches the target within 1 cm: {}", from_json["metrics"]);
    assert_eq!(a, b, "JSON and the dense array are the same constraint");
    assert_eq!(from_json["targets"], from_dense["targets"]);
    let iterations = from_json["iterations"]["final"].as_u64().unwrap();
    assert!(iterations > 0 && iterations <= 600);
    // accurate: the latent to 3 cm, the feature polish to the 1 mm tolerance.
    let (polished, _) = controlled(dir, &json, "accurate", &["--preset", "accurate"]);
    assert!(max_err(&polished) <= 0.0011, "accurate's polish reaches 1 mm: {}", polished["metrics"]);
    assert!(polished["iterations"]["polish"].as_u64().unwrap() >= 1, "{}", polished["iterations"]);
    assert!(polished["optimization"]["handover"].as_f64() == Some(0.03), "{}", polished["optimization"]);
    // The body stage kept the target while it made the bones rigid.
    let realism = &polished["metrics"]["realism"];
    assert!(realism["bone_range_worst_m"].as_f64().unwrap() < 1e-3, "{realism}");
    assert!(polished["iterations"]["body"].as_u64().unwrap() > 1, "{}", polished["iterations"]);
    // accurate has no per-step stage: its seconds read 0, not -0 (the sum of nothing in f64).
    let seconds = polished["seconds"].as_object().unwrap();
    assert!(seconds.values().all(|v| v.as_f64().unwrap().is_sign_positive()), "{}", polished["seconds"]);

    // A sphere of 0.4 m around where the unconstrained pelvis passes at frame 60.
    let center = free.frames[60][0];
    let sphere = dir.join("sphere.json");
    std::fs::write(
        &sphere,
        format!(
            r#"{{"version": 1, "targets": [], "obstacles": [{{"center": {:?}, "radius": 0.4, "joints": ["pelvis"]}}]}}"#,
            center.map(|v| v as f32)
        ),
    )
    .unwrap();
    let (avoided, moved) = controlled(dir, &sphere, "sphere", &["--preset", "medium"]);
    let inside = |j: &maskcontrol_motion::Joints| {
        j.frames.iter().map(|f| (0..3).map(|i| (f[0][i] - center[i]).powi(2)).sum::<f64>().sqrt()).fold(f64::INFINITY, f64::min)
    };
    assert!(inside(&free) < 0.05, "the free pelvis passes through the centre");
    assert!(inside(&moved) > 0.37, "the pelvis stays outside the sphere: closest {} m; {}", inside(&moved), avoided["terms"]);
}

#[test]
fn bvh_export_reads_back_with_our_importer() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path();
    // A real HumanML3D motion (a rigid skeleton): every joint comes back within 1 cm.
    let joints_file = repo().join("../shared/data/humanml3d-samples/012314_new_joints.npy");
    let out = dir.join("gt.bvh");
    let o = maskcontrol(&["export", "bvh", "--joints", path_str(&joints_file), "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let truth = maskcontrol_data::humanml3d::read_joints(&joints_file).unwrap();
    let bvh = maskcontrol_data::bvh::Bvh::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(bvh.num_frames(), truth.len());
    assert_eq!(bvh.joints.len(), 22);
    let read = bvh.global_positions();
    let mut worst = 0.0f64;
    for (t, frame) in truth.frames.iter().enumerate() {
        for (j, p) in frame.iter().enumerate() {
            let q = read[t][bvh.joint_index(maskcontrol_data::bvh::SMPL_NAMES[j]).unwrap()];
            worst = worst.max((0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt());
        }
    }
    assert!(worst < 0.01, "{worst} m");
    // Bad input: a file that is not joints.
    let features = repo().join("../shared/data/humanml3d-samples/012314_new_joint_vecs.npy");
    let o = maskcontrol(&["export", "bvh", "--joints", path_str(&features), "--out", path_str(&dir.join("bad.bvh"))]);
    assert_clean_failure(&o, "012314_new_joint_vecs.npy");
    assert!(!dir.join("bad.bvh").exists());
    // generate --bvh writes one next to the motion.
    let encoder = text_encoder();
    let wave = |out: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["generate", "--text", "a person waves", "--length", "80", "--bvh", "--text-encoder", path_str(&encoder)];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", path_str(out)]);
        let o = maskcontrol(&args);
        assert!(o.status.success(), "{}", stderr(&o));
    };
    let gen = dir.join("gen");
    wave(&gen, &[]);
    let bvh = maskcontrol_data::bvh::Bvh::parse(&std::fs::read_to_string(gen.join("motion.bvh")).unwrap()).unwrap();
    assert_eq!(bvh.num_frames(), 80);
    // The body stage (on by default) makes the skeleton rigid: the BVH reproduces joints.npy
    // within 1 mm, and features.npy (re-derived from the final joints) gives them back. Without
    // it (the decoder's stretching bones) the BVH misses by centimetres.
    let worst_of = |dir: &std::path::Path| {
        let joints = maskcontrol_data::humanml3d::read_joints(&dir.join("joints.npy")).unwrap();
        let bvh = maskcontrol_data::bvh::Bvh::parse(&std::fs::read_to_string(dir.join("motion.bvh")).unwrap()).unwrap();
        let read = bvh.global_positions();
        let features = maskcontrol_data::humanml3d::read_features(&dir.join("features.npy")).unwrap();
        let recovered = maskcontrol_motion::recover_from_ric(&features);
        let (mut bvh_worst, mut features_worst) = (0.0f64, 0.0f64);
        for (t, frame) in joints.frames.iter().enumerate() {
            for (j, p) in frame.iter().enumerate() {
                let q = read[t][bvh.joint_index(maskcontrol_data::bvh::SMPL_NAMES[j]).unwrap()];
                bvh_worst = bvh_worst.max((0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt());
                let r = recovered.frames[t][j];
                features_worst = features_worst.max((0..3).map(|a| (p[a] - r[a]).powi(2)).sum::<f64>().sqrt());
            }
        }
        (bvh_worst, features_worst)
    };
    let (bvh_worst, features_worst) = worst_of(&gen);
    assert!(bvh_worst < 1e-3 && features_worst < 1e-4, "BVH {bvh_worst} m, features {features_worst} m from joints.npy");
    let raw = dir.join("raw");
    wave(&raw, &["--body-iters", "0"]);
    assert!(worst_of(&raw).0 > 0.01, "the decoder's own skeleton stretches: {:?}", worst_of(&raw));
}
