//! `maskcontrol prepare bvh` on real Bandai-Namco clips, and its handling of bad input.

mod common;

use std::path::Path;

use common::*;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_eval::physical::pelvis_travel;
use maskcontrol_motion::retarget::{bone_lengths, facing_direction};
use maskcontrol_motion::skeleton::HUMANML3D_BONE_LENGTHS;

/// A few real clips: short, ordinary and long (windowed), from both archives.
const CLIPS: [&str; 6] = [
    "dataset-2_raise-up-right-hand_normal_031",
    "dataset-2_walk_normal_001",
    "dataset-2_wave-left-hand_normal_013",
    "dataset-2_raise-up-both-hands_active_007",
    "dataset-1_slash_normal_001",
    "dataset-1_bow_active_001",
];

fn copy_clips(dir: &Path) {
    for c in CLIPS {
        std::fs::copy(bandai_clip(c), dir.join(format!("{c}.bvh"))).unwrap();
    }
}

#[test]
fn prepares_a_humanml3d_dataset_from_real_clips() {
    let input = tempfile::tempdir().unwrap();
    copy_clips(input.path());
    let out_root = tempfile::tempdir().unwrap();
    let out = out_root.path().join("ds");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&out), "--mirror"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("6 clips converted"), "{}", stdout(&o));

    let ds = Dataset::open(&out).unwrap();
    let norm = ds.normalizer().unwrap();
    assert_eq!(norm.mean.len(), 263);
    let mut ids: Vec<String> = Split::ALL.iter().flat_map(|s| ds.ids(*s).unwrap()).collect();
    ids.sort();
    // The slash clip is longer than 196 frames: windows, each mirrored.
    assert!(ids.iter().filter(|i| i.starts_with("dataset-1_slash_normal_001-w")).count() >= 2, "{ids:?}");
    assert_eq!(ids.iter().filter(|i| i.starts_with('M')).count() * 2, ids.len());
    for id in &ids {
        let features = ds.features(id).unwrap();
        let joints = ds.joints(id).unwrap();
        assert_eq!(features.len(), joints.len());
        assert!(features.len() <= 196);
        let captions = ds.captions(id).unwrap();
        assert!(captions.len() >= 3, "{id}: {captions:?}");
        // A plausible HumanML3D person: HumanML3D's bones, on the floor, facing +Z at the start.
        for pose in &joints.frames {
            let lengths = bone_lengths(pose);
            for j in 1..22 {
                assert!((lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs() < 1e-5, "{id} joint {j}");
            }
        }
        let lowest = joints.frames.iter().flat_map(|p| p.iter().map(|v| v[1])).fold(f64::INFINITY, f64::min);
        assert!(lowest.abs() < 1e-6, "{id}: floor at {lowest}");
        let head = joints.frames[0][15][1];
        assert!((1.35..1.75).contains(&head), "{id}: head at {head} m");
        let facing = facing_direction(&joints.frames[0]);
        assert!(facing[2] > 0.99, "{id}: starts facing {facing:?}");
    }
    // Left and right are right: the right hand goes up in the raise-right-hand clip.
    let j = ds.joints("dataset-2_raise-up-right-hand_normal_031").unwrap();
    let lift = j.frames.iter().map(|p| p[21][1] - p[20][1]).fold(f64::MIN, f64::max);
    assert!(lift > 0.5, "right wrist only {lift} m above the left");
    let m = ds.joints("Mdataset-2_raise-up-right-hand_normal_031").unwrap();
    let lift = m.frames.iter().map(|p| p[20][1] - p[21][1]).fold(f64::MIN, f64::max);
    assert!(lift > 0.5, "mirrored: left wrist only {lift} m above the right");
    let walk = ds.joints("dataset-2_walk_normal_001").unwrap();
    assert!(walk.frames.last().unwrap()[0][2] > 5.0, "walking forward moves along +Z");
    let captions = ds.captions("Mdataset-2_wave-left-hand_normal_013").unwrap();
    assert!(captions.iter().all(|c| c.text.contains("right") && !c.text.contains("left")), "{captions:?}");
    assert!(out.join("NOTICE.md").is_file());
    assert!(std::fs::read_to_string(out.join("NOTICE.md")).unwrap().contains("CC BY-NC 4.0"));

    // The same input gives the same dataset (stable split and captions).
    let again = out_root.path().join("again");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&again), "--mirror"]);
    assert!(o.status.success());
    for f in ["train.txt", "val.txt", "test.txt", "texts/dataset-2_walk_normal_001.txt", "Std.npy"] {
        assert_eq!(std::fs::read(out.join(f)).unwrap(), std::fs::read(again.join(f)).unwrap(), "{f}");
    }
    let info = maskcontrol(&["dataset", "info", "--data", path_str(&out)]);
    assert!(info.status.success() && stdout(&info).contains("train"), "{}", stderr(&info));
}

