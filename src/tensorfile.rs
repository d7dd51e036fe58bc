//! Named f32 tensors plus string metadata in one file, in the safetensors layout (an 8-byte
//! little-endian header length, a JSON header, raw little-endian data), so Python's
//! `safetensors` opens it too. `__metadata__` carries a format name and version that readers
//! check, and an FNV-1a checksum of the data that catches corruption of the same length.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

#[derive(Serialize, Deserialize)]
struct TensorEntry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// An in-memory tensor file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorFile {
    pub metadata: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl TensorFile {
    /// An empty file of a format.
    pub fn new(format: &str, version: &str) -> Self {
        let mut f = TensorFile::default();
        f.metadata.insert("format".into(), format.into());
        f.metadata.insert("version".into(), version.into());
        f
    }

    pub fn insert(&mut self, name: impl Into<String>, shape: Vec<usize>, values: Vec<f32>) {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        self.tensors.insert(name.into(), (shape, values));
    }

    /// A tensor by name, checked against its expected shape.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> std::result::Result<&[f32], String> {
        let (s, v) = self
            .tensors
            .get(name)
            .ok_or_else(|| format!("tensor {name} is missing"))?;
        if s != shape {
            return Err(format!("tensor {name}: shape {s:?}, expected {shape:?}"));
        }
        Ok(v)
    }

    pub fn meta(&self, key: &str) -> std::result::Result<&str, String> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| format!("__metadata__.{key} is missing"))
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut data = Vec::new();
        let mut header = BTreeMap::new();
        for (name, (shape, values)) in &self.tensors {
            let start = data.len();
            data.extend(values.iter().flat_map(|v| v.to_le_bytes()));
            header.insert(
                name.clone(),
                serde_json::to_value(TensorEntry {
                    dtype: "F32".into(),
                    shape: shape.clone(),
                    data_offsets: [start, data.len()],
                })
                .expect("entry serialises"),
            );
        }
        let mut metadata = self.metadata.clone();
        metadata.insert("checksum".into(), format!("{:016x}", checksum(&data)));
        header.insert(
            "__metadata__".into(),
            serde_json::to_value(metadata).expect("metadata serialises"),
        );
        let mut header = serde_json::to_vec(&header).expect("header serialises");
        header.resize(header.len().div_ceil(8) * 8, b' ');
        let mut bytes = Vec::with_capacity(8 + header.len() + data.len());
        bytes.extend((header.len() as u64).to_le_bytes());
        bytes.extend(header);
        bytes.extend(data);
        bytes
    }

    /// Parse bytes of a file that must be of `format` and `version`.
    pub fn from_bytes(
        bytes: &[u8],
        format: &str,
        version: &str,
    ) -> std::result::Result<Self, String> {
        let header_len = bytes
            .get(..8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
            .ok_or_else(|| format!("truncated: {} bytes, too short for a header", bytes.len()))?;
        let header_end = 8usize
            .checked_add(header_len)
            .filter(|&end| end <= bytes.len())
            .ok_or_else(|| format!("truncated or not a {format} file: header claims {header_len} bytes, file has {}", bytes.len()))?;
        let header: BTreeMap<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..header_end])
                .map_err(|e| format!("not a {format} file (header is not JSON: {e})"))?;
        let data = &bytes[header_end..];
        let metadata: BTreeMap<String, String> = header
            .get("__metadata__")
            .cloned()
            .map(serde_json::from_value)
            .transpose()
            .map_err(|e| format!("__metadata__: {e}"))?
            .unwrap_or_default();
        if metadata.get("format").map(String::as_str) != Some(format) {
            return Err(format!(
                "not a {format} file (__metadata__.format is {:?})",
                metadata.get("format")
            ));
        }
        if metadata.get("version").map(String::as_str) != Some(version) {
            return Err(format!(
                "{format} version {:?} is not supported (expected {version:?})",
                metadata.get("version")
            ));
        }
        let mut entries = BTreeMap::new();
        let mut needed = 0;
        for (name, entry) in header.iter().filter(|(k, _)| *k != "__metadata__") {
            let entry: TensorEntry =
                serde_json::from_value(entry.clone()).map_err(|e| format!("tensor {name}: {e}"))?;
            needed = needed.max(entry.data_offsets[1]);
            entries.insert(name.clone(), entry);
        }
        if needed > data.len() {
            return Err(format!(
                "truncated: tensors need {needed} bytes of data, the file holds {}",
                data.len()
            ));
        }
        let stored = metadata
            .get("checksum")
            .ok_or("__metadata__.checksum is missing")?;
        let actual = format!("{:016x}", checksum(data));
        if *stored != actual {
            return Err(format!(
                "corrupt: data checksum {actual} does not match the header's {stored}"
            ));
        }
        let mut tensors = BTreeMap::new();
        for (name, entry) in entries {
            if entry.dtype != "F32" {
                return Err(format!(
                    "tensor {name}: dtype {} (expected F32)",
                    entry.dtype
                ));
            }
            let [start, end] = entry.data_offsets;
            if end < start || end - start != 4 * entry.shape.iter().product::<usize>() {
                return Err(format!(
                    "tensor {name}: data offsets {start}..{end} do not fit its shape"
                ));
            }
            let values = data[start..end]
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
                .collect();
            tensors.insert(name, (entry.shape, values));
        }
        let mut metadata = metadata;
        metadata.remove("checksum");
        Ok(TensorFile { metadata, tensors })
    }

    /// Write atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::write_bytes_atomic(path, &self.to_bytes())
    }

    /// Read a file of `format`/`version`; the error names the file.
    pub fn load(path: impl AsRef<Path>, format: &str, version: &str) -> Result<Self> {
        let path = path.as_ref();
        let bytes = crate::io::read(path)?;
        Self::from_bytes(&bytes, format, version).map_err(|message| Error::Weights {
            path: path.to_path_buf(),
            message,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_truncation_and_corruption() {
        let mut f = TensorFile::new("test-format", "1");
        f.metadata.insert("note".into(), "hello".into());
        f.insert("a", vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        f.insert("b", vec![1], vec![-7.5]);
        let bytes = f.to_bytes();
        let back = TensorFile::from_bytes(&bytes, "test-format", "1").unwrap();
        assert_eq!(back, f);
        assert_eq!(back.tensor("a", &[2, 3]).unwrap()[5], 6.0);
        assert!(back.tensor("a", &[3, 2]).is_err());
        assert!(
            TensorFile::from_bytes(&bytes[..bytes.len() - 1], "test-format", "1")
                .unwrap_err()
                .contains("truncated")
        );
        assert!(
            TensorFile::from_bytes(&bytes, "other", "1")
                .unwrap_err()
                .contains("not a other file")
        );
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert!(
            TensorFile::from_bytes(&flipped, "test-format", "1")
                .unwrap_err()
                .contains("corrupt")
        );
    }
}
