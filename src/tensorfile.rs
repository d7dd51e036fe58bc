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
    /// String metadata (`__metadata__`): `format`, `version` and any other keys.
    pub metadata: BTreeMap<String, String>,
    /// Tensors by name: shape and row-major values.
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

/// Largest JSON header accepted: 16 MiB. A decoder file's header is under 2 KiB; Python's
/// safetensors allows 100 MB. The whole file is read through [`crate::io::read`], whose
/// [`MAX_FILE_BYTES`](crate::io::MAX_FILE_BYTES) caps it.
pub const MAX_HEADER_BYTES: u64 = 16 * 1024 * 1024;

/// One header entry on its own: an F32 tensor whose byte range holds exactly its shape.
fn check_entry(name: &str, entry: &TensorEntry) -> std::result::Result<(), String> {
    if entry.dtype != "F32" {
        return Err(format!(
            "tensor {name}: dtype {} (expected F32)",
            entry.dtype
        ));
    }
    let bytes = entry
        .shape
        .iter()
        .try_fold(4usize, |n, &d| n.checked_mul(d))
        .ok_or_else(|| {
            format!(
                "tensor {name}: shape {:?} has more elements than memory can hold",
                entry.shape
            )
        })?;
    let [start, end] = entry.data_offsets;
    if end < start || end - start != bytes {
        return Err(format!(
            "tensor {name}: data offsets {start}..{end} do not fit its shape {:?} ({bytes} bytes)",
            entry.shape
        ));
    }
    Ok(())
}

/// The tensors' byte ranges, in order of their starts, must tile the data exactly.
fn check_layout(
    entries: &BTreeMap<String, TensorEntry>,
    data_len: usize,
) -> std::result::Result<(), String> {
    let mut ranges: Vec<(usize, usize, &str)> = entries
        .iter()
        .map(|(name, e)| (e.data_offsets[0], e.data_offsets[1], name.as_str()))
        .collect();
    ranges.sort_unstable();
    let mut next = 0;
    for (start, end, name) in ranges {
        if start != next {
            return Err(format!(
                "tensor {name}: data starts at byte {start}, expected {next} (tensors' data must \
                 be contiguous, without gaps or overlaps)"
            ));
        }
        next = end;
    }
    if next > data_len {
        return Err(format!(
            "truncated: tensors need {next} bytes of data, the file holds {data_len}"
        ));
    }
    if next < data_len {
        return Err(format!(
            "{} bytes after the last tensor's data (tensors' data must fill the file)",
            data_len - next
        ));
    }
    Ok(())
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

    /// Add or replace tensor `name` of `shape`, its values row-major.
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

    /// Metadata value `key`, or a message naming the missing key.
    pub fn meta(&self, key: &str) -> std::result::Result<&str, String> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| format!("__metadata__.{key} is missing"))
    }

    /// The file's bytes in the safetensors layout, with the data's checksum in the metadata.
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

    /// Parse bytes of a file that must be of `format` and `version`. The header is checked
    /// before any tensor is allocated: its length against [`MAX_HEADER_BYTES`], each shape's
    /// element count against its byte range, and the ranges for covering the data exactly, in
    /// order, without gaps or overlaps.
    pub fn from_bytes(
        bytes: &[u8],
        format: &str,
        version: &str,
    ) -> std::result::Result<Self, String> {
        let Some(&length) = bytes.first_chunk::<8>() else {
            return Err(format!(
                "truncated: {} bytes, too short for a header",
                bytes.len()
            ));
        };
        let header_len = u64::from_le_bytes(length);
        if header_len > MAX_HEADER_BYTES {
            return Err(format!(
                "not a {format} file: header claims {header_len} bytes, more than the \
                 {MAX_HEADER_BYTES} a tensor file's header may have"
            ));
        }
        // At most MAX_HEADER_BYTES + 8: no overflow.
        let header_end = 8 + header_len as usize;
        if header_end > bytes.len() {
            return Err(format!(
                "truncated or not a {format} file: header claims {header_len} bytes, file has {}",
                bytes.len()
            ));
        }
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
        for (name, entry) in header.iter().filter(|(k, _)| *k != "__metadata__") {
            let entry: TensorEntry =
                serde_json::from_value(entry.clone()).map_err(|e| format!("tensor {name}: {e}"))?;
            check_entry(name, &entry)?;
            entries.insert(name.clone(), entry);
        }
        check_layout(&entries, data.len())?;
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
            // In bounds: check_layout saw every range inside the data.
            let [start, end] = entry.data_offsets;
            let values = data[start..end]
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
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

    /// A file of the tensors described by `entries` (JSON members after `__metadata__`) and
    /// `data`, with a correct checksum.
    fn raw(entries: &str, data: &[u8]) -> Vec<u8> {
        let header = format!(
            r#"{{"__metadata__": {{"format": "t", "version": "1", "checksum": "{:016x}"}}{entries}}}"#,
            checksum(data)
        );
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend(header.as_bytes());
        bytes.extend(data);
        bytes
    }

    /// Headers are checked before anything is allocated from them: a huge header length, an
    /// element count that overflows, ranges that leave gaps, overlap, run past the data or
    /// leave bytes after it.
    #[test]
    fn headers_claiming_too_much_or_a_bad_layout_are_refused() {
        let parse = |entries: &str, data: &[u8]| {
            TensorFile::from_bytes(&raw(entries, data), "t", "1").map(|f| f.tensors.len())
        };
        let entry = |name: &str, shape: &str, start: u64, end: u64| {
            format!(
                r#", "{name}": {{"dtype": "F32", "shape": {shape}, "data_offsets": [{start}, {end}]}}"#
            )
        };
        let data = [0u8; 16];
        let two = format!("{}{}", entry("a", "[2]", 0, 8), entry("b", "[2]", 8, 16));
        assert_eq!(parse(&two, &data), Ok(2));
        // Out of name order on disk is fine, as long as the ranges tile the data.
        let swapped = format!("{}{}", entry("a", "[2]", 8, 16), entry("b", "[1, 2]", 0, 8));
        assert_eq!(parse(&swapped, &data), Ok(2));
        let gap = format!("{}{}", entry("a", "[2]", 0, 8), entry("b", "[1]", 12, 16));
        assert!(parse(&gap, &data).unwrap_err().contains("contiguous"));
        let overlap = format!("{}{}", entry("a", "[2]", 0, 8), entry("b", "[2]", 4, 12));
        assert!(parse(&overlap, &data).unwrap_err().contains("contiguous"));
        let short = entry("a", "[2]", 0, 8);
        let e = parse(&short, &data).unwrap_err();
        assert!(
            e.contains("8 bytes after") && e.contains("fill the file"),
            "{e}"
        );
        let past = entry("a", "[6]", 0, 24);
        assert!(parse(&past, &data).unwrap_err().contains("truncated"));
        let huge = entry("a", "[4611686018427387904, 4]", 0, 16);
        let e = parse(&huge, &data).unwrap_err();
        assert!(e.contains("tensor a") && e.contains("more elements"), "{e}");
        let misfit = entry("a", "[2]", 0, u64::MAX);
        assert!(
            parse(&misfit, &data)
                .unwrap_err()
                .contains("do not fit its shape")
        );
        let mut bytes = (MAX_HEADER_BYTES + 1).to_le_bytes().to_vec();
        bytes.extend(b"{}");
        let e = TensorFile::from_bytes(&bytes, "t", "1").unwrap_err();
        assert!(e.contains("more than the 16777216"), "{e}");
    }
}
