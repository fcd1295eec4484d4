//! Every value of `shared/data/metrics-reference/metrics_reference.json` (the formulas of
//! reference §7 computed with numpy/scipy by an implementation independent of this one) is
//! reproduced to 1e-6.

use std::path::PathBuf;

use maskcontrol_metrics::control::{control_errors, foot_skating_ratio, Averaging, JointTarget};
use maskcontrol_metrics::text_motion::{diversity_of_pairs, fid, matching_score, r_precision};
use maskcontrol_motion::Joints;
use serde_json::Value;

const TOLERANCE: f64 = 1e-6;

fn reference() -> Value {
    let shared = std::env::var_os("MASKCONTROL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    let file = shared.join("data/metrics-reference/metrics_reference.json");
    let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e} (set MASKCONTROL_SHARED)", file.display()));
    serde_json::from_str(&text).unwrap()
}

fn case(name: &str) -> Value {
    reference()["cases"].as_array().unwrap().iter().find(|c| c["name"] == name).unwrap_or_else(|| panic!("no case {name}")).clone()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(f).collect()).collect()
}

fn joints(v: &Value) -> Joints {
    let frames = v
        .as_array()
        .unwrap()
        .iter()
        .map(|frame| {
            let mut pose = [[0.0; 3]; 22];
            for (j, p) in frame.as_array().unwrap().iter().enumerate() {
                pose[j] = [f(&p[0]), f(&p[1]), f(&p[2])];
            }
            pose
        })
        .collect();
    Joints { frames }
}

fn close(what: &str, ours: f64, theirs: f64) {
    assert!((ours - theirs).abs() <= TOLERANCE, "{what}: ours {ours}, reference {theirs}");
}

#[test]
fn control_errors_in_both_averagings() {
    let c = case("control_errors");
    let (motion, goal) = (joints(&c["joints"]), joints(&c["targets"]));
    let mut targets = vec![];
    for (frame, row) in c["mask"].as_array().unwrap().iter().enumerate() {
        for (joint, on) in row.as_array().unwrap().iter().enumerate() {
            if on.as_bool().unwrap_or_else(|| f(on) != 0.0) {
                targets.push(JointTarget { frame, joint, position: goal.frames[frame][joint] });
            }
        }
    }
    assert!(!targets.is_empty());
    for (key, averaging) in [("per_frame_joint_mean", Averaging::PerFrame), ("per_entry", Averaging::PerEntry)] {
        let expected = &c[key];
        for threshold in [20, 50] {
            let e = control_errors(&motion, &targets, threshold as f64 / 100.0, averaging);
            close(&format!("{key} traj_err_{threshold}cm"), e.traj_err, f(&expected[format!("traj_err_{threshold}cm")]));
            close(&format!("{key} loc_err_{threshold}cm"), e.loc_err, f(&expected[format!("loc_err_{threshold}cm")]));
            close(&format!("{key} avg_err_m"), e.avg_err_m, f(&expected["avg_err_m"]));
        }
    }
}

#[test]
fn skating_ratio() {
    let c = case("skating");
    let expected = c["skating_ratio"].as_array().unwrap();
    for (i, motion) in c["motions"].as_array().unwrap().iter().enumerate() {
        close(&format!("skating motion {i}"), foot_skating_ratio(&joints(motion), 20.0), f(&expected[i]));
    }
}

#[test]
fn frechet_distance() {
    let c = case("fid");
    let (a, b, cc) = (rows(&c["a"]), rows(&c["b"]), rows(&c["c"]));
    close("fid a a", fid(&a, &a), f(&c["fid_a_a"]));
    close("fid a b", fid(&a, &b), f(&c["fid_a_b"]));
    close("fid a c", fid(&a, &cc), f(&c["fid_a_c"]));
}

#[test]
fn r_precision_matching_score_and_diversity() {
    let c = case("text_motion");
    let (text, motion) = (rows(&c["text"]), rows(&c["motion"]));
    let r = r_precision(&text, &motion).unwrap();
    for (k, expected) in c["r_precision_top1_2_3"].as_array().unwrap().iter().enumerate() {
        close(&format!("R-precision top-{}", k + 1), r[k], f(expected));
    }
    close("matching score", matching_score(&text, &motion).unwrap(), f(&c["matching_score"]));
    let pairs: Vec<Vec<usize>> = c["diversity_pairs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_array().unwrap().iter().map(|i| i.as_u64().unwrap() as usize).collect())
        .collect();
    close("diversity", diversity_of_pairs(&motion, &pairs[0], &pairs[1]), f(&c["diversity"]));
}
