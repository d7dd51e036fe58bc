//! Decoder sizes and parameters as plain arrays: the one copy that the weights file, the burn
//! module and the CPU kernel are all made from.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rng::Rng;

/// Network sizes; saved with the weights so that a file always says what it holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldConfig {
    /// Length of each object's latent code.
    pub latent_dim: usize,
    /// Frequencies of the position encoding (raw input included besides them).
    pub position_frequencies: usize,
    /// Frequencies of the direction encoding (raw input included besides them).
    pub direction_frequencies: usize,
    /// Width of the shared backbone (two layers).
    pub hidden: usize,
    /// Width of the colour head's hidden layer.
    pub color_hidden: usize,
    /// Width of the grasp head's two hidden layers.
    pub grasp_hidden: usize,
}

impl Default for FieldConfig {
    /// The sizes of the project's design (docs/ARCHITECTURE.md): Ψ has 40,132 parameters.
    fn default() -> Self {
        FieldConfig {
            latent_dim: 64,
            position_frequencies: 6,
            direction_frequencies: 4,
            hidden: 128,
            color_hidden: 64,
            grasp_hidden: 128,
        }
    }
}

/// The CPU kernel computes eight outputs at a time.
const WIDTH_MULTIPLE: usize = 8;

/// Longest latent code accepted (the shipped model's is 64). The config in a weights file is
/// not covered by its checksum, and decoders are allocated from it.
pub const MAX_LATENT_DIM: usize = 4096;

/// Widest hidden layer accepted (`hidden`, `color_hidden`, `grasp_hidden`; the shipped model's
/// are at most 128): a 4096-wide layer is 64 MiB of weights.
pub const MAX_LAYER_WIDTH: usize = 4096;

/// Most encoding frequencies (position and direction; the shipped model uses 6 and 4).
pub const MAX_FREQUENCIES: usize = 16;

impl FieldConfig {
    /// Encoded position size: raw xyz plus a sine and a cosine per axis and frequency.
    pub fn position_features(&self) -> usize {
        3 + 6 * self.position_frequencies
    }

    /// Encoded direction size.
    pub fn direction_features(&self) -> usize {
        3 + 6 * self.direction_frequencies
    }

