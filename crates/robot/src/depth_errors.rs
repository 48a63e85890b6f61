//! What a real depth camera gets wrong, each modelled where it arises physically:
//!
//! - **depth noise** σ(z) = a + b·z², per pixel and frame (structured light and stereo: the depth
//!   error grows with the square of the range);
//! - **quantisation**: depth reported in steps (a 16-bit depth map in millimetres has 1 mm steps);
//! - **pixel dropout**: a pixel returns nothing with a probability, per frame (specular or dark
//!   surfaces, edges);
//! - **extrinsic miscalibration**: the camera really stands at its nominal pose moved by a small
//!   rotation and translation drawn once per trial, while perception back-projects through the
//!   nominal one. A rotation moves a point by its range times the angle: a systematic error in
//!   every axis, which is what a per-trial bias or depth drift stands in for in the oracle;
//! - **occlusion by the arm**: whether the robot's meshes block the camera's rays (the arm over the
//!   cube at a re-perception after a failed grasp), or the camera sees through them; and where the
//!   camera is mounted, turned about the vertical through the cube towards the side where the
//!   hand, waiting above the cube, hides part of it (the `occlusion` source), with the same mounts
//!   seen through the arm as its control (the `viewpoint` source).

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::camera::{DepthImage, Pose};
use ecnp_core::rng::SeededRng;

/// The error sources' settings (all off by default but the arm's occlusion, which is physical).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthErrors {
    /// σ(z) = `noise_a` + `noise_b`·z²: the constant term, m.
    pub noise_a: f64,
    /// … and the range term, 1/m.
    pub noise_b: f64,
    /// Depth step, m (0: none).
    pub quantum: f64,
    /// Probability that a pixel returns nothing, per frame.
    pub dropout: f64,
    /// σ of the extrinsic rotation error, per axis of a rotation vector, degrees (per trial).
    pub rotation_deg: f64,
    /// σ of the extrinsic translation error, per axis, m (per trial).
    pub translation: f64,
    /// Whether the arm blocks the camera's view.
    pub arm_occludes: bool,
    /// The mount turned about the vertical through the point the camera looks at, degrees
    /// ([`crate::camera::CameraConfig::turned`]); left out of a file when 0, so the settings key of
    /// every run with the default mount stays what it was.
    #[serde(skip_serializing_if = "is_zero")]
    pub turn_deg: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl Default for DepthErrors {
    fn default() -> Self {
        DepthErrors {
            noise_a: 0.0,
            noise_b: 0.0,
            quantum: 0.0,
            dropout: 0.0,
            rotation_deg: 0.0,
            translation: 0.0,
            arm_occludes: true,
            turn_deg: 0.0,
        }
    }
}

ecnp_core::closed_set! {
    /// One error source of the camera, swept by a level in its own unit (`exp5_camera`'s cells).
    pub enum ErrorSource {
        /// Depth noise σ(z) = k·(1 mm + 2.5·10⁻³ m⁻¹·z²) at level k (k = 1: a structured-light
        /// sensor's ~2 mm at the cube's 0.6 m).
        DepthNoise => "depth_noise",
        /// Depth reported in steps of `level` mm.
        Quantisation => "quantisation",
        /// Each pixel lost with probability `level`.
        Dropout => "dropout",
        /// Extrinsic rotation error, σ = `level` degrees per axis of a rotation vector.
        ExtrinsicRotation => "extrinsic_rotation",
        /// Extrinsic translation error, σ = `level` mm per axis.
        ExtrinsicTranslation => "extrinsic_translation",
        /// The mount turned by `level` degrees towards the side where the waiting hand hides part
        /// of the cube, the arm blocking the view.
        Occlusion => "occlusion",
        /// The same mounts as `occlusion`, seen through the arm: the control that separates the
        /// arm's shadow from the change of viewpoint.
        Viewpoint => "viewpoint",
    }
}

