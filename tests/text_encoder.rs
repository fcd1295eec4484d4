//! The sentence encoders: the Rust MiniLM against sentence-transformers' own outputs, and CLIP's
//! text transformer loaded from a small random Hugging Face-style checkpoint.

mod common;

use std::collections::HashMap;
use std::path::Path;

use burn::tensor::Device;
use common::*;
use maskcontrol_pipeline::text::TextEncoder;

fn minilm_dir() -> std::path::PathBuf {
    let dir = repo().join(maskcontrol_pipeline::text::DEFAULT_DIR);
    assert!(dir.join("model.safetensors").is_file(), "MiniLM not installed at {} (run scripts/setup-text-encoder.sh)", dir.display());
    dir
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb)
}

#[test]
fn minilm_reproduces_sentence_transformers() {
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shared().join("data/text-encoder/minilm_reference.json")).unwrap()).unwrap();
    let sentences: Vec<&str> = reference["sentences"].as_array().unwrap().iter().map(|s| s.as_str().unwrap()).collect();
    let device = Device::flex();
    let encoder = TextEncoder::load(&minilm_dir(), &device).unwrap();
    assert_eq!(encoder.dim(), 384);
    // Token ids, one sentence at a time (the reference lists them unpadded).
    for (i, s) in sentences.iter().enumerate() {
        let tokens = encoder.tokenize(&[s]).unwrap();
        let want: Vec<u32> = reference["input_ids"][i].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        assert_eq!(tokens.ids[0], want, "token ids of {s:?}");
    }
    // Embeddings, as one padded batch.
    let got = encoder.embed(&sentences, 8, &device).unwrap();
    for (i, e) in got.iter().enumerate() {
        let want: Vec<f32> = reference["embeddings"][i].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        let c = cosine(e, &want);
        eprintln!("{:?}: cosine {c:.7}", sentences[i]);
        assert!(c >= 0.9999, "{:?}: cosine similarity {c}", sentences[i]);
    }
}

