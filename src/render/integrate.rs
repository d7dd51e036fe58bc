//! The volume rendering integral along one ray (NeRF's quadrature):
//! `αⱼ = 1 − exp(−σⱼ δⱼ)`, `Tⱼ = Πᵢ<ⱼ (1 − αᵢ)`, `wⱼ = Tⱼ αⱼ`,
//! colour `Σ wⱼ cⱼ + (1 − Σ wⱼ) · background`.

/// What one ray integrates to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RayColor {
    /// Colour composited over the background.
    pub rgb: [f32; 3],
    /// Expected depth given that the ray terminates: Σ wⱼ tⱼ / Σ wⱼ; 0 where opacity is 0.
    pub depth: f32,
    /// Σ wⱼ = 1 − transmittance through the whole ray.
    pub opacity: f32,
}

impl RayColor {
    /// A ray that hits nothing.
    pub fn background(background: [f32; 3]) -> Self {
        RayColor {
            rgb: background,
            depth: 0.0,
            opacity: 0.0,
        }
    }
}

/// The quadrature, one sample at a time in depth order: the dense renderer folds a whole ray,
/// the sparse one stops where the transmittance says the rest cannot show.
#[derive(Clone, Copy, Debug)]
pub struct RayAccumulator {
    transmittance: f32,
    color: [f32; 3],
    depth: f32,
}

impl Default for RayAccumulator {
    fn default() -> Self {
        RayAccumulator {
            transmittance: 1.0,
            color: [0.0; 3],
            depth: 0.0,
        }
    }
}

impl RayAccumulator {
    /// Add the sample at depth `t` standing for a stratum of width `delta`.
    #[inline]
    pub fn add(&mut self, t: f32, delta: f32, sigma: f32, rgb: [f32; 3]) {
        let alpha = 1.0 - (-sigma * delta).exp();
        let w = self.transmittance * alpha;
        for (acc, c) in self.color.iter_mut().zip(rgb) {
            *acc += w * c;
        }
        self.depth += w * t;
        self.transmittance *= 1.0 - alpha;
    }

    /// Light that still passes every sample added so far.
    pub fn transmittance(&self) -> f32 {
        self.transmittance
    }

    /// The ray's colour over `background`, its depth and opacity.
    pub fn finish(&self, background: [f32; 3]) -> RayColor {
        let opacity = 1.0 - self.transmittance;
        RayColor {
            rgb: std::array::from_fn(|k| self.color[k] + self.transmittance * background[k]),
            depth: if opacity > 0.0 {
                self.depth / opacity
            } else {
                0.0
            },
            opacity,
        }
    }
}

/// Integrate one ray's samples (sorted by depth).
pub fn integrate(
    t: &[f32],
    delta: &[f32],
    sigma: &[f32],
    rgb: &[[f32; 3]],
    background: [f32; 3],
) -> RayColor {
    let mut ray = RayAccumulator::default();
    for j in 0..t.len() {
        ray.add(t[j], delta[j], sigma[j], rgb[j]);
    }
    ray.finish(background)
}