impl ErrorSource {
    /// The errors of this source alone at `level`, on top of `base` (whose other sources stay).
    pub fn at(self, level: f64, base: DepthErrors) -> DepthErrors {
        match self {
            ErrorSource::DepthNoise => DepthErrors {
                noise_a: level * 1e-3,
                noise_b: level * 2.5e-3,
                ..base
            },
            ErrorSource::Quantisation => DepthErrors {
                quantum: level * 1e-3,
                ..base
            },
            ErrorSource::Dropout => DepthErrors {
                dropout: level,
                ..base
            },
            ErrorSource::ExtrinsicRotation => DepthErrors {
                rotation_deg: level,
                ..base
            },
            ErrorSource::ExtrinsicTranslation => DepthErrors {
                translation: level * 1e-3,
                ..base
            },
            ErrorSource::Occlusion => DepthErrors {
                turn_deg: level,
                arm_occludes: true,
                ..base
            },
            ErrorSource::Viewpoint => DepthErrors {
                turn_deg: level,
                arm_occludes: false,
                ..base
            },
        }
    }

    /// The unit of its level, for tables.
    pub fn unit(self) -> &'static str {
        match self {
            ErrorSource::DepthNoise => "× (1 mm + 2.5e-3·z²)",
            ErrorSource::Quantisation | ErrorSource::ExtrinsicTranslation => "mm",
            ErrorSource::Dropout => "probability",
            ErrorSource::ExtrinsicRotation => "°",
            ErrorSource::Occlusion | ErrorSource::Viewpoint => "° of mount turn",
        }
    }

    /// Whether `level` is a level this source can take.
    pub fn valid(self, level: f64) -> bool {
        level.is_finite() && level > 0.0 && (self != ErrorSource::Dropout || level < 1.0)
    }
}