    /// Refuse sizes the decoders cannot be built with, and sizes past the caps, before
    /// anything is allocated from them.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_LATENT_DIM).contains(&self.latent_dim) {
            return Err(Error::invalid(
                "latent_dim",
                format!("must be 1 to {MAX_LATENT_DIM}, got {}", self.latent_dim),
            ));
        }
        for (name, v) in [
            ("hidden", self.hidden),
            ("color_hidden", self.color_hidden),
            ("grasp_hidden", self.grasp_hidden),
        ] {
            if v == 0 || v % WIDTH_MULTIPLE != 0 || v > MAX_LAYER_WIDTH {
                return Err(Error::invalid(
                    name,
                    format!(
                        "must be a positive multiple of {WIDTH_MULTIPLE} up to \
                         {MAX_LAYER_WIDTH}, got {v}"
                    ),
                ));
            }
        }
        for (name, v) in [
            ("position_frequencies", self.position_frequencies),
            ("direction_frequencies", self.direction_frequencies),
        ] {
            if v > MAX_FREQUENCIES {
                return Err(Error::invalid(
                    name,
                    format!("at most {MAX_FREQUENCIES} supported, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// A fully connected layer: `y = x · weight + bias`, weight stored inputs × outputs, row-major
/// (the layout burn's `Linear` uses).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseParams {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `inputs × outputs` weights, row-major.
    pub weight: Vec<f32>,
    /// `outputs` biases.
    pub bias: Vec<f32>,
}

impl DenseParams {
    /// PyTorch's default initialisation: weight and bias uniform in ±1/√inputs.
    pub fn init(inputs: usize, outputs: usize, rng: &mut Rng) -> Self {
        let bound = 1.0 / (inputs as f32).sqrt();
        DenseParams {
            inputs,
            outputs,
            weight: (0..inputs * outputs)
                .map(|_| rng.uniform(-bound, bound))
                .collect(),
            bias: (0..outputs).map(|_| rng.uniform(-bound, bound)).collect(),
        }
    }

    /// Weights and biases together.
    pub fn num_params(&self) -> usize {
        self.weight.len() + self.bias.len()
    }

    /// Rows `rows` of the weight matrix (a slice of the inputs), still row-major.
    pub fn weight_rows(&self, rows: std::ops::Range<usize>) -> &[f32] {
        &self.weight[rows.start * self.outputs..rows.end * self.outputs]
    }
}

/// All decoder parameters. Layer names match the weights file.
#[derive(Clone, Debug, PartialEq)]
pub struct DecoderParams {
    /// The configuration the layers' shapes follow.
    pub config: FieldConfig,
    /// Shared backbone: [PE(p) ‖ z] → hidden → hidden, ReLU after each.
    pub backbone: [DenseParams; 2],
    /// Density head: hidden → 1, softplus.
    pub density: DenseParams,
    /// Colour head: [h ‖ PE(ω)] → color_hidden (ReLU) → 3 (sigmoid).
    pub color: [DenseParams; 2],
    /// Grasp head Φ: hidden → grasp_hidden → grasp_hidden (ReLU) → 7 (score, a, b̂).
    pub grasp: [DenseParams; 3],
}

impl DecoderParams {
    /// Freshly initialised decoders (PyTorch default init), deterministic for a seed.
    pub fn init(config: FieldConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = Rng::new(seed);
        let c = &config;
        let backbone_in = c.position_features() + c.latent_dim;
        Ok(DecoderParams {
            config,
            backbone: [
                DenseParams::init(backbone_in, c.hidden, &mut rng),
                DenseParams::init(c.hidden, c.hidden, &mut rng),
            ],
            density: DenseParams::init(c.hidden, 1, &mut rng),
            color: [
                DenseParams::init(c.hidden + c.direction_features(), c.color_hidden, &mut rng),
                DenseParams::init(c.color_hidden, 3, &mut rng),
            ],
            grasp: [
                DenseParams::init(c.hidden, c.grasp_hidden, &mut rng),
                DenseParams::init(c.grasp_hidden, c.grasp_hidden, &mut rng),
                DenseParams::init(c.grasp_hidden, 7, &mut rng),
            ],
        })
    }

    /// Layers by their file names, in file order.
    pub fn layers(&self) -> [(&'static str, &DenseParams); 8] {
        [
            ("backbone.0", &self.backbone[0]),
            ("backbone.1", &self.backbone[1]),
            ("density", &self.density),
            ("color.0", &self.color[0]),
            ("color.1", &self.color[1]),
            ("grasp.0", &self.grasp[0]),
            ("grasp.1", &self.grasp[1]),
            ("grasp.2", &self.grasp[2]),
        ]
    }

    /// Mutable access to the layers, in the order of [`DecoderParams::layers`].
    pub fn layers_mut(&mut self) -> [&mut DenseParams; 8] {
        let DecoderParams {
            backbone: [b0, b1],
            density,
            color: [c0, c1],
            grasp: [g0, g1, g2],
            ..
        } = self;
        [b0, b1, density, c0, c1, g0, g1, g2]
    }

    /// Every parameter in layer order (each layer's weight, then its bias).
    pub fn flatten(&self) -> Vec<f32> {
        self.layers()
            .iter()
            .flat_map(|(_, l)| l.weight.iter().chain(&l.bias).copied())
            .collect()
    }

    /// Overwrite every parameter from a [`DecoderParams::flatten`]ed vector.
    pub fn unflatten(&mut self, values: &[f32]) {
        let mut offset = 0;
        for layer in self.layers_mut() {
            let (w, b) = (layer.weight.len(), layer.bias.len());
            layer.weight.copy_from_slice(&values[offset..offset + w]);
            layer
                .bias
                .copy_from_slice(&values[offset + w..offset + w + b]);
            offset += w + b;
        }
        assert_eq!(offset, values.len(), "parameter count");
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.layers().iter().map(|(_, l)| l.num_params()).sum()
    }

    /// Parameters of the radiance decoder Ψ (backbone, density and colour heads).
    pub fn radiance_params(&self) -> usize {
        self.layers()[..5].iter().map(|(_, l)| l.num_params()).sum()
    }

    /// Parameters of Φ's own layers (the shared backbone is counted in Ψ).
    pub fn grasp_head_params(&self) -> usize {
        self.layers()[5..].iter().map(|(_, l)| l.num_params()).sum()
    }

    /// The expected (inputs, outputs) of each layer for this config, in layer order.
    pub fn expected_shapes(config: &FieldConfig) -> [(usize, usize); 8] {
        let c = config;
        [
            (c.position_features() + c.latent_dim, c.hidden),
            (c.hidden, c.hidden),
            (c.hidden, 1),
            (c.hidden + c.direction_features(), c.color_hidden),
            (c.color_hidden, 3),
            (c.hidden, c.grasp_hidden),
            (c.grasp_hidden, c.grasp_hidden),
            (c.grasp_hidden, 7),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_sizes_match_the_design() {
        let p = DecoderParams::init(FieldConfig::default(), 0).unwrap();
        assert_eq!(p.config.position_features(), 39);
        assert_eq!(p.config.direction_features(), 27);
        assert_eq!(p.backbone[0].inputs, 103);
        assert_eq!(p.radiance_params(), 40_132);
        for ((_, layer), shape) in p
            .layers()
            .iter()
            .zip(DecoderParams::expected_shapes(&p.config))
        {
            assert_eq!((layer.inputs, layer.outputs), shape);
        }
        assert_eq!(p, DecoderParams::init(FieldConfig::default(), 0).unwrap());
        assert_ne!(p, DecoderParams::init(FieldConfig::default(), 1).unwrap());
    }

    #[test]
    fn rejects_sizes_the_kernel_cannot_tile() {
        let bad = FieldConfig {
            hidden: 100,
            ..FieldConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("hidden"));
        let bad = FieldConfig {
            latent_dim: 0,
            ..FieldConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    /// A weights header claiming a huge width or latent would allocate from it: refused first.
    #[test]
    fn rejects_sizes_past_the_caps() {
        for bad in [
            FieldConfig {
                hidden: 1 << 40,
                ..FieldConfig::default()
            },
            FieldConfig {
                grasp_hidden: MAX_LAYER_WIDTH + WIDTH_MULTIPLE,
                ..FieldConfig::default()
            },
            FieldConfig {
                latent_dim: MAX_LATENT_DIM + 1,
                ..FieldConfig::default()
            },
            FieldConfig {
                direction_frequencies: MAX_FREQUENCIES + 1,
                ..FieldConfig::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
            assert!(DecoderParams::init(bad, 0).is_err());
        }
        let widest = FieldConfig {
            hidden: MAX_LAYER_WIDTH,
            latent_dim: MAX_LATENT_DIM,
            ..FieldConfig::default()
        };
        assert!(widest.validate().is_ok());
    }
}
