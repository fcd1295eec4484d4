//! `maskcontrol prepare bvh` on real Bandai-Namco clips, and its handling of bad input.

mod common;

use std::path::Path;

use common::*;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_metrics::physical::pelvis_travel;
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
    // A header declaring a billion frames over one line of motion: refused, nothing allocated.
    let header: String =
        good.lines().take_while(|l| !l.starts_with("Frame Time")).filter(|l| !l.starts_with("Frames:")).map(|l| format!("{l}\n")).collect();
    let first_line = good.lines().skip_while(|l| !l.starts_with("Frame Time")).nth(1).unwrap();
    let huge = header.replace("MOTION\n", "MOTION\nFrames: 1000000000\n")
        + good.lines().find(|l| l.starts_with("Frame Time")).unwrap()
        + "\n"
        + first_line
        + "\n";
    prepare_fails(&[("dataset-2_walk_normal_005.bvh", huge)], "'Frames: 1000000000' of 132 channels cannot fit");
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

/// The common 31-joint BVH conversion of the CMU database: its hierarchy with subject 01's
/// offsets (in its units of about 5.6 cm). Hips, LHipJoint, RHipJoint, LowerBack, Neck, the
/// shoulders, finger bases and thumbs sit at offset 0 0 0 from their parents, as in real files.
const CMU_HIERARCHY: &[(&str, Option<&str>, [f64; 3])] = &[
    ("Hips", None, [0.0, 0.0, 0.0]),
    ("LHipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
    ("LeftUpLeg", Some("LHipJoint"), [1.85590, -1.73949, 0.84976]),
    ("LeftLeg", Some("LeftUpLeg"), [2.36836, -6.50702, 0.0]),
    ("LeftFoot", Some("LeftLeg"), [2.53268, -6.95849, 0.0]),
    ("LeftToeBase", Some("LeftFoot"), [0.15935, -0.43781, 1.94506]),
    ("RHipJoint", Some("Hips"), [0.0, 0.0, 0.0]),
    ("RightUpLeg", Some("RHipJoint"), [-1.68297, -1.73949, 0.84976]),
    ("RightLeg", Some("RightUpLeg"), [-2.44709, -6.72334, 0.0]),
    ("RightFoot", Some("RightLeg"), [-2.43843, -6.69953, 0.0]),
    ("RightToeBase", Some("RightFoot"), [-0.20854, -0.57295, 2.02172]),
    ("LowerBack", Some("Hips"), [0.0, 0.0, 0.0]),
    ("Spine", Some("LowerBack"), [-0.01560, 2.23971, -0.03712]),
    ("Spine1", Some("Spine"), [0.05490, 2.19225, -0.19086]),
    ("Neck", Some("Spine1"), [0.0, 0.0, 0.0]),
    ("Neck1", Some("Neck"), [-0.12403, 1.43168, 0.27585]),
    ("Head", Some("Neck1"), [0.17855, 1.46173, -0.32578]),
    ("LeftShoulder", Some("Spine1"), [0.0, 0.0, 0.0]),
    ("LeftArm", Some("LeftShoulder"), [3.27650, 0.85634, 0.05396]),
    ("LeftForeArm", Some("LeftArm"), [4.96755, 0.0, 0.0]),
    ("LeftHand", Some("LeftForeArm"), [3.35751, 0.0, 0.0]),
    ("LeftFingerBase", Some("LeftHand"), [0.0, 0.0, 0.0]),
    ("LeftHandIndex1", Some("LeftFingerBase"), [0.79697, 0.0, 0.0]),
    ("LThumb", Some("LeftHand"), [0.0, 0.0, 0.0]),
    ("RightShoulder", Some("Spine1"), [0.0, 0.0, 0.0]),
    ("RightArm", Some("RightShoulder"), [-3.24434, 1.02034, 0.34688]),
    ("RightForeArm", Some("RightArm"), [-5.21859, 0.0, 0.0]),
    ("RightHand", Some("RightForeArm"), [-3.36504, 0.0, 0.0]),
    ("RightFingerBase", Some("RightHand"), [0.0, 0.0, 0.0]),
    ("RightHandIndex1", Some("RightFingerBase"), [-0.62044, 0.0, 0.0]),
    ("RThumb", Some("RightHand"), [0.0, 0.0, 0.0]),
];

/// A BVH file of `joints` (ZYX rotations, the root with positions too) and `frames` lines of
/// channel values.
fn bvh_text(joints: &[(&str, Option<&str>, [f64; 3])], fps: f64, frames: &[Vec<f64>]) -> String {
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
        let children: Vec<usize> = (0..joints.len()).filter(|k| joints[*k].1 == Some(name)).collect();
        if children.is_empty() {
            out.push_str(&format!("{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 0 1\n{pad}  }}\n"));
        }
        for k in children {
            emit(out, joints, k, depth + 1);
        }
        out.push_str(&format!("{pad}}}\n"));
    }
    let mut text = String::from("HIERARCHY\n");
    emit(&mut text, joints, 0, 0);
    text.push_str(&format!("MOTION\nFrames: {}\nFrame Time: {}\n", frames.len(), 1.0 / fps));
    for v in frames {
        text.push_str(&v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" "));
        text.push('\n');
    }
    text
}

