//! Seeded training augmentation: random crop with 4-pixel zero padding and horizontal flip with
//! probability ½, the standard CIFAR recipe. Padding happens after normalisation, so the padded
//! border is the mean colour rather than black (documented in docs/protocol.md).

use ecnp_core::rng::SeededRng;
use rand::Rng;
use tch::Tensor;

/// Padding on each side, in pixels.
pub const PAD: i64 = 4;

/// Augment a batch of images.
///
/// # Shapes
/// `images`: `[N, C, H, W]` → `[N, C, H, W]`
pub fn augment(images: &Tensor, rng: &mut SeededRng) -> Tensor {
    let size = images.size();
    let (n, h, w) = (size[0], size[2], size[3]);
    let padded = images.constant_pad_nd([PAD, PAD, PAD, PAD].as_slice());
    let crops: Vec<Tensor> = (0..n)
        .map(|i| {
            let dy = rng.random_range(0..=2 * PAD);
            let dx = rng.random_range(0..=2 * PAD);
            let flip = rng.random::<bool>();
            let c = padded.get(i).narrow(1, dy, h).narrow(2, dx, w);
            if flip { c.flip([2i64].as_slice()) } else { c }
        })
        .collect();
    Tensor::stack(&crops, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::rng::seeded;
    use tch::{Device, Kind};

    #[test]
    fn augment_is_seeded_and_keeps_shape_and_content() {
        let x = Tensor::arange(2 * 3 * 8 * 8, (Kind::Float, Device::Cpu)).view([2, 3, 8, 8]) + 1.0;
        let a = augment(&x, &mut seeded(3));
        let b = augment(&x, &mut seeded(3));
        assert_eq!(a.size(), vec![2, 3, 8, 8]);
        assert!(a.equal(&b));
        // Every non-zero value of a crop comes from the same image (no mixing across samples).
        for i in 0..2 {
            let orig = x.get(i);
            let lo = orig.min().double_value(&[]);
            let hi = orig.max().double_value(&[]);
            let crop = a.get(i);
            let nz = crop.masked_select(&crop.ne(0.0));
            assert!(nz.min().double_value(&[]) >= lo && nz.max().double_value(&[]) <= hi);
        }
    }
}
