//! Generation with the committed model: a motion depends on its text, length and seed alone,
//! and the command runs from any folder.

mod common;

use std::path::PathBuf;

use common::*;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::Features;
use maskcontrol_pipeline::{Generator, Request};

fn text_encoder() -> PathBuf {
    let dir = repo().join(maskcontrol_pipeline::text::DEFAULT_DIR);
    assert!(dir.join("model.safetensors").is_file(), "run scripts/setup-text-encoder.sh");
    dir
}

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