#[test]
fn text_embed_command_writes_embeddings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("e.npy");
    let o = maskcontrol(&[
        "text",
        "embed",
        "--text",
        "a person waves the right hand",
        "--text",
        "someone runs",
        "--out",
        path_str(&out),
        "--model-dir",
        path_str(&minilm_dir()),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = maskcontrol_data::npy::read(&out).unwrap();
    assert_eq!(a.shape, vec![2, 384]);
    let norm: f32 = a.data[..384].iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!((norm - 1.0).abs() < 1e-4);
    assert_clean_failure(
        &maskcontrol(&["text", "embed", "--text", "x", "--out", path_str(&out), "--model-dir", path_str(dir.path())]),
        "config.json",
    );
}

/// A random CLIP text checkpoint in Hugging Face layout (tiny sizes) with a word-level tokenizer.
fn write_random_clip(dir: &Path, with_projection: bool, drop: Option<&str>) {
    let (vocab, hidden, ff, layers, positions, proj) = (12usize, 16usize, 32usize, 2usize, 8usize, 8usize);
    let mut tensors: Vec<(String, Vec<usize>)> = vec![
        ("text_model.embeddings.token_embedding.weight".into(), vec![vocab, hidden]),
        ("text_model.embeddings.position_embedding.weight".into(), vec![positions, hidden]),
        ("text_model.final_layer_norm.weight".into(), vec![hidden]),
        ("text_model.final_layer_norm.bias".into(), vec![hidden]),
    ];
    for l in 0..layers {
        for p in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            tensors.push((format!("text_model.encoder.layers.{l}.self_attn.{p}.weight"), vec![hidden, hidden]));
            tensors.push((format!("text_model.encoder.layers.{l}.self_attn.{p}.bias"), vec![hidden]));
        }
        for n in ["layer_norm1", "layer_norm2"] {
            tensors.push((format!("text_model.encoder.layers.{l}.{n}.weight"), vec![hidden]));
            tensors.push((format!("text_model.encoder.layers.{l}.{n}.bias"), vec![hidden]));
        }
        tensors.push((format!("text_model.encoder.layers.{l}.mlp.fc1.weight"), vec![ff, hidden]));
        tensors.push((format!("text_model.encoder.layers.{l}.mlp.fc1.bias"), vec![ff]));
        tensors.push((format!("text_model.encoder.layers.{l}.mlp.fc2.weight"), vec![hidden, ff]));
        tensors.push((format!("text_model.encoder.layers.{l}.mlp.fc2.bias"), vec![hidden]));
    }
    if with_projection {
        tensors.push(("text_projection.weight".into(), vec![proj, hidden]));
    }
    tensors.retain(|(n, _)| Some(n.as_str()) != drop);
    let mut seed = 1u64;
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(name, shape)| {
            let n: usize = shape.iter().product();
            let bytes = (0..n)
                .flat_map(|_| {
                    seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    let v = ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.2;
                    let v = if name.contains("layer_norm") && name.ends_with("weight") { 1.0 + v } else { v };
                    v.to_le_bytes()
                })
                .collect();
            (name, shape, bytes)
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = data
        .iter()
        .map(|(n, s, b)| (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap()))
        .collect();
    std::fs::write(dir.join("model.safetensors"), safetensors::serialize(views, None::<HashMap<String, String>>).unwrap()).unwrap();
    let config = serde_json::json!({
        "model_type": "clip_text_model", "vocab_size": vocab, "hidden_size": hidden, "intermediate_size": ff,
        "num_hidden_layers": layers, "num_attention_heads": 2, "max_position_embeddings": positions,
        "hidden_act": "quick_gelu", "layer_norm_eps": 1e-5, "eos_token_id": 11, "projection_dim": proj,
    });
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let words = ["<unk>", "a", "person", "walks", "waves", "runs", "the", "right", "hand", "left", "<pad>", "<eot>"];
    let vocab_json: serde_json::Map<String, serde_json::Value> =
        words.iter().enumerate().map(|(i, w)| (w.to_string(), serde_json::json!(i))).collect();
    let tokenizer = serde_json::json!({
        "version": "1.0", "truncation": null, "padding": null, "added_tokens": [], "normalizer": null,
        "pre_tokenizer": { "type": "WhitespaceSplit" }, "post_processor": null, "decoder": null,
        "model": { "type": "WordLevel", "vocab": vocab_json, "unk_token": "<unk>" }
    });
    std::fs::write(dir.join("tokenizer.json"), tokenizer.to_string()).unwrap();
}

#[test]
fn clip_text_transformer_loads_a_hugging_face_checkpoint() {
    let device = Device::flex();
    for with_projection in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        write_random_clip(dir.path(), with_projection, None);
        let encoder = TextEncoder::load(dir.path(), &device).unwrap();
        assert_eq!(encoder.dim(), if with_projection { 8 } else { 16 });
        let e = encoder.embed(&["a person walks <eot>", "a person waves the right hand <eot>"], 4, &device).unwrap();
        assert_eq!(e.len(), 2);
        assert!(e.iter().flatten().all(|v| v.is_finite()));
        assert!(cosine(&e[0], &e[1]) < 0.9999, "different sentences, same embedding");
        // Padding after the end-of-text token does not change a sentence's embedding (causal mask).
        let alone = encoder.embed(&["a person walks <eot>"], 1, &device).unwrap();
        assert!(cosine(&alone[0], &e[0]) > 0.99999);
    }
    let dir = tempfile::tempdir().unwrap();
    write_random_clip(dir.path(), true, Some("text_model.encoder.layers.1.mlp.fc2.weight"));
    let err = TextEncoder::load(dir.path(), &device).err().expect("a missing tensor is an error").to_string();
    assert!(err.contains("layers.1.fc2.weight") && err.contains("missing"), "{err}");
}
