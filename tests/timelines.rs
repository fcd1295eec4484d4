//! Timelines, long motions and editing through the command line with the committed model: the
//! windows join without a jump, kept frames come back exactly, bad files fail cleanly.

mod common;

use common::*;
use maskcontrol_data::humanml3d::read_joints;
use maskcontrol_metrics::control::distance;
use maskcontrol_metrics::realism::max_joint_speed;
use maskcontrol_motion::Joints;

/// The fastest joint of any frame step (m/s). The train clips' 99.9th percentile is 8.7 m/s
/// (docs/results/timelines.md); a window that did not meet its pins jumps far beyond it.
fn fastest(j: &Joints) -> f64 {
    max_joint_speed(j, 20.0).into_iter().fold(0.0, f64::max)
}

#[test]
fn a_timeline_beyond_a_canvas_joins_its_windows_and_bad_timelines_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let timeline = dir.path().join("t.json");
    std::fs::write(
        &timeline,
        r#"{"version": 1, "length": 260, "tracks": [
            {"text": "a person walks forward", "body_parts": ["legs", "spine"], "start": 0, "end": 260},
            {"text": "a person raises the left hand", "body_parts": ["left_arm"], "start": 60, "end": 160}]}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = maskcontrol(&["generate", "--timeline", path_str(&timeline), "--preset", "balanced", "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let joints = read_joints(&out.join("joints.npy")).unwrap();
    let stitched = read_joints(&out.join("stitched.npy")).unwrap();
    assert_eq!((joints.len(), stitched.len()), (260, 260));
    let windows: Vec<[usize; 2]> = serde_json::from_str(&std::fs::read_to_string(out.join("windows.json")).unwrap()).unwrap();
    assert!(windows.len() == 2 && windows[1][0] + 40 <= windows[0][1], "{windows:?}");
    assert!(fastest(&joints) < 8.7, "no jump where the windows meet: {} m/s", fastest(&joints));
    // The final pass follows the stitched motion's pelvis.
    let pelvis =
        joints.frames.iter().zip(&stitched.frames).map(|(a, b)| ((a[0][0] - b[0][0]).powi(2) + (a[0][2] - b[0][2]).powi(2)).sqrt());
    let worst = pelvis.fold(0.0, f64::max);
    assert!(worst < 0.3, "the pelvis strays {worst} m from the stitched path");
    assert!(out.join("prompt-1.npy").is_file() && out.join("report.json").is_file() && out.join("motion.html").is_file());
    // prompts.json places each prompt's own motion on the timeline: the stitched left arm is
    // the raise's own (its forearm's length, any facing) at frame t + shift - span[0].
    let placed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("prompts.json")).unwrap()).unwrap();
    assert_eq!(placed[1]["span"], serde_json::json!([50, 170]), "{placed}");
    let (span0, shift) = (placed[1]["span"][0].as_i64().unwrap(), placed[1]["shift"].as_i64().unwrap());
    let raise = read_joints(&out.join("prompt-1.npy")).unwrap();
    let forearm = |j: &Joints, t: usize| distance(j.frames[t][18], j.frames[t][20]);
    let upper = |j: &Joints, t: usize| distance(j.frames[t][9], j.frames[t][20]);
    let off_by = |k: i64| {
        (75..145).map(|t| (upper(&stitched, t) - upper(&raise, (t as i64 + shift - span0 + k) as usize)).abs()).fold(0.0, f64::max)
    };
    assert!(off_by(0) < 1e-4, "the raise's own wrist at its placed frame: {} m off", off_by(0));
    assert!(off_by(5) > 1e-3, "five frames off, the wrist is elsewhere: the check can fail");
    assert!((forearm(&stitched, 100) - forearm(&raise, (100 + shift - span0) as usize)).abs() < 1e-4);

    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"version": 1, "tracks": [{"text": "x", "body_parts": ["legs"], "start": 0, "end": 50},
            {"text": "y", "body_parts": ["legs"], "start": 40, "end": 90}]}"#,
    )
    .unwrap();
    let o = maskcontrol(&["generate", "--timeline", path_str(&bad), "--out", path_str(&dir.path().join("never"))]);
    assert_clean_failure(&o, &format!("{}: tracks 0 (0..50) and 1 (40..90) both move legs", bad.display()));
    assert!(!dir.path().join("never").exists(), "nothing written for a refused timeline");
    let o = maskcontrol(&["generate", "--text", "a person walks", "--length", "300", "--preset", "off", "--out", path_str(&out)]);
    assert_clean_failure(&o, "only Logits Optimization holds a window");
}

#[test]
fn an_edit_keeps_its_frames_exactly_and_its_seams_smooth() {
    let dir = tempfile::tempdir().unwrap();
    let o = maskcontrol(&["generate", "--text", "a person walks forward", "--length", "120", "--out", path_str(&dir.path().join("g"))]);
    assert!(o.status.success(), "{}", stderr(&o));
    let source = dir.path().join("g/joints.npy");
    let original = read_joints(&source).unwrap();
    let out = dir.path().join("edit");
    let n = original.len();
    let keep = format!("0:{},{}:{n}", n / 3, 2 * n / 3);
    let o = maskcontrol(&[
        "edit",
        "--motion",
        path_str(&source),
        "--keep",
        &keep,
        "--text",
        "a person raises the right hand",
        "--out",
        path_str(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let edited = read_joints(&out.join("joints.npy")).unwrap();
    assert_eq!(edited.len(), n);
    for t in (0..n / 3).chain(2 * n / 3..n) {
        assert_eq!(edited.frames[t], original.frames[t], "kept frame {t}");
    }
    assert!(edited.frames[n / 2] != original.frames[n / 2], "the middle is regenerated");
    assert!(fastest(&edited) < 8.7, "seams: {} m/s", fastest(&edited));
    let o =
        maskcontrol(&["edit", "--motion", path_str(&source), "--keep", &format!("0:{}", n + 10), "--text", "x", "--out", path_str(&out)]);
    assert_clean_failure(&o, "beyond the motion's");
    let o = maskcontrol(&["edit", "--motion", path_str(&source), "--keep-joints", "tail", "--text", "x", "--out", path_str(&out)]);
    assert_clean_failure(&o, "unknown body part");
}