fn normal(rng: &mut SeededRng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// The rotation by the rotation vector `w` (axis × angle, rad), by Rodrigues' formula.
fn rotation(w: [f64; 3]) -> [[f64; 3]; 3] {
    let t = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if t == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [w[0] / t, w[1] / t, w[2] / t];
    let (s, c) = t.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}

impl DepthErrors {
    /// Every setting within its range (each σ, step and turn finite; the σ and steps ≥ 0, the
    /// dropout a probability below 1), or the first that is not, named with its value and range.
    pub fn check(&self) -> Result<(), String> {
        let at_least_zero = [
            ("noise_a", self.noise_a),
            ("noise_b", self.noise_b),
            ("quantum", self.quantum),
            ("rotation_deg", self.rotation_deg),
            ("translation", self.translation),
        ];
        if let Some((name, v)) = at_least_zero
            .iter()
            .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        {
            return Err(format!("{name} = {v}: must be finite and ≥ 0 (0 is off)"));
        }
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(format!(
                "dropout = {}: a probability in [0, 1) (at 1 no pixel returns)",
                self.dropout
            ));
        }
        if !(self.turn_deg.is_finite() && self.turn_deg.abs() <= 180.0) {
            return Err(format!(
                "turn_deg = {}: degrees in [−180, 180]",
                self.turn_deg
            ));
        }
        Ok(())
    }

    /// The per-trial extrinsic error, in the camera's frame (identity when both σ are 0; then no
    /// number is drawn, so the frame errors' stream does not depend on it).
    pub fn draw_extrinsic(&self, rng: &mut SeededRng) -> Pose {
        if self.rotation_deg == 0.0 && self.translation == 0.0 {
            return Pose {
                rot: rotation([0.0; 3]),
                origin: [0.0; 3],
            };
        }
        let r = self.rotation_deg.to_radians();
        let w = [r * normal(rng), r * normal(rng), r * normal(rng)];
        let t = [
            self.translation * normal(rng),
            self.translation * normal(rng),
            self.translation * normal(rng),
        ];
        Pose {
            rot: rotation(w),
            origin: t,
        }
    }

    /// Apply the per-frame errors to `image`: noise, then quantisation, then dropout. The draws
    /// go pixel by pixel in a fixed order, so a frame is the same on every machine.
    pub fn apply(&self, image: &mut DepthImage, rng: &mut SeededRng) {
        let noisy = self.noise_a > 0.0 || self.noise_b > 0.0;
        for (d, g) in image.depth.iter_mut().zip(image.geom.iter_mut()) {
            let Some(z) = *d else { continue };
            let mut z = z;
            if noisy {
                z += (self.noise_a + self.noise_b * z * z) * normal(rng);
            }
            if self.quantum > 0.0 {
                z = (z / self.quantum).round() * self.quantum;
            }
            if self.dropout > 0.0 && rng.random::<f64>() < self.dropout {
                (*d, *g) = (None, None);
            } else {
                *d = Some(z);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::rng::seeded;

    fn image(z: f64, n: usize) -> DepthImage {
        DepthImage {
            width: n,
            height: 1,
            depth: vec![Some(z); n],
            geom: vec![Some(0); n],
        }
    }

    #[test]
    fn noise_grows_with_the_square_of_the_depth() {
        let e = DepthErrors {
            noise_a: 0.001,
            noise_b: 0.004,
            ..Default::default()
        };
        let spread = |z: f64| {
            let mut im = image(z, 20_000);
            e.apply(&mut im, &mut seeded(7));
            let v: Vec<f64> = im.depth.iter().map(|d| d.unwrap() - z).collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        // σ(0.5) = 2 mm, σ(1) = 5 mm; 20,000 draws estimate σ to ±0.5 % (1/√(2n)), 2 % allowed.
        assert!((spread(0.5) / 0.002 - 1.0).abs() < 0.02, "{}", spread(0.5));
        assert!((spread(1.0) / 0.005 - 1.0).abs() < 0.02, "{}", spread(1.0));
    }

    #[test]
    fn quantisation_and_dropout() {
        let e = DepthErrors {
            quantum: 0.004,
            dropout: 0.25,
            ..Default::default()
        };
        let mut im = image(0.6013, 10_000);
        e.apply(&mut im, &mut seeded(3));
        assert!(im.depth.iter().flatten().all(|z| (z - 0.600).abs() < 1e-12));
        // 25 % of 10,000 dropped: ±4.3 % at 1 σ of a binomial share, 5 σ allowed.
        let lost = im.depth.iter().filter(|d| d.is_none()).count();
        assert!((2_285..=2_715).contains(&lost), "{lost}");
        assert_eq!(im.geom.iter().filter(|g| g.is_none()).count(), lost);
    }

    #[test]
    fn a_source_sets_its_own_error_alone() {
        let base = DepthErrors {
            dropout: 0.1,
            ..Default::default()
        };
        assert_eq!(
            ErrorSource::DepthNoise.at(2.0, base),
            DepthErrors {
                noise_a: 0.002,
                noise_b: 0.005,
                ..base
            }
        );
        assert_eq!(
            ErrorSource::ExtrinsicTranslation.at(5.0, base).translation,
            0.005
        );
        assert_eq!(ErrorSource::Dropout.at(0.6, base).dropout, 0.6);
        assert!(
            !ErrorSource::Dropout.valid(1.0)
                && ErrorSource::Quantisation.valid(10.0)
                && !ErrorSource::ExtrinsicRotation.valid(0.0)
        );
        assert_eq!(
            ErrorSource::from_name("extrinsic_rotation"),
            Some(ErrorSource::ExtrinsicRotation)
        );
        // The occlusion source and its control differ only in whether the arm blocks the rays.
        let (o, v) = (
            ErrorSource::Occlusion.at(80.0, base),
            ErrorSource::Viewpoint.at(80.0, base),
        );
        assert_eq!(
            (o.turn_deg, o.arm_occludes, v.turn_deg, v.arm_occludes),
            (80.0, true, 80.0, false)
        );
        assert_eq!(
            DepthErrors {
                arm_occludes: true,
                ..v
            },
            o
        );
    }

    #[test]
    fn extrinsic_errors_are_rigid_and_of_the_set_size() {
        let e = DepthErrors {
            rotation_deg: 1.0,
            translation: 0.005,
            ..Default::default()
        };
        let p = e.draw_extrinsic(&mut seeded(11));
        let r = p.rot;
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
        let angle = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0)
            .acos()
            .to_degrees();
        assert!(angle > 0.0 && angle < 5.0, "{angle}");
        assert!(p.origin.iter().all(|t| t.abs() < 0.03));
        // Nothing set: the identity, and no draw taken from the stream.
        let mut rng = seeded(11);
        let id = DepthErrors::default().draw_extrinsic(&mut rng);
        assert_eq!(id.rot, rotation([0.0; 3]));
        assert_eq!(rng.random::<u64>(), seeded(11).random::<u64>());
    }
}