#[test]
fn speed_augmentation_adds_faster_and_slower_train_copies_only() {
    let input = tempfile::tempdir().unwrap();
    copy_clips(input.path());
    let out_root = tempfile::tempdir().unwrap();
    let (plain, fast) = (out_root.path().join("plain"), out_root.path().join("fast"));
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&plain)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&fast), "--speeds", "0.8,1.25"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The statistics and the val and test splits are those of the plain dataset.
    for f in ["Mean.npy", "Std.npy", "val.txt", "test.txt"] {
        assert_eq!(std::fs::read(plain.join(f)).unwrap(), std::fs::read(fast.join(f)).unwrap(), "{f}");
    }
    let (p, f) = (Dataset::open(&plain).unwrap(), Dataset::open(&fast).unwrap());
    let train = p.ids(Split::Train).unwrap();
    assert!(!train.is_empty());
    // Every train motion is kept, and each new one is a speed copy (long clips get as many
    // windows as their length at that speed needs).
    let augmented = f.ids(Split::Train).unwrap();
    assert!(train.iter().all(|i| augmented.contains(i)));
    assert!(augmented.iter().all(|i| train.contains(i) || i.contains("-s080") || i.contains("-s125")), "{augmented:?}");
    assert!(augmented.len() >= 3 * train.len() - 2, "{} motions from {}", augmented.len(), train.len());
    for id in train.iter().filter(|i| !i.contains("-w")) {
        let base = p.joints(id).unwrap();
        for (speed, tag) in [(0.8, "s080"), (1.25, "s125")] {
            let expected = (base.len() - 1) as f64 / speed;
            if expected > 196.0 {
                // Slowed past 196 frames: windows, as for a long clip.
                assert!(f.joints(&format!("{id}-{tag}-w00")).is_ok(), "{id} x{speed}: no windows");
                continue;
            }
            let copy = f.joints(&format!("{id}-{tag}")).unwrap();
            assert!((copy.len() as f64 - 1.0 - expected).abs() <= 1.0, "{id} x{speed}: {} frames, {} at speed 1", copy.len(), base.len());
            // The same path, covered in a different time (the last source frame may fall between samples).
            let (far, far_base) = (pelvis_travel(&copy), pelvis_travel(&base));
            assert!((far - far_base).abs() < 0.1, "{id} x{speed}: travels {far} m, {far_base} m at speed 1");
            assert!(!f.captions(&format!("{id}-{tag}")).unwrap().is_empty());
        }
    }
    let o = maskcontrol(&[
        "prepare",
        "bvh",
        "--input",
        path_str(input.path()),
        "--out",
        path_str(&out_root.path().join("bad")),
        "--speeds",
        "0",
    ]);
    assert_clean_failure(&o, "--speeds: 0 is not a speed factor");
    let o = maskcontrol(&[
        "prepare",
        "bvh",
        "--input",
        path_str(input.path()),
        "--out",
        path_str(&out_root.path().join("bad")),
        "--speeds",
        "1.2,1.204",
    ]);
    assert_clean_failure(&o, "1.2 and 1.204 give the same id suffix -s120");
}

fn prepare_fails(files: &[(&str, String)], needle: &str) {
    let input = tempfile::tempdir().unwrap();
    for (name, text) in files {
        std::fs::write(input.path().join(name), text).unwrap();
    }
    let out_root = tempfile::tempdir().unwrap();
    let out = out_root.path().join("ds");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&out)]);
    assert_clean_failure(&o, needle);
    assert!(!out.exists(), "a failed build must leave no output");
    assert_eq!(std::fs::read_dir(out_root.path()).unwrap().count(), 0, "no staging folder left behind");
}

#[test]
fn bad_bvh_input_gets_clear_errors_and_no_output() {
    let good = std::fs::read_to_string(bandai_clip("dataset-2_walk_normal_001")).unwrap();
    // A joint the preset needs is missing (renamed).
    let renamed = good.replace("Hand_R", "Paw_R");
    prepare_fails(&[("dataset-2_walk_normal_001.bvh", good.clone()), ("dataset-2_walk_normal_002.bvh", renamed)], "Hand_R");
    // The MOTION section is cut short.
    let cut: String = good.lines().take(200).map(|l| format!("{l}\n")).collect();
    prepare_fails(&[("dataset-2_walk_normal_003.bvh", cut)], "dataset-2_walk_normal_003.bvh: the MOTION section is short");
    // Not a BVH at all.
    prepare_fails(&[("dataset-2_walk_normal_004.bvh", "hello".into())], "no MOTION section");
    // Nothing to convert.
    prepare_fails(&[], "no .bvh files found");
}

#[test]
fn skip_invalid_converts_the_rest_and_lists_the_bad_clip() {
    let input = tempfile::tempdir().unwrap();
    copy_clips(input.path());
    let good = std::fs::read_to_string(bandai_clip("dataset-2_walk_normal_001")).unwrap();
    std::fs::write(input.path().join("dataset-2_walk_normal_002.bvh"), good.replace("Frames:\t", "Frames: 9999 ")).unwrap();
    let out_root = tempfile::tempdir().unwrap();
    let out = out_root.path().join("ds");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--out", path_str(&out), "--skip-invalid"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("6 clips converted"), "{text}");
    assert!(text.contains("skipped") && text.contains("dataset-2_walk_normal_002.bvh"), "{text}");
    assert!(!out.join("texts/dataset-2_walk_normal_002.txt").exists());
}

