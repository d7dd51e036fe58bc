//! A trained model on disk: a folder with `decoders.safetensors` (the weights file),
//! `latents.safetensors` (one code per training object, ids in the metadata) and `model.json`
//! (how it was made).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::field::{DecoderParams, FieldConfig, weights};
use crate::tensorfile::TensorFile;

const LATENTS_FORMAT: &str = "nerfgrasp-latents";
const LATENTS_VERSION: &str = "1";

/// One latent code per object, `ids.len() × dim`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct LatentTable {
    /// Object ids, one per row.
    pub ids: Vec<String>,
    /// Latent dimension D.
    pub dim: usize,
    /// The codes, `ids.len() × dim`, row-major.
    pub codes: Vec<f32>,
}

impl LatentTable {
    /// The code of object `id`, if the table has one.
    pub fn get(&self, id: &str) -> Option<&[f32]> {
        let i = self.ids.iter().position(|x| x == id)?;
        Some(&self.codes[i * self.dim..(i + 1) * self.dim])
    }

    /// The mean code: the no-fit baseline and the starting point of latent fits.
    pub fn mean(&self) -> Vec<f32> {
        let n = self.ids.len().max(1) as f32;
        (0..self.dim)
            .map(|k| self.codes.iter().skip(k).step_by(self.dim).sum::<f32>() / n)
            .collect()
    }

    /// The table as a tensor file (ids in its metadata).
    pub fn to_tensor_file(&self) -> TensorFile {
        let mut file = TensorFile::new(LATENTS_FORMAT, LATENTS_VERSION);
        file.metadata.insert(
            "ids".into(),
            serde_json::to_string(&self.ids).expect("ids serialise"),
        );
        file.insert(
            "latents",
            vec![self.ids.len(), self.dim],
            self.codes.clone(),
        );
        file
    }

    /// A table from a tensor file written by [`LatentTable::to_tensor_file`], of dimension `dim`.
    pub fn from_tensor_file(file: &TensorFile, dim: usize) -> std::result::Result<Self, String> {
        let ids: Vec<String> = serde_json::from_str(file.meta("ids")?)
            .map_err(|e| format!("__metadata__.ids: {e}"))?;
        let codes = file.tensor("latents", &[ids.len(), dim])?.to_vec();
        Ok(LatentTable { ids, dim, codes })
    }
}

/// How a model was made, for people and for resuming.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRecord {
    /// The dataset folder it was trained on (`none` for an untrained model).
    pub dataset: String,
    /// Pre-training steps.
    pub steps: usize,
    /// The run's seed.
    pub seed: u64,
    /// The command line that made it.
    pub command: String,
    /// The last step's loss.
    pub final_loss: f64,
    /// The last step's PSNR over its training rays, dB.
    pub final_psnr: f64,
    /// Wall seconds of training.
    pub training_seconds: f64,
}

impl ModelRecord {
    /// The record of a model saved straight after initialisation, by `command`.
    pub fn untrained(seed: u64, command: &str) -> Self {
        ModelRecord {
            dataset: "none".into(),
            steps: 0,
            seed,
            command: command.into(),
            final_loss: 0.0,
            final_psnr: 0.0,
            training_seconds: 0.0,
        }
    }
}

/// Decoders plus the latent table of their training objects.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// The decoders Ψ and Φ.
    pub params: DecoderParams,
    /// The latents of the training objects.
    pub latents: LatentTable,
}

/// Where the model the project ships lives, relative to the repository root.
pub const SHIPPED_MODEL: &str = "assets/models/shoes";

/// A model folder's files: the decoders, the latent table, the record of how it was made and
/// (optional) the grasp filter's calibrated thresholds.
pub const DECODERS_FILE: &str = "decoders.safetensors";
/// See [`DECODERS_FILE`].
pub const LATENTS_FILE: &str = "latents.safetensors";
/// See [`DECODERS_FILE`].
pub const RECORD_FILE: &str = "model.json";
/// See [`DECODERS_FILE`].
pub const FILTER_FILE: &str = "filter.json";

/// The shipped model's files, compiled in: the default works from any folder, and from the
/// crate as published (nothing read relative to the source tree).
pub mod shipped {
    /// The shipped `decoders.safetensors`.
    pub const DECODERS: &[u8] = include_bytes!("../../assets/models/shoes/decoders.safetensors");
    /// The shipped `latents.safetensors`.
    pub const LATENTS: &[u8] = include_bytes!("../../assets/models/shoes/latents.safetensors");
    /// The shipped `model.json`.
    pub const RECORD: &[u8] = include_bytes!("../../assets/models/shoes/model.json");
    /// The shipped `filter.json`.
    pub const FILTER: &[u8] = include_bytes!("../../assets/models/shoes/filter.json");

    /// Every file above by its name in the model folder.
    pub const FILES: [(&str, &[u8]); 4] = [
        (super::RECORD_FILE, RECORD),
        (super::DECODERS_FILE, DECODERS),
        (super::LATENTS_FILE, LATENTS),
        (super::FILTER_FILE, FILTER),
    ];
}

