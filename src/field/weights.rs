//! The weights file: both decoders and their config in one [`TensorFile`] (the safetensors
//! layout, so Python's `safetensors` can open it too). `__metadata__` holds the format name, the
//! [`FieldConfig`] as JSON and a checksum of the data; loading checks all of them.

use std::path::Path;

use super::params::{DecoderParams, DenseParams, FieldConfig};
use crate::error::{Error, Result};
use crate::tensorfile::TensorFile;

const FORMAT: &str = "nerfgrasp-decoders";
const VERSION: &str = "1";

/// The decoders as a tensor file (also used inside training checkpoints).
pub fn to_tensor_file(params: &DecoderParams) -> TensorFile {
    let mut file = TensorFile::new(FORMAT, VERSION);
    file.metadata.insert(
        "config".into(),
        serde_json::to_string(&params.config).expect("config serialises"),
    );
    for (name, layer) in params.layers() {
        file.insert(
            format!("{name}.weight"),
            vec![layer.inputs, layer.outputs],
            layer.weight.clone(),
        );
        file.insert(
            format!("{name}.bias"),
            vec![layer.outputs],
            layer.bias.clone(),
        );
    }
    file
}

/// Serialise decoders to bytes.
pub fn to_bytes(params: &DecoderParams) -> Vec<u8> {
    to_tensor_file(params).to_bytes()
}

/// Write decoders to `path`, atomically.
pub fn save(path: impl AsRef<Path>, params: &DecoderParams) -> Result<()> {
    to_tensor_file(params).save(path)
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
    from_tensor_file(&TensorFile::from_bytes(bytes, FORMAT, VERSION)?, expected)
}

/// Decoders from a parsed tensor file.
pub fn from_tensor_file(
    file: &TensorFile,
    expected: Option<&FieldConfig>,
) -> std::result::Result<DecoderParams, String> {
    let config: FieldConfig = serde_json::from_str(file.meta("config")?)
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
    let mut params = DecoderParams::init(config, 0).map_err(|e| e.to_string())?;
    let names = params.layers().map(|(name, _)| name);
    for ((name, layer), (inputs, outputs)) in names
        .into_iter()
        .zip(params.layers_mut())
        .zip(DecoderParams::expected_shapes(&config))
    {
        let weight = file.tensor(&format!("{name}.weight"), &[inputs, outputs])?;
        let bias = file.tensor(&format!("{name}.bias"), &[outputs])?;
        // A NaN or infinite parameter makes every render through it NaN.
        if let Some(v) = weight.iter().chain(bias).find(|v| !v.is_finite()) {
            return Err(format!("tensor {name}: parameter {v} is not finite"));
        }
        *layer = DenseParams {
            inputs,
            outputs,
            weight: weight.to_vec(),
            bias: bias.to_vec(),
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

    /// The checksum covers the data, not the config: a config claiming a huge `hidden` or
    /// `latent_dim` is refused by the caps before decoders are allocated from it.
    #[test]
    fn a_config_claiming_huge_sizes_is_refused_before_allocating() {
        let p = params();
        for (field, value) in [("hidden", 1u64 << 40), ("latent_dim", 1 << 40)] {
            let mut file = to_tensor_file(&p);
            let mut config = serde_json::to_value(p.config).unwrap();
            config[field] = value.into();
            file.metadata.insert("config".into(), config.to_string());
            let err = from_bytes(&file.to_bytes(), None).unwrap_err();
            assert!(
                err.contains("__metadata__.config") && err.contains(field),
                "{err}"
            );
        }
    }

    #[test]
    fn non_finite_parameters_are_refused() {
        let mut p = params();
        p.grasp[1].bias[3] = f32::NAN;
        let err = from_bytes(&to_bytes(&p), None).unwrap_err();
        assert!(err.contains("grasp.1") && err.contains("NaN"), "{err}");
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
