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

/// Integrate one ray's samples (sorted by depth).
pub fn integrate(
    t: &[f32],
    delta: &[f32],
    sigma: &[f32],
    rgb: &[[f32; 3]],
    background: [f32; 3],
) -> RayColor {
    let mut transmittance = 1.0f32;
    let mut color = [0.0f32; 3];
    let mut depth = 0.0f32;
    for j in 0..t.len() {
        let alpha = 1.0 - (-sigma[j] * delta[j]).exp();
        let w = transmittance * alpha;
        for (acc, c) in color.iter_mut().zip(rgb[j]) {
            *acc += w * c;
        }
        depth += w * t[j];
        transmittance *= 1.0 - alpha;
    }
    let opacity = 1.0 - transmittance;
    RayColor {
        rgb: std::array::from_fn(|k| color[k] + transmittance * background[k]),
        depth: if opacity > 0.0 { depth / opacity } else { 0.0 },
        opacity,
    }
}
