//! `.npy` arrays (float32 / float64, C order) through the `npyz` crate.

use std::path::Path;

use npyz::{DType, NpyFile, TypeChar, WriterBuilder};

use crate::fsutil::write_atomic;
use crate::{DataError, Result};

/// A float array read from a `.npy` file, converted to f32.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Array {
    /// Fail unless the shape is `[any, rest...]`, naming the file.
    pub fn expect_trailing(&self, path: &Path, rest: &[usize]) -> Result<usize> {
        let ok = self.shape.len() == rest.len() + 1 && self.shape[1..] == *rest;
        if !ok {
            let want: Vec<String> = std::iter::once("N".to_string()).chain(rest.iter().map(|d| d.to_string())).collect();
            return Err(DataError::file(path, format!("expected shape ({}), found {:?}", want.join(", "), self.shape)));
        }
        Ok(self.shape[0])
    }
}

/// Read a float32 or float64 `.npy`, checking its header against its size.
pub fn read(path: &Path) -> Result<Array> {
    let bytes = std::fs::read(path).map_err(|e| DataError::file(path, format!("cannot read: {e}")))?;
    parse(&bytes).map_err(|problem| DataError::file(path, problem))
}

fn parse(bytes: &[u8]) -> std::result::Result<Array, String> {
    let mut rest: &[u8] = bytes;
    let header = npyz::NpyHeader::from_reader(&mut rest).map_err(|e| format!("not a valid .npy file ({e})"))?;
    let have = rest.len();
    let npy = NpyFile::with_header(header, rest);
    if npy.order() != npyz::Order::C {
        return Err("Fortran-ordered arrays are not supported; save it in C order".into());
    }
    let shape: Vec<usize> = npy.shape().iter().map(|d| *d as usize).collect();
    let (is_float, width) = match npy.dtype() {
        DType::Plain(ts) => (ts.type_char() == TypeChar::Float, ts.num_bytes().unwrap_or(0)),
        other => return Err(format!("expected a float array, found dtype {}", other.descr())),
    };
    if !is_float || !(width == 4 || width == 8) {
        return Err(format!("expected float32 or float64 data, found dtype {}", npy.dtype().descr()));
    }
    let count: usize = shape.iter().product();
    if have < count * width {
        return Err(format!(
            "truncated: the header declares shape {shape:?} ({} bytes of data) but only {have} bytes follow",
            count * width
        ));
    }
    let data = if width == 4 {
        npy.into_vec::<f32>().map_err(|e| format!("cannot decode float32 data: {e}"))?
    } else {
        npy.into_vec::<f64>().map_err(|e| format!("cannot decode float64 data: {e}"))?.into_iter().map(|x| x as f32).collect()
    };
    Ok(Array { shape, data })
}

/// Write a float32 C-order `.npy` atomically.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    write(path, shape, data)
}

/// Write a float64 C-order `.npy` atomically.
pub fn write_f64(path: &Path, shape: &[usize], data: &[f64]) -> Result<()> {
    write(path, shape, data)
}

fn write<T: npyz::AutoSerialize + Copy>(path: &Path, shape: &[usize], data: &[T]) -> Result<()> {
    check_len(path, shape, data.len())?;
    let dims: Vec<u64> = shape.iter().map(|d| *d as u64).collect();
    write_atomic(path, |w| {
        let mut writer = npyz::WriteOptions::new().default_dtype().shape(&dims).writer(w).begin_nd()?;
        writer.extend(data.iter().copied())?;
        writer.finish()
    })
}

fn check_len(path: &Path, shape: &[usize], len: usize) -> Result<()> {
    if shape.iter().product::<usize>() != len {
        return Err(DataError::file(path, format!("internal: shape {shape:?} does not hold {len} values")));
    }
    Ok(())
}
