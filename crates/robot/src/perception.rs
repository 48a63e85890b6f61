//! The upstream module: an oracle that reads the cube's true position from the simulator and adds
//! perception error. Gaussian sensor noise is drawn afresh at every perception; the systematic kinds
//! (a per-trial scalar bias on all axes, a per-trial depth drift on z) are drawn once per trial and
//! stay with every perception of that trial, as a miscalibrated camera's would.

use ecnp_core::position::PositionNoiseKind;
use ecnp_core::rng::SeededRng;
use serde::{Deserialize, Serialize};

/// Per-trial perception noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptionNoise {
    /// The kind (None = clean oracle).
    pub kind: Option<PositionNoiseKind>,
    /// σ, m.
    pub sigma: f64,
}

/// The oracle with its trial's noise state.
pub struct Perception {
    noise: PerceptionNoise,
    rng: SeededRng,
    fixed: Option<[f64; 3]>,
}

impl Perception {
    /// A perception module for one trial, drawing from `rng`.
    pub fn new(noise: PerceptionNoise, mut rng: SeededRng) -> Perception {
        let fixed = match noise.kind {
            Some(k @ (PositionNoiseKind::SystematicBias | PositionNoiseKind::DepthDrift)) => {
                Some(k.draw(noise.sigma, &mut rng))
            }
            _ => None,
        };
        Perception { noise, rng, fixed }
    }

    /// Perceive the cube whose true centre is `truth`.
    pub fn perceive(&mut self, truth: [f64; 3]) -> [f64; 3] {
        let e = match (self.noise.kind, self.fixed) {
            (_, Some(f)) => f,
            (Some(k), None) => k.draw(self.noise.sigma, &mut self.rng),
            (None, None) => [0.0; 3],
        };
        [truth[0] + e[0], truth[1] + e[1], truth[2] + e[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::rng::seeded;

    #[test]
    fn systematic_noise_is_fixed_per_trial_gaussian_is_not() {
        let t = [0.5, 0.0, 0.42];
        let mut p = Perception::new(
            PerceptionNoise {
                kind: Some(PositionNoiseKind::DepthDrift),
                sigma: 0.04,
            },
            seeded(1),
        );
        let (a, b) = (p.perceive(t), p.perceive(t));
        assert_eq!(a, b);
        assert_eq!((a[0], a[1]), (0.5, 0.0));
        let mut g = Perception::new(
            PerceptionNoise {
                kind: Some(PositionNoiseKind::Gaussian),
                sigma: 0.04,
            },
            seeded(1),
        );
        assert_ne!(g.perceive(t), g.perceive(t));
        let mut c = Perception::new(
            PerceptionNoise {
                kind: None,
                sigma: 0.0,
            },
            seeded(1),
        );
        assert_eq!(c.perceive(t), t);
    }
}