/// Whether `dir` names the shipped model and no folder of that name is here (a binary run
/// away from the source tree, or the crate as published): then its compiled-in copy is used.
pub fn is_embedded(dir: &Path) -> bool {
    dir == Path::new(SHIPPED_MODEL) && !dir.is_dir()
}

/// FNV-1a over the bits of some f32 arrays, as 16 hex digits.
fn fingerprint<'a>(arrays: impl IntoIterator<Item = &'a [f32]>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for array in arrays {
        for x in array {
            for b in x.to_bits().to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    format!("{h:016x}")
}

impl Model {
    /// The field configuration of the decoders.
    pub fn config(&self) -> &FieldConfig {
        &self.params.config
    }

    /// Names these exact weights and latents: cached results made with another model are
    /// not reused.
    pub fn fingerprint(&self) -> String {
        let layers = self.params.layers();
        fingerprint(
            layers
                .iter()
                .flat_map(|(_, l)| [l.weight.as_slice(), l.bias.as_slice()])
                .chain([self.latents.codes.as_slice()]),
        )
    }

    /// The same for what a latent fit reads (the radiance decoder Ψ and the latent table it
    /// starts from): models that differ only in the grasp head fit the same latents.
    pub fn radiance_fingerprint(&self) -> String {
        let layers = self.params.layers();
        fingerprint(
            layers[..5]
                .iter()
                .flat_map(|(_, l)| [l.weight.as_slice(), l.bias.as_slice()])
                .chain([self.latents.codes.as_slice()]),
        )
    }

    /// Freshly initialised decoders with one zero latent (a starting point, or for timing).
    pub fn fresh(config: FieldConfig, seed: u64) -> Result<Self> {
        let params = DecoderParams::init(config, seed)?;
        let dim = params.config.latent_dim;
        Ok(Model {
            params,
            latents: LatentTable {
                ids: vec!["zero".into()],
                dim,
                codes: vec![0.0; dim],
            },
        })
    }

    /// Load a model folder; with `expected`, refuse one made for another decoder config.
    /// The shipped model's relative path loads its compiled-in copy where no such folder is.
    pub fn load(dir: impl AsRef<Path>, expected: Option<&FieldConfig>) -> Result<Self> {
        let dir = dir.as_ref();
        if is_embedded(dir) {
            return Self::shipped(expected);
        }
        if !dir.is_dir() {
            return Err(Error::io(
                dir,
                std::io::Error::new(std::io::ErrorKind::NotFound, "model folder not found"),
            ));
        }
        let decoders = dir.join(DECODERS_FILE);
        let latents = dir.join(LATENTS_FILE);
        Self::from_bytes(
            (&decoders, &crate::io::read(&decoders)?),
            (&latents, &crate::io::read(&latents)?),
            expected,
        )
    }

    /// A model from its two files' bytes, each beside the path that names it in errors: what
    /// a reader other than the file system (a Bevy asset loader, the embedded model) hands over.
    pub fn from_bytes(
        (decoders_path, decoders): (&Path, &[u8]),
        (latents_path, latents): (&Path, &[u8]),
        expected: Option<&FieldConfig>,
    ) -> Result<Self> {
        let params = weights::from_bytes(decoders, expected).map_err(|message| Error::Weights {
            path: decoders_path.to_path_buf(),
            message,
        })?;
        let weights_error = |message| Error::Weights {
            path: latents_path.to_path_buf(),
            message,
        };
        let file = TensorFile::from_bytes(latents, LATENTS_FORMAT, LATENTS_VERSION)
            .map_err(weights_error)?;
        let latents = LatentTable::from_tensor_file(&file, params.config.latent_dim)
            .map_err(weights_error)?;
        Ok(Model { params, latents })
    }

    /// The model the project ships, from the copy compiled into the library.
    pub fn shipped(expected: Option<&FieldConfig>) -> Result<Self> {
        let dir = Path::new(SHIPPED_MODEL);
        Self::from_bytes(
            (&dir.join(DECODERS_FILE), shipped::DECODERS),
            (&dir.join(LATENTS_FILE), shipped::LATENTS),
            expected,
        )
    }

    /// Write the model files (atomically each) and its record.
    pub fn save(&self, dir: impl AsRef<Path>, record: &ModelRecord) -> Result<()> {
        let dir = dir.as_ref();
        weights::save(dir.join(DECODERS_FILE), &self.params)?;
        self.latents.to_tensor_file().save(dir.join(LATENTS_FILE))?;
        crate::io::save_json(dir.join(RECORD_FILE), record)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The compiled-in model is the shipped folder, byte for byte, and loads without it.
    #[test]
    fn the_embedded_model_is_the_shipped_folder() {
        let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join(SHIPPED_MODEL);
        for (name, bytes) in shipped::FILES {
            assert_eq!(std::fs::read(folder.join(name)).unwrap(), bytes, "{name}");
        }
        assert_eq!(
            Model::shipped(None).unwrap(),
            Model::load(&folder, None).unwrap()
        );
        let mut other = Model::shipped(None).unwrap().params.config;
        other.latent_dim += 1;
        let err = Model::shipped(Some(&other)).unwrap_err().to_string();
        assert!(err.contains("decoders.safetensors") && err.contains("another decoder config"));
    }
}
