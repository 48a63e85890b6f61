//! Boundary noise on tensors: the models of [`ecnp_core::noise`], applied per sample over all
//! non-batch dimensions. The draws happen in the core on the CPU, so a tensor and a slice given the
//! same seed get the same noise; the result returns to the input's device.

use ecnp_core::Noise;
use ecnp_core::rng::SeededRng;
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::ops::{slots, to_vec_f32};

/// Apply `noise` to the batch `x` (`[N, …]`), drawing from `rng`. A systematic bias uses `bias` when
/// given (one vector for a whole evaluation), else one drawn for this call.
///
/// # Shapes
/// `x`: `[N, …]` → same shape, same device, `f32`.
pub fn apply(
    x: &Tensor,
    noise: &Noise,
    bias: Option<&[f64]>,
    rng: &mut SeededRng,
) -> Result<Tensor, VisionError> {
    if noise.sigma == 0.0 {
        return Ok(x.shallow_clone());
    }
    let d = slots(x) as usize;
    let mut v = to_vec_f32(x);
    noise.apply_with_bias(&mut v, d, bias, rng)?;
    Ok(Tensor::from_slice(&v)
        .view(x.size().as_slice())
        .to_kind(Kind::Float)
        .to_device(x.device()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::NoiseKind;
    use ecnp_core::rng::seeded;

    #[test]
    fn tensor_noise_equals_slice_noise() {
        let x = Tensor::arange(24, (Kind::Float, tch::Device::Cpu)).view([2, 3, 2, 2]);
        let n = Noise::new(NoiseKind::Gaussian, 0.3).unwrap();
        let got = to_vec_f32(&apply(&x, &n, None, &mut seeded(5)).unwrap());
        let mut want = to_vec_f32(&x);
        n.apply(&mut want, 12, &mut seeded(5)).unwrap();
        assert_eq!(got, want);
    }

    #[test]
    fn sigma_zero_and_shape() {
        let x = Tensor::ones([4, 8], (Kind::Float, tch::Device::Cpu));
        let n = Noise::new(NoiseKind::Dropout, 0.0).unwrap();
        let y = apply(&x, &n, None, &mut seeded(1)).unwrap();
        assert_eq!(to_vec_f32(&y), vec![1.0; 32]);
        let n = Noise::new(NoiseKind::Adversarial, 0.5).unwrap();
        let y = apply(&x, &n, None, &mut seeded(1)).unwrap();
        assert_eq!(y.size(), vec![4, 8]);
        assert_eq!(to_vec_f32(&y), vec![1.5; 32]);
    }
}