/// Convert one clip with `prepare bvh --preset`, returning its prepared joints.
fn prepare_one(preset: &str, stem: &str, text: &str) -> maskcontrol_motion::Joints {
    // The split is a hash of the clip's id, and a dataset needs a train clip.
    let name = (0..).map(|i| format!("{stem}_{i}")).find(|n| maskcontrol_data::prepare::split_of(n) == Split::Train).unwrap();
    let input = tempfile::tempdir().unwrap();
    std::fs::write(input.path().join(format!("{name}.bvh")), text).unwrap();
    std::fs::write(input.path().join(format!("{name}.txt")), "a person stands with the arms out.\n").unwrap();
    let out = tempfile::tempdir().unwrap();
    let ds = out.path().join("ds");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(input.path()), "--preset", preset, "--out", path_str(&ds)]);
    assert!(o.status.success(), "{}", stderr(&o));
    maskcontrol_data::humanml3d::read_joints(&ds.join(format!("new_joints/{name}.npy"))).unwrap()
}

/// What a converted person standing still must look like: HumanML3D's bone lengths, the head
/// about 1.5 m above the floor, facing +Z at the start.
fn assert_plausible_person(joints: &maskcontrol_motion::Joints) {
    let first = &joints.frames[0];
    let lengths = bone_lengths(first);
    for j in 1..22 {
        assert!((lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs() < 1e-6, "joint {j}: {} vs {}", lengths[j], HUMANML3D_BONE_LENGTHS[j]);
    }
    let floor = first.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let head = first[15][1] - floor;
    assert!((1.35..1.75).contains(&head), "head {head:.3} m above the floor");
    let facing = facing_direction(first);
    assert!(facing[2] > 0.99, "facing {facing:?}");
    let worst_bone = (1..22).map(|j| (lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs()).fold(0.0, f64::max);
    println!("head {head:.3} m above the floor, facing {facing:.3?}, largest bone-length difference {worst_bone:.1e} m");
    // Left is the person's left: +X when facing +Z.
    assert!(first[1][0] > first[2][0] && first[16][0] > first[17][0]);
}

#[test]
fn cmu_preset_converts_the_common_cmu_hierarchy() {
    // Two seconds at 120 fps standing in the rest pose, swaying the root a little along +Z.
    let channels = 6 + 3 * (CMU_HIERARCHY.len() - 1);
    let frames: Vec<Vec<f64>> = (0..240)
        .map(|f| {
            let mut v = vec![0.0; channels];
            v[1] = 17.0; // the root's position channels replace its OFFSET
            v[2] = (f as f64 * 0.05).sin() * 0.2;
            v
        })
        .collect();
    let joints = prepare_one("cmu", "cmu_01_rest", &bvh_text(CMU_HIERARCHY, 120.0, &frames));
    // 40 frames at 20 fps; the dataset keeps the 39 that have a velocity, as HumanML3D does.
    assert_eq!(joints.len(), 39);
    assert_plausible_person(&joints);
}

#[test]
fn mixamo_preset_converts_a_mixamo_hierarchy() {
    // A Mixamo-style rig in centimetres, T-pose, facing +Z (offsets of an adult character).
    let m = |n: &str| format!("mixamorig:{n}");
    let names: Vec<(String, Option<String>, [f64; 3])> = [
        ("Hips", None, [0.0, 0.0, 0.0]),
        ("Spine", Some("Hips"), [0.0, 10.0, -1.0]),
        ("Spine1", Some("Spine"), [0.0, 12.0, 0.0]),
        ("Spine2", Some("Spine1"), [0.0, 13.0, 0.0]),
        ("Neck", Some("Spine2"), [0.0, 15.0, 1.0]),
        ("Head", Some("Neck"), [0.0, 10.0, 3.0]),
        ("LeftShoulder", Some("Spine2"), [6.0, 11.0, 0.0]),
        ("LeftArm", Some("LeftShoulder"), [12.0, 0.0, 0.0]),
        ("LeftForeArm", Some("LeftArm"), [27.0, 0.0, 0.0]),
        ("LeftHand", Some("LeftForeArm"), [28.0, 0.0, 0.0]),
        ("RightShoulder", Some("Spine2"), [-6.0, 11.0, 0.0]),
        ("RightArm", Some("RightShoulder"), [-12.0, 0.0, 0.0]),
        ("RightForeArm", Some("RightArm"), [-27.0, 0.0, 0.0]),
        ("RightHand", Some("RightForeArm"), [-28.0, 0.0, 0.0]),
        ("LeftUpLeg", Some("Hips"), [9.0, -6.0, 0.0]),
        ("LeftLeg", Some("LeftUpLeg"), [0.0, -44.0, 0.0]),
        ("LeftFoot", Some("LeftLeg"), [0.0, -44.0, -2.0]),
        ("LeftToeBase", Some("LeftFoot"), [0.0, -7.0, 13.0]),
        ("RightUpLeg", Some("Hips"), [-9.0, -6.0, 0.0]),
        ("RightLeg", Some("RightUpLeg"), [0.0, -44.0, 0.0]),
        ("RightFoot", Some("RightLeg"), [0.0, -44.0, -2.0]),
        ("RightToeBase", Some("RightFoot"), [0.0, -7.0, 13.0]),
    ]
    .into_iter()
    .map(|(n, p, o)| (m(n), p.map(m), o))
    .collect();
    let joints: Vec<(&str, Option<&str>, [f64; 3])> = names.iter().map(|(n, p, o)| (n.as_str(), p.as_deref(), *o)).collect();
    let channels = 6 + 3 * (joints.len() - 1);
    let frames: Vec<Vec<f64>> = (0..90)
        .map(|f| {
            let mut v = vec![0.0; channels];
            v[1] = 104.0;
            v[2] = f as f64 * 0.5; // a slow drift forward
            v
        })
        .collect();
    let prepared = prepare_one("mixamo", "mixamo_tpose", &bvh_text(&joints, 30.0, &frames));
    assert_eq!(prepared.len(), 59); // 60 frames at 20 fps, less the last (no velocity)
    assert_plausible_person(&prepared);
}
