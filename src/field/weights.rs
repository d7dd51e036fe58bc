//! The weights file: both decoders and their config in one file, in the safetensors layout
//! (an 8-byte little-endian header length, a JSON header, then raw little-endian f32 data), so
//! Python's `safetensors` can open it too. The header's `__metadata__` holds the format name,
//! the [`FieldConfig`] as JSON and a checksum of the data; loading checks all of them.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::params::{DecoderParams, DenseParams, FieldConfig};
use crate::error::{Error, Result};

const FORMAT: &str = "nerfgrasp-decoders";
const VERSION: &str = "1";

#[derive(Serialize, Deserialize)]
struct TensorEntry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// FNV-1a over the data section: catches corruption that keeps the length.
fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Serialise decoders to bytes.
pub fn to_bytes(params: &DecoderParams) -> Vec<u8> {
    let mut data = Vec::new();
    let mut tensors = BTreeMap::new();
    for (name, layer) in params.layers() {
        for (suffix, values, shape) in [
            ("weight", &layer.weight, vec![layer.inputs, layer.outputs]),
            ("bias", &layer.bias, vec![layer.outputs]),
        ] {
            let start = data.len();
            data.extend(values.iter().flat_map(|v| v.to_le_bytes()));
            tensors.insert(
                format!("{name}.{suffix}"),
                serde_json::to_value(TensorEntry {
                    dtype: "F32".into(),
                    shape,
                    data_offsets: [start, data.len()],
                })
                .expect("tensor entry serialises"),
            );
        }
    }
    let metadata = BTreeMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("version".to_string(), VERSION.to_string()),
        (
            "config".to_string(),
            serde_json::to_string(&params.config).expect("config serialises"),
        ),
        ("checksum".to_string(), format!("{:016x}", checksum(&data))),
    ]);
    tensors.insert(
        "__metadata__".into(),
        serde_json::to_value(metadata).expect("metadata serialises"),
    );
    let mut header = serde_json::to_vec(&tensors).expect("header serialises");
    // safetensors pads the header with spaces to a multiple of 8 bytes.
    header.resize(header.len().div_ceil(8) * 8, b' ');
    let mut bytes = Vec::with_capacity(8 + header.len() + data.len());
    bytes.extend((header.len() as u64).to_le_bytes());
    bytes.extend(header);
    bytes.extend(data);
    bytes
}

/// Write decoders to `path`, atomically.
pub fn save(path: impl AsRef<Path>, params: &DecoderParams) -> Result<()> {
    crate::io::write_bytes_atomic(path, &to_bytes(params))
}

/// Read decoders from `path`. With `expected`, a file made for another config is refused.
pub fn load(path: impl AsRef<Path>, expected: Option<&FieldConfig>) -> Result<DecoderParams> {
    let path = path.as_ref();
    let bytes = crate::io::read(path)?;
    from_bytes(&bytes, expected).map_err(|message| Error::Weights {
        path: path.to_path_buf(),
        message,
    })
}

