//! `maskcontrol bench` on tiny random models: every part and run timed, the JSON keys scripts
//! read, and a clean error for an unknown run.

mod common;

use common::*;

#[test]
fn bench_times_every_part_and_run() {
    let root = tempfile::tempdir().unwrap();
    let json = root.path().join("bench.json");
    let o = maskcontrol(&["bench", "--sizes", "tiny", "--runs", "2", "--presets", "base,regularizer,fast", "--json", path_str(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for part in [
        "text_encoding",
        "masked_transformer_pass",
        "masked_transformer_pass_with_regularizer",
        "residual_transformer_pass",
        "decoder_forward",
        "logits_optimization_iteration",
    ] {
        let p = &r["parts"][part];
        let (ms, min, max) = (p["ms"].as_f64().unwrap(), p["min_ms"].as_f64().unwrap(), p["max_ms"].as_f64().unwrap());
        assert!(ms > 0.0 && min <= ms && ms <= max, "{part}: {p}");
    }
    for run in ["base", "regularizer", "fast"] {
        let p = &r["presets"][run];
        let (s, min, max) = (p["seconds"].as_f64().unwrap(), p["min"].as_f64().unwrap(), p["max"].as_f64().unwrap());
        assert!(s > 0.0 && min <= s && s <= max, "{run}: {p}");
    }
    // fast = base work + 20 optimisation iterations: slower than the base.
    assert!(r["presets"]["fast"]["seconds"].as_f64() > r["presets"]["base"]["seconds"].as_f64(), "{r}");
    assert_clean_failure(&maskcontrol(&["bench", "--sizes", "tiny", "--presets", "turbo"]), "turbo");
    // The parts alone, as the side-by-side harness asks for them.
    let o = maskcontrol(&["bench", "--sizes", "tiny", "--runs", "1", "--presets", "none", "--json", path_str(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["presets"].as_object().map(|p| p.len()), Some(0), "{r}");
}
