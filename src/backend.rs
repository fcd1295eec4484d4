//! Run-time backend choice. Each backend is a cargo feature (`flex` by default, `ndarray`,
//! `wgpu`); asking for one that was not compiled in is an error that says how to get it.

use anyhow::{bail, Result};
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// Burn's pure-Rust CPU backend (Flex).
    Cpu,
    /// Burn's ndarray CPU backend (deprecated upstream; much slower for convolutions).
    Ndarray,
    /// GPU through wgpu (Vulkan, Metal or DirectX).
    Wgpu,
}

pub const COMPILED: &[(Backend, bool)] =
    &[(Backend::Cpu, cfg!(feature = "flex")), (Backend::Ndarray, cfg!(feature = "ndarray")), (Backend::Wgpu, cfg!(feature = "wgpu"))];

/// A backend named in a config file.
pub fn parse(name: &str) -> Result<Backend> {
    <Backend as clap::ValueEnum>::from_str(name, true).map_err(|_| anyhow::anyhow!("unknown backend '{name}' (cpu, ndarray, wgpu)"))
}

/// The device for a backend.
#[allow(unreachable_code, deprecated)]
pub fn device(backend: Backend) -> Result<Device> {
    match backend {
        Backend::Cpu => {
            #[cfg(feature = "flex")]
            return Ok(Device::flex());
            bail!("this build has no CPU backend; rebuild with `--features flex`")
        }
        Backend::Ndarray => {
            #[cfg(feature = "ndarray")]
            return Ok(Device::ndarray());
            bail!("this build has no ndarray backend; rebuild with `--features ndarray`")
        }
        Backend::Wgpu => {
            #[cfg(feature = "wgpu")]
            return Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice));
            bail!("this build has no wgpu backend; rebuild with `--features wgpu`")
        }
    }
}

/// `maskcontrol backends`: list what was compiled in and run the differentiable
/// features -> joints maths on the chosen backend.
pub fn check(chosen: Backend) -> Result<()> {
    for (b, compiled) in COMPILED {
        let name = format!("{b:?}").to_lowercase();
        println!("{name:8} {}", if *compiled { "compiled in" } else { "not compiled (cargo feature missing)" });
    }
    let device = device(chosen)?;
    let start = std::time::Instant::now();
    let mut features = vec![0.0f32; 2 * 49 * maskcontrol_motion::FEATURE_DIM];
    for (i, f) in features.iter_mut().enumerate() {
        *f = ((i % 263) as f32 * 0.37).sin() * 0.05;
    }
    let x = Tensor::<3>::from_data(TensorData::new(features, [2, 49, maskcontrol_motion::FEATURE_DIM]), &device);
    let joints = maskcontrol_motion::tensor::recover_from_ric(x);
    let values = joints.into_data().try_into_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    if values.len() != 2 * 49 * 22 * 3 || values.iter().any(|v| !v.is_finite()) {
        bail!("the {chosen:?} backend returned wrong values");
    }
    println!("{chosen:?}: features -> joints on a [2, 49, 263] batch ran in {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    Ok(())
}
