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

/// The length of the header an `.npy` file declares, checked against the file's size before
/// anything of that size is allocated: `\x93NUMPY`, version, then a u16 (version 1) or u32
/// (versions 2, 3) length.
fn check_header_length(bytes: &[u8]) -> std::result::Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a valid .npy file (no \\x93NUMPY magic)".into());
    }
    let (prefix, declared) = match bytes[6] {
        1 => (10, u16::from_le_bytes([bytes[8], bytes[9]]) as usize),
        2 | 3 if bytes.len() >= 12 => (12, u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize),
        v => return Err(format!("not a valid .npy file (version {v}, or cut off)")),
    };
    if prefix + declared > bytes.len() {
        return Err(format!("truncated: the header declares {declared} bytes of header but the file has {} bytes", bytes.len()));
    }
    check_shape_product(&bytes[prefix..prefix + declared])
}

/// `npyz` multiplies the shape's dimensions unchecked (a panic in debug builds, a wrapped count
/// in release), so a shape whose element count does not fit in 64 bits is refused first. A
/// shape that does not parse is left to `npyz`'s own error.
fn check_shape_product(header: &[u8]) -> std::result::Result<(), String> {
    let text = String::from_utf8_lossy(header);
    let Some(at) = text.find("'shape'").or_else(|| text.find("\"shape\"")) else { return Ok(()) };
    let after = &text[at..];
    let (Some(open), Some(close)) = (after.find('('), after.find(')')) else { return Ok(()) };
    if close < open {
        return Ok(());
    }
    // i128, so that `-0` (which npyz reads as 0) is seen too. npyz multiplies dimensions (and
    // the element size) in more than one order, so the product of the non-zero ones, times 8,
    // must fit: then every running product does, whatever the order and wherever a 0 sits.
    let dims: Option<Vec<i128>> =
        after[open + 1..close].split(',').map(str::trim).filter(|d| !d.is_empty()).map(|d| d.parse().ok()).collect();
    let Some(dims) = dims else { return Ok(()) };
    if dims.iter().any(|d| *d < 0 || *d > u64::MAX as i128) {
        return Err(format!("the header declares shape {dims:?}, with a dimension that is not a count"));
    }
    match dims.iter().filter(|d| **d != 0).try_fold(8u64, |n, d| n.checked_mul(*d as u64)) {
        None => Err(format!("the header declares shape {dims:?}, more data than any file holds")),
        Some(_) => Ok(()),
    }
}

/// Parse the bytes of a float32 or float64 `.npy` file.
pub fn parse(bytes: &[u8]) -> std::result::Result<Array, String> {
    check_header_length(bytes)?;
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
    let needed = shape.iter().try_fold(width, |n, d| n.checked_mul(*d));
    match needed {
        Some(n) if n <= have => {}
        Some(n) => return Err(format!("truncated: the header declares shape {shape:?} ({n} bytes of data) but only {have} bytes follow")),
        None => return Err(format!("the header declares shape {shape:?}, more data than any file holds")),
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
    write_atomic(path, |w| encode_into(w, shape, data))
}

/// A float32 C-order `.npy` file's bytes (what a server hands out without touching the disk).
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "the shape holds the data");
    let mut bytes = Vec::with_capacity(128 + 4 * data.len());
    encode_into(&mut bytes, shape, data).expect("writing to memory does not fail");
    bytes
}

fn encode_into<T: npyz::AutoSerialize + Copy>(w: &mut dyn std::io::Write, shape: &[usize], data: &[T]) -> std::io::Result<()> {
    let dims: Vec<u64> = shape.iter().map(|d| *d as u64).collect();
    let mut writer = npyz::WriteOptions::new().default_dtype().shape(&dims).writer(w).begin_nd()?;
    writer.extend(data.iter().copied())?;
    writer.finish()
}

fn check_len(path: &Path, shape: &[usize], len: usize) -> Result<()> {
    if shape.iter().product::<usize>() != len {
        return Err(DataError::file(path, format!("internal: shape {shape:?} does not hold {len} values")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(shape: &str, data: &[u8]) -> Vec<u8> {
        let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}\n");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        bytes
    }

    #[test]
    fn sizes_from_the_header_are_checked_against_the_file() {
        let ok = parse(&file("(2,)", &[0, 0, 128, 63, 0, 0, 0, 64])).unwrap();
        assert_eq!((ok.shape, ok.data), (vec![2], vec![1.0, 2.0]));
        assert!(parse(&file("(3,)", &[0; 8])).unwrap_err().contains("truncated"));
        let huge = parse(&file("(1000000000, 1000000000, 1000000000)", &[0; 8])).unwrap_err();
        assert!(huge.contains("more data than any file holds"), "{huge}");
        // A version-2 header claiming 4 GB of header text.
        let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
        v2.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(parse(&v2).unwrap_err().contains("declares 4294967295 bytes of header"));
        assert!(parse(b"not npy at all").unwrap_err().contains("magic"));
    }
}
