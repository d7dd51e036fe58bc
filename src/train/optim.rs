//! RMSprop, the paper's optimiser, with PyTorch's semantics and defaults (α = 0.99, ε = 1e-8,
//! no momentum): `v ← αv + (1 − α)g²`, `θ ← θ − lr · g / (√v + ε)`.

use serde::{Deserialize, Serialize};

/// Optimiser state for one flat parameter vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RmsProp {
    /// Learning rate.
    pub lr: f32,
    /// Smoothing constant α of the squared-gradient average.
    pub alpha: f32,
    /// ε added to the denominator.
    pub eps: f32,
    /// Running average of the squared gradients, one per parameter.
    pub square_avg: Vec<f32>,
}

impl RmsProp {
    /// State for `len` parameters at learning rate `lr`, PyTorch's α and ε.
    pub fn new(len: usize, lr: f32) -> Self {
        RmsProp {
            lr,
            alpha: 0.99,
            eps: 1e-8,
            square_avg: vec![0.0; len],
        }
    }

    /// One update of `params` from `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        assert_eq!(params.len(), self.square_avg.len());
        assert_eq!(grads.len(), params.len());
        let (a, lr, eps) = (self.alpha, self.lr, self.eps);
        for ((p, &g), v) in params.iter_mut().zip(grads).zip(&mut self.square_avg) {
            *v = a * *v + (1.0 - a) * g * g;
            *p -= lr * g / (v.sqrt() + eps);
        }
    }

    /// Update only the rows (of width `row`) listed in `rows`: the latents of the objects in
    /// a batch, whose state must not decay while their objects are absent.
    pub fn step_rows(&mut self, params: &mut [f32], grads: &[f32], row: usize, rows: &[usize]) {
        let (a, lr, eps) = (self.alpha, self.lr, self.eps);
        for &r in rows {
            let span = r * row..(r + 1) * row;
            for ((p, &g), v) in params[span.clone()]
                .iter_mut()
                .zip(&grads[span.clone()])
                .zip(&mut self.square_avg[span])
            {
                *v = a * *v + (1.0 - a) * g * g;
                *p -= lr * g / (v.sqrt() + eps);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_pytorch_on_a_hand_computed_step_and_minimises_a_quadratic() {
        // First step: v = 0.01 g², update = lr · g / (0.1 |g|) = 10 · lr · sign(g).
        let mut opt = RmsProp::new(2, 0.01);
        let mut p = vec![1.0, -2.0];
        opt.step(&mut p, &[0.5, -4.0]);
        assert!(
            (p[0] - (1.0 - 0.1)).abs() < 1e-6 && (p[1] - (-2.0 + 0.1)).abs() < 1e-6,
            "{p:?}"
        );
        let mut opt = RmsProp::new(3, 0.01);
        let target = [0.3, -0.7, 2.0];
        let mut x = vec![0.0; 3];
        for _ in 0..2000 {
            let g: Vec<f32> = x.iter().zip(&target).map(|(a, b)| 2.0 * (a - b)).collect();
            opt.step(&mut x, &g);
        }
        assert!(
            x.iter().zip(&target).all(|(a, b)| (a - b).abs() < 0.02),
            "{x:?}"
        );
    }
}
