//! Perception noise on a 3-D position (the robot experiment's upstream error, paper §4.5) and the
//! seam operator that acts on it.
//!
//! Unlike the activation noise of [`crate::noise`], each kind here is drawn once per trial:
//! * `gaussian`: independent `N(0, σ²)` on x, y and z;
//! * `systematic_bias`: one scalar `N(0, σ²)` added to all three components (camera-pose drift);
//! * `depth_drift`: one `N(0, σ²)` on z only (monocular depth error).

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::energy::{budget_in_place, energy};
use crate::error::CoreError;

crate::closed_set! {
    /// A perception noise kind for 3-D positions.
    pub enum PositionNoiseKind {
        /// Independent `N(0, σ²)` on each axis.
        Gaussian => "gaussian",
        /// One scalar `N(0, σ²)` on all three axes.
        SystematicBias => "systematic_bias",
        /// One `N(0, σ²)` on z.
        DepthDrift => "depth_drift",
    }
}

impl PositionNoiseKind {
    /// The paper's label.
    pub fn label(self) -> &'static str {
        match self {
            PositionNoiseKind::Gaussian => "Gaussian",
            PositionNoiseKind::SystematicBias => "Systematic bias",
            PositionNoiseKind::DepthDrift => "Depth drift",
        }
    }

    /// Draw the offset for one trial at level `sigma` (metres).
    pub fn draw<R: Rng>(self, sigma: f64, rng: &mut R) -> [f64; 3] {
        let mut n = || sigma * rng.sample::<f64, _>(StandardNormal);
        match self {
            PositionNoiseKind::Gaussian => [n(), n(), n()],
            PositionNoiseKind::SystematicBias => {
                let b = n();
                [b, b, b]
            }
            PositionNoiseKind::DepthDrift => [0.0, 0.0, n()],
        }
    }
}

crate::closed_set! {
    /// Which seam a trial runs, before calibration: what an experiment file lists.
    pub enum SeamMode: "seam" {
        /// No operator at the seam (the baseline).
        Off => "off",
        /// Conservation with the calibrated `E0`.
        Conservation => "conservation",
    }
}

/// The seam at the perception → control boundary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Seam {
    /// The baseline: the controller receives the perceived position unchanged.
    Off,
    /// Conservation: `p ← p·sqrt(E0/‖p‖²)` with `E0` calibrated once from the clean position.
    Conservation {
        /// The calibrated reference energy `‖p_clean‖²`.
        e0: f64,
    },
}

impl Seam {
    /// Calibrate a conservation seam from the clean position: `E0 = ‖p_clean‖²`.
    pub fn calibrate(p_clean: [f64; 3]) -> Result<Seam, CoreError> {
        let e0 = energy(&p_clean);
        if !(e0.is_finite() && e0 > 0.0) {
            return Err(CoreError::BadBudget(e0));
        }
        Ok(Seam::Conservation { e0 })
    }

    /// Pass a perceived position across the seam.
    pub fn pass(&self, p: [f64; 3]) -> [f64; 3] {
        match *self {
            Seam::Off => p,
            Seam::Conservation { e0 } => {
                let mut q = p;
                budget_in_place(&mut q, e0).expect("e0 checked at calibration");
                q
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    #[test]
    fn seam_golden_values() {
        // The paper's cube: p_clean = (0.5, 0, 0.42) → E0 = 0.25 + 0.1764 = 0.4264.
        let seam = Seam::calibrate([0.5, 0.0, 0.42]).unwrap();
        let Seam::Conservation { e0 } = seam else {
            panic!()
        };
        assert!((e0 - 0.4264).abs() < 1e-12);
        // A depth error of +0.04 m is pulled back onto the calibrated sphere.
        let q = seam.pass([0.5, 0.0, 0.46]);
        assert!((energy(&q) - 0.4264).abs() < 1e-12);
        let k = (0.4264f64 / (0.25 + 0.46 * 0.46)).sqrt();
        assert!((q[0] - 0.5 * k).abs() < 1e-12 && (q[2] - 0.46 * k).abs() < 1e-12);
        assert_eq!(Seam::Off.pass([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
        assert!(Seam::calibrate([0.0; 3]).is_err());
    }

    #[test]
    fn draws_have_their_structure() {
        let mut rng = seeded(11);
        let b = PositionNoiseKind::SystematicBias.draw(0.02, &mut rng);
        assert!(b[0] == b[1] && b[1] == b[2] && b[0] != 0.0);
        let d = PositionNoiseKind::DepthDrift.draw(0.02, &mut rng);
        assert!(d[0] == 0.0 && d[1] == 0.0 && d[2] != 0.0);
        let g = PositionNoiseKind::Gaussian.draw(0.02, &mut rng);
        assert!(g[0] != g[1] && g[1] != g[2]);
        let n = 4000;
        let var = (0..n)
            .map(|_| PositionNoiseKind::DepthDrift.draw(0.04, &mut rng)[2].powi(2))
            .sum::<f64>()
            / n as f64;
        assert!((var.sqrt() - 0.04).abs() < 0.002);
        assert_eq!(PositionNoiseKind::Gaussian.draw(0.0, &mut rng), [0.0; 3]);
    }
}
