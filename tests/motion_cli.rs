//! `maskcontrol motion ...` on the real HumanML3D vectors, and its handling of bad input.

mod common;

use common::*;
use maskcontrol_data::humanml3d::{read_features, read_joints};

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn to_joints_reproduces_new_joints() {
    let dir = tmp();
    let out = dir.path().join("j.npy");
    let o = maskcontrol(&[
        "motion",
        "to-joints",
        "--features",
        path_str(&humanml3d_sample("012314_new_joint_vecs.npy")),
        "--out",
        path_str(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = read_joints(&out).unwrap().to_flat();
    let want = read_joints(&humanml3d_sample("012314_new_joints.npy")).unwrap().to_flat();
    assert_eq!(got.len(), want.len());
    assert!(max_abs(&got, &want) <= 1e-5);
}

#[test]
fn to_joints_denormalises_with_mean_and_std() {
    // Normalise the sample with the dataset statistics, then ask the CLI to undo it.
    let dir = tmp();
    let mean = humanml3d_sample("Mean.npy");
    let std = humanml3d_sample("Std.npy");
    let norm = maskcontrol_data::humanml3d::read_normalizer(&mean, &std).unwrap();
    let raw = read_features(&humanml3d_sample("012314_new_joint_vecs.npy")).unwrap();
    let normalised = dir.path().join("n.npy");
    maskcontrol_data::humanml3d::write_features(&normalised, &norm.normalize(&raw)).unwrap();
    let out = dir.path().join("j.npy");
    let o = maskcontrol(&[
        "motion",
        "to-joints",
        "--features",
        path_str(&normalised),
        "--mean",
        path_str(&mean),
        "--std",
        path_str(&std),
        "--out",
        path_str(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = read_joints(&out).unwrap().to_flat();
    let want = read_joints(&humanml3d_sample("012314_new_joints.npy")).unwrap().to_flat();
    assert!(max_abs(&got, &want) <= 1e-4);
}

#[test]
fn to_features_reproduces_the_humanml3d_processing() {
    let dir = tmp();
    let out = dir.path().join("f.npy");
    let o =
        maskcontrol(&["motion", "to-features", "--joints", path_str(&humanml3d_sample("012314_new_joints.npy")), "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = read_features(&out).unwrap().to_flat();
    let want = read_features(&humanml3d_sample("012314_reprocessed_new_joint_vecs.npy")).unwrap().to_flat();
    assert_eq!(got.len(), want.len());
    assert!(max_abs(&got, &want) <= 1e-4);
    let cmp = maskcontrol(&["motion", "compare", path_str(&out), path_str(&humanml3d_sample("012314_reprocessed_new_joint_vecs.npy"))]);
    assert!(cmp.status.success() && stdout(&cmp).contains("foot_contacts"), "{}", stderr(&cmp));
}

#[test]
fn view_writes_a_self_contained_page() {
    let dir = tmp();
    let out = dir.path().join("m.html");
    let o = maskcontrol(&["motion", "view", "--joints", path_str(&humanml3d_sample("012314_new_joints.npy")), "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("<canvas") && html.contains("id=\"play\"") && html.contains("type=\"range\""));
    assert!(!html.contains("http://") && !html.contains("https://"));
}

fn write_npy_header(path: &std::path::Path, descr: &str, shape: &str, data_bytes: usize) {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    bytes.extend(vec![0u8; data_bytes]);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bad_npy_files_get_clear_errors_and_no_output() {
    let dir = tmp();
    let out = dir.path().join("out.npy");
    let cases = [
        ("truncated.npy", "<f4", "(170, 263)", 1000, "truncated"),
        ("ints.npy", "<i4", "(2, 263)", 2 * 263 * 4, "float32 or float64"),
        ("shape.npy", "<f4", "(4, 262)", 4 * 262 * 4, "expected shape (N, 263)"),
    ];
    for (name, descr, shape, bytes, needle) in cases {
        let path = dir.path().join(name);
        write_npy_header(&path, descr, shape, bytes);
        let o = maskcontrol(&["motion", "to-joints", "--features", path_str(&path), "--out", path_str(&out)]);
        assert_clean_failure(&o, needle);
        assert_clean_failure(&o, name);
        assert!(!out.exists());
    }
    let garbage = dir.path().join("garbage.npy");
    std::fs::write(&garbage, b"not an npy file at all").unwrap();
    assert_clean_failure(
        &maskcontrol(&["motion", "to-joints", "--features", path_str(&garbage), "--out", path_str(&out)]),
        "not a valid .npy",
    );
    let missing = dir.path().join("missing.npy");
    assert_clean_failure(&maskcontrol(&["motion", "to-joints", "--features", path_str(&missing), "--out", path_str(&out)]), "missing.npy");
    assert!(!out.exists());
    // Nothing half-written was left behind either.
    let leftovers: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp")).collect();
    assert!(leftovers.is_empty());
}

#[test]
fn nan_features_and_wrong_joint_shapes_are_refused() {
    let dir = tmp();
    let nan = dir.path().join("nan.npy");
    let mut data = vec![0.0f32; 3 * 263];
    data[300] = f32::NAN;
    maskcontrol_data::npy::write_f32(&nan, &[3, 263], &data).unwrap();
    let out = dir.path().join("j.npy");
    assert_clean_failure(
        &maskcontrol(&["motion", "to-joints", "--features", path_str(&nan), "--out", path_str(&out)]),
        "not a finite number",
    );
    let joints = dir.path().join("j21.npy");
    maskcontrol_data::npy::write_f32(&joints, &[5, 21, 3], &vec![0.0; 5 * 21 * 3]).unwrap();
    assert_clean_failure(&maskcontrol(&["motion", "to-features", "--joints", path_str(&joints), "--out", path_str(&out)]), "(N, 22, 3)");
    let one = dir.path().join("one.npy");
    maskcontrol_data::npy::write_f32(&one, &[1, 22, 3], &vec![0.1; 66]).unwrap();
    assert_clean_failure(&maskcontrol(&["motion", "to-features", "--joints", path_str(&one), "--out", path_str(&out)]), "too short");
    assert!(!out.exists());
}

/// `motion from-bvh` on one real CMU take and one Bandai-Namco clip: whole, at 20 fps, upright,
/// on the floor, in the control files' frame; `control from-motion` takes its joints.
#[test]
fn from_bvh_converts_one_cmu_and_one_bandai_namco_file() {
    let dir = tmp();
    let cmu = repo().join("tests/data/cmu/01_01-6s.bvh");
    let cases = [(cmu.clone(), "cmu", 119, 2.0), (bandai_clip("dataset-1_walk-left_tired_001"), "bandai-namco", 91, 3.0)];
    for (file, preset, frames, travel) in cases {
        let out = dir.path().join(preset);
        let o = maskcontrol(&["motion", "from-bvh", path_str(&file), "--preset", preset, "--out", path_str(&out)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let joints = read_joints(&out.join("joints.npy")).unwrap();
        assert_eq!(joints.len(), frames, "{preset}");
        assert_eq!(read_features(&out.join("features.npy")).unwrap().len(), frames);
        assert!(std::fs::read_to_string(out.join("motion.html")).unwrap().contains("\"fps\":20.0"));
        let start = joints.frames[0][0];
        assert!(start[0].abs() < 1e-4 && start[2].abs() < 1e-4, "starts at the origin: {start:?}");
        let lowest = joints.frames.iter().flatten().map(|p| p[1]).fold(f64::MAX, f64::min);
        let head = joints.frames.iter().map(|f| f[15][1]).fold(0.0, f64::max);
        assert!(lowest.abs() < 0.01 && (1.4..2.0).contains(&head), "{preset}: lowest joint {lowest} m, head up to {head} m");
        let last = joints.frames[frames - 1][0];
        let moved = (last[0].powi(2) + last[2].powi(2)).sqrt();
        assert!(moved > travel * 0.6 && last[2] > 0.0, "{preset}: the pelvis travels forward ({last:?})");
        let control = dir.path().join(format!("{preset}.json"));
        let o = maskcontrol(&[
            "control",
            "from-motion",
            "--joints",
            path_str(&out.join("joints.npy")),
            "--every",
            "8",
            "--out",
            path_str(&control),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        maskcontrol_pipeline::control_file::ControlInput::read(&control).unwrap();
    }
    // The wrong map names what the file lacks; a broken file is named with its problem.
    let o = maskcontrol(&["motion", "from-bvh", path_str(&cmu), "--preset", "bandai-namco", "--out", path_str(&dir.path().join("x"))]);
    assert_clean_failure(&o, "01_01-6s.bvh");
    assert!(stderr(&o).contains("lacks"), "{}", stderr(&o));
    let broken = dir.path().join("broken.bvh");
    std::fs::write(&broken, "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n").unwrap();
    assert_clean_failure(&maskcontrol(&["motion", "from-bvh", path_str(&broken), "--out", path_str(&dir.path().join("y"))]), "broken.bvh");
    assert!(!dir.path().join("y").exists(), "nothing written for a broken file");
}