/// Parse decoders from bytes; the error says what is wrong with them.
pub fn from_bytes(
    bytes: &[u8],
    expected: Option<&FieldConfig>,
) -> std::result::Result<DecoderParams, String> {
    let header_len = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        .ok_or_else(|| format!("truncated: {} bytes, too short for a header", bytes.len()))?;
    let header_end = 8usize
        .checked_add(header_len)
        .filter(|&end| end <= bytes.len())
        .ok_or_else(|| {
            format!(
                "truncated or not a weights file: header claims {header_len} bytes, file has {}",
                bytes.len()
            )
        })?;
    let header: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&bytes[8..header_end])
        .map_err(|e| format!("not a nerfgrasp weights file (header is not JSON: {e})"))?;
    let data = &bytes[header_end..];

    let metadata: BTreeMap<String, String> = header
        .get("__metadata__")
        .cloned()
        .map(serde_json::from_value)
        .transpose()
        .map_err(|e| format!("__metadata__: {e}"))?
        .unwrap_or_default();
    if metadata.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(format!(
            "not a nerfgrasp weights file (__metadata__.format is {:?}, expected {FORMAT:?})",
            metadata.get("format")
        ));
    }
    if metadata.get("version").map(String::as_str) != Some(VERSION) {
        return Err(format!(
            "weights format version {:?} is not supported (expected {VERSION:?})",
            metadata.get("version")
        ));
    }
    let config: FieldConfig = serde_json::from_str(
        metadata
            .get("config")
            .ok_or("__metadata__.config is missing")?,
    )
    .map_err(|e| format!("__metadata__.config: {e}"))?;
    config
        .validate()
        .map_err(|e| format!("__metadata__.config: {e}"))?;
    if let Some(expected) = expected
        && *expected != config
    {
        return Err(format!(
            "weights were made for another decoder config: file has {}, expected {}",
            serde_json::to_string(&config).unwrap_or_default(),
            serde_json::to_string(expected).unwrap_or_default()
        ));
    }

    // Truncation first: every tensor must lie inside the data that is actually there.
    let mut needed = 0;
    for (name, entry) in header.iter().filter(|(k, _)| *k != "__metadata__") {
        let entry: TensorEntry =
            serde_json::from_value(entry.clone()).map_err(|e| format!("tensor {name}: {e}"))?;
        needed = needed.max(entry.data_offsets[1]);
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

    let read_tensor = |name: &str, shape: &[usize]| -> std::result::Result<Vec<f32>, String> {
        let entry = header
            .get(name)
            .ok_or_else(|| format!("tensor {name} is missing"))?;
        let entry: TensorEntry =
            serde_json::from_value(entry.clone()).map_err(|e| format!("tensor {name}: {e}"))?;
        if entry.dtype != "F32" {
            return Err(format!(
                "tensor {name}: dtype {} (expected F32)",
                entry.dtype
            ));
        }
        if entry.shape != shape {
            return Err(format!(
                "tensor {name}: shape {:?} does not match the config's {shape:?}",
                entry.shape
            ));
        }
        let [start, end] = entry.data_offsets;
        if end < start || end - start != 4 * shape.iter().product::<usize>() {
            return Err(format!(
                "tensor {name}: data offsets {start}..{end} do not fit its shape"
            ));
        }
        Ok(data[start..end]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
            .collect())
    };

    let mut params = DecoderParams::init(config, 0).map_err(|e| e.to_string())?;
    let names = params.layers().map(|(name, _)| name);
    for ((name, layer), (inputs, outputs)) in names
        .into_iter()
        .zip(params.layers_mut())
        .zip(DecoderParams::expected_shapes(&config))
    {
        *layer = DenseParams {
            inputs,
            outputs,
            weight: read_tensor(&format!("{name}.weight"), &[inputs, outputs])?,
            bias: read_tensor(&format!("{name}.bias"), &[outputs])?,
        };
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> DecoderParams {
        DecoderParams::init(FieldConfig::default(), 42).unwrap()
    }

    #[test]
    fn round_trip_is_exact() {
        let p = params();
        let back = from_bytes(&to_bytes(&p), Some(&p.config)).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn truncated_corrupt_and_foreign_files_are_refused() {
        let p = params();
        let bytes = to_bytes(&p);
        for cut in [0, 5, 8, 100, bytes.len() / 2, bytes.len() - 1] {
            let err = from_bytes(&bytes[..cut], None).unwrap_err();
            assert!(
                err.contains("truncated") || err.contains("not a nerfgrasp"),
                "cut at {cut}: {err}"
            );
        }
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 0x40;
        assert!(from_bytes(&flipped, None).unwrap_err().contains("corrupt"));
        let other = FieldConfig {
            latent_dim: 32,
            ..FieldConfig::default()
        };
        let err = from_bytes(&bytes, Some(&other)).unwrap_err();
        assert!(err.contains("another decoder config"), "{err}");
        assert!(from_bytes(b"\x10\0\0\0\0\0\0\0{\"a\": 1}        ", None).is_err());
    }

    #[test]
    fn errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-w-{}", std::process::id()));
        let path = dir.join("model.safetensors");
        let missing = load(&path, None).unwrap_err().to_string();
        assert!(missing.contains("model.safetensors"), "{missing}");
        save(&path, &params()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
        let err = load(&path, None).unwrap_err().to_string();
        assert!(
            err.contains("model.safetensors") && err.contains("truncated"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