#[test]
fn cmu_preset_maps_a_cmu_style_hierarchy() {
    // The 31-joint CMU conversion (Hips, LHipJoint, LeftUpLeg, ...), built here with a rest pose.
    let joints: &[(&str, Option<&str>, [f64; 3])] = &[
        ("Hips", None, [0.0, 17.0, 0.0]),
        ("LHipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
        ("LeftUpLeg", Some("LHipJoint"), [1.6, -0.7, 0.0]),
        ("LeftLeg", Some("LeftUpLeg"), [0.0, -7.2, 0.0]),
        ("LeftFoot", Some("LeftLeg"), [0.0, -7.4, 0.0]),
        ("LeftToeBase", Some("LeftFoot"), [0.0, -0.5, 2.2]),
        ("RHipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
        ("RightUpLeg", Some("RHipJoint"), [-1.6, -0.7, 0.0]),
        ("RightLeg", Some("RightUpLeg"), [0.0, -7.2, 0.0]),
        ("RightFoot", Some("RightLeg"), [0.0, -7.4, 0.0]),
        ("RightToeBase", Some("RightFoot"), [0.0, -0.5, 2.2]),
        ("LowerBack", Some("Hips"), [0.0, 0.0, 0.0]),
        ("Spine", Some("LowerBack"), [0.0, 2.0, 0.1]),
        ("Spine1", Some("Spine"), [0.0, 2.0, 0.0]),
        ("Neck", Some("Spine1"), [0.0, 1.7, 0.0]),
        ("Neck1", Some("Neck"), [0.0, 1.6, 0.1]),
        ("Head", Some("Neck1"), [0.0, 1.6, 0.1]),
        ("LeftShoulder", Some("Spine1"), [1.3, 1.5, 0.0]),
        ("LeftArm", Some("LeftShoulder"), [1.9, 0.0, 0.0]),
        ("LeftForeArm", Some("LeftArm"), [0.3, -4.9, 0.0]),
        ("LeftHand", Some("LeftForeArm"), [0.2, -3.9, 0.2]),
        ("RightShoulder", Some("Spine1"), [-1.3, 1.5, 0.0]),
        ("RightArm", Some("RightShoulder"), [-1.9, 0.0, 0.0]),
        ("RightForeArm", Some("RightArm"), [-0.3, -4.9, 0.0]),
        ("RightHand", Some("RightForeArm"), [-0.2, -3.9, 0.2]),
    ];
    let mut text = String::from("HIERARCHY\n");
    fn emit(out: &mut String, joints: &[(&str, Option<&str>, [f64; 3])], i: usize, depth: usize) {
        let (name, parent, o) = joints[i];
        let pad = "  ".repeat(depth);
        let kind = if parent.is_none() { "ROOT" } else { "JOINT" };
        let channels = if parent.is_none() {
            "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        } else {
            "3 Zrotation Yrotation Xrotation"
        };
        out.push_str(&format!("{pad}{kind} {name}\n{pad}{{\n{pad}  OFFSET {} {} {}\n{pad}  CHANNELS {channels}\n", o[0], o[1], o[2]));
        for (k, j) in joints.iter().enumerate() {
            if j.1 == Some(name) {
                emit(out, joints, k, depth + 1);
            }
        }
        out.push_str(&format!("{pad}}}\n"));
    }
    emit(&mut text, joints, 0, 0);
    let channels = 6 + 3 * (joints.len() - 1);
    text.push_str("MOTION\nFrames: 60\nFrame Time: 0.008333\n");
    for f in 0..60 {
        let mut v = vec![0.0; channels];
        v[1] = 17.0; // the root's position channels replace its OFFSET
        v[2] = f as f64 * 0.1; // walking along +Z
        text.push_str(&v.iter().map(|x: &f64| x.to_string()).collect::<Vec<_>>().join(" "));
        text.push('\n');
    }
    let map = maskcontrol_data::jointmap::JointMap::preset("cmu").unwrap();
    let bvh = maskcontrol_data::bvh::Bvh::parse(&text).unwrap();
    let mapped = map.apply(&bvh).unwrap();
    assert_eq!(mapped.len(), 60);
    // Hips at 17 units = 0.96 m; the left hip to the person's left (+X), the head on top.
    let p = &mapped.frames[0];
    assert!((p[0][1] - 17.0 * 0.056444).abs() < 1e-9);
    assert!(p[1][0] > 0.0 && p[2][0] < 0.0);
    assert!(p[15][1] > p[12][1] && p[12][1] > p[9][1]);
    let resampled = maskcontrol_motion::retarget::resample(&mapped, bvh.fps(), 20.0).unwrap();
    assert_eq!(resampled.len(), 10);
}
