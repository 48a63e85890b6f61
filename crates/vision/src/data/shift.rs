//! Input shifts for Experiment 6: brightness, contrast and Gaussian blur at five severities, in the
//! manner of CIFAR-10-C (Hendrycks & Dietterich, 2019), generated here deterministically from the
//! clean images instead of downloaded, so that they need nothing beyond CIFAR-10 itself.
//!
//! They act on the raw 8-bit pixels before normalisation, so a shifted image is an image a camera
//! could have produced: every value stays in 0..=255 (rounded half away from zero, then clamped).
//! The five severities of each kind are ecnp's own choice in the range CIFAR-10-C uses for the
//! same corruptions (a table in [`ShiftKind::parameter`], written in `docs/protocol.md`), and the
//! operations are simplified where CIFAR-10-C goes through another colour space: brightness there
//! shifts HSV's value channel, here every channel, which is the same for grey pixels and close for
//! the rest. Nothing here claims to regenerate CIFAR-10-C itself.
//!
//! # Shapes
//! A [`Split`]'s pixels: `N × 3 × 32 × 32` bytes, channel-major per image.

use serde::{Deserialize, Serialize};

use super::Split;

/// Side of a CIFAR image.
const SIDE: usize = 32;
/// Pixels per channel.
const PLANE: usize = SIDE * SIDE;

ecnp_core::closed_set! {
    /// One of the input shifts.
    pub enum ShiftKind {
        /// Add a constant to every pixel (`x + c`, on the [0, 1] scale).
        Brightness => "brightness",
        /// Scale each channel's deviations from its own mean over the image (`(x − m)·c + m`).
        Contrast => "contrast",
        /// A separable Gaussian blur of standard deviation `c` pixels (edges mirrored).
        GaussianBlur => "gaussian_blur",
    }
}

impl ShiftKind {
    /// The parameter `c` at `severity` 1 ..= 5.
    pub fn parameter(self, severity: u8) -> Option<f64> {
        let table: [f64; 5] = match self {
            ShiftKind::Brightness => [0.05, 0.1, 0.15, 0.2, 0.3],
            ShiftKind::Contrast => [0.75, 0.5, 0.4, 0.3, 0.15],
            ShiftKind::GaussianBlur => [0.4, 0.6, 0.7, 0.8, 1.0],
        };
        table.get(usize::from(severity).checked_sub(1)?).copied()
    }
}

/// An input shift at one severity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shift {
    /// What changes.
    pub kind: ShiftKind,
    /// How much: 1 (mild) ..= 5 (severe).
    pub severity: u8,
}

fn to_byte(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

impl Shift {
    /// Its label in cell names (`brightness/3`).
    pub fn label(&self) -> String {
        format!("{}/{}", self.kind.name(), self.severity)
    }

    /// The shifted copy of `split` (labels unchanged), or `None` for a severity outside 1 ..= 5.
    pub fn apply(&self, split: &Split) -> Option<Split> {
        let c = self.kind.parameter(self.severity)?;
        let mut pixels = split.pixels.clone();
        for image in pixels.chunks_exact_mut(3 * PLANE) {
            match self.kind {
                ShiftKind::Brightness => image
                    .iter_mut()
                    .for_each(|p| *p = to_byte(*p as f64 + 255.0 * c)),
                ShiftKind::Contrast => {
                    for plane in image.chunks_exact_mut(PLANE) {
                        let mean = plane.iter().map(|p| *p as f64).sum::<f64>() / PLANE as f64;
                        plane
                            .iter_mut()
                            .for_each(|p| *p = to_byte((*p as f64 - mean) * c + mean));
                    }
                }
                ShiftKind::GaussianBlur => {
                    let kernel = gaussian_kernel(c);
                    for plane in image.chunks_exact_mut(PLANE) {
                        blur_plane(plane, &kernel);
                    }
                }
            }
        }
        Some(Split {
            labels: split.labels.clone(),
            pixels,
        })
    }
}

/// A normalised 1-D Gaussian of standard deviation `sigma`, radius ⌈3σ⌉.
fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// Mirror an index into 0..n (`…, 1, 0 | 0, 1, …, n−1 | n−1, n−2, …`, scipy's `reflect`).
fn mirror(i: i64, n: i64) -> usize {
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - 1 - m }) as usize
}

/// Blur one 32 × 32 plane in place: rows, then columns, in f64, rounded once at the end.
fn blur_plane(plane: &mut [u8], kernel: &[f64]) {
    let r = (kernel.len() / 2) as i64;
    let n = SIDE as i64;
    let src: Vec<f64> = plane.iter().map(|p| *p as f64).collect();
    let mut rows = vec![0.0; PLANE];
    for y in 0..SIDE {
        for x in 0..SIDE {
            rows[y * SIDE + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * src[y * SIDE + mirror(x as i64 + k as i64 - r, n)])
                .sum();
        }
    }
    for y in 0..SIDE {
        for x in 0..SIDE {
            let v: f64 = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * rows[mirror(y as i64 + k as i64 - r, n) * SIDE + x])
                .sum();
            plane[y * SIDE + x] = to_byte(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two images: a smooth gradient with a checkerboard on top, and a flat grey one.
    fn split() -> Split {
        let mut pixels = vec![];
        for c in 0..3 {
            for y in 0..SIDE {
                for x in 0..SIDE {
                    let base = 40 + 4 * (x + y) + 10 * c;
                    pixels.push((base + if (x + y) % 2 == 0 { 30 } else { 0 }) as u8);
                }
            }
        }
        pixels.extend(std::iter::repeat_n(128u8, 3 * PLANE));
        Split {
            labels: vec![3, 7],
            pixels,
        }
    }

    fn mean(p: &[u8]) -> f64 {
        p.iter().map(|v| *v as f64).sum::<f64>() / p.len() as f64
    }

    fn std(p: &[u8]) -> f64 {
        let m = mean(p);
        (p.iter().map(|v| (*v as f64 - m).powi(2)).sum::<f64>() / p.len() as f64).sqrt()
    }

    #[test]
    fn shifts_are_deterministic_keep_labels_and_refuse_unknown_severities() {
        let s = split();
        for kind in ShiftKind::ALL {
            for severity in 1..=5 {
                let shift = Shift { kind, severity };
                let a = shift.apply(&s).unwrap();
                assert_eq!(a, shift.apply(&s).unwrap(), "{}", shift.label());
                assert_eq!(a.labels, s.labels);
                assert_eq!(a.pixels.len(), s.pixels.len());
            }
            assert!(Shift { kind, severity: 0 }.apply(&s).is_none());
            assert!(Shift { kind, severity: 6 }.apply(&s).is_none());
        }
    }

    #[test]
    fn each_shift_does_what_it_says_and_grows_with_severity() {
        let s = split();
        let first = &s.pixels[..3 * PLANE];
        let shifted = |kind, severity| {
            Shift { kind, severity }.apply(&s).unwrap().pixels[..3 * PLANE].to_vec()
        };
        // Brightness: the mean rises by 255·c where nothing clips; what would pass 255 stays 255.
        let b1 = shifted(ShiftKind::Brightness, 1);
        assert!(
            (mean(&b1) - mean(first) - 12.75).abs() < 0.6,
            "{}",
            mean(&b1) - mean(first)
        );
        assert!(mean(&shifted(ShiftKind::Brightness, 5)) > mean(&b1));
        let bright = Split {
            labels: vec![0],
            pixels: vec![250; 3 * PLANE],
        };
        assert!(
            Shift {
                kind: ShiftKind::Brightness,
                severity: 5
            }
            .apply(&bright)
            .unwrap()
            .pixels
            .iter()
            .all(|p| *p == 255)
        );
        // Contrast: each channel's mean stays, its spread shrinks by c.
        let c2 = shifted(ShiftKind::Contrast, 2);
        for ch in 0..3 {
            let (a, b) = (
                &c2[ch * PLANE..(ch + 1) * PLANE],
                &first[ch * PLANE..(ch + 1) * PLANE],
            );
            assert!((mean(a) - mean(b)).abs() < 0.6);
            assert!((std(a) / std(b) - 0.5).abs() < 0.02, "{}", std(a) / std(b));
        }
        assert!(std(&shifted(ShiftKind::Contrast, 5)) < std(&c2));
        // Blur: the mean stays (mirrored edges), the checkerboard fades, more at higher severity.
        let g1 = shifted(ShiftKind::GaussianBlur, 1);
        let g5 = shifted(ShiftKind::GaussianBlur, 5);
        assert!((mean(&g5) - mean(first)).abs() < 1.0);
        let wiggle = |p: &[u8]| {
            (1..SIDE)
                .map(|x| (p[x] as f64 - p[x - 1] as f64).abs())
                .sum::<f64>()
        };
        assert!(wiggle(&g5) < wiggle(&g1) && wiggle(&g1) < wiggle(first));
        // A flat image is a fixed point of contrast and blur.
        for kind in [ShiftKind::Contrast, ShiftKind::GaussianBlur] {
            assert!(
                Shift { kind, severity: 5 }.apply(&s).unwrap().pixels[3 * PLANE..]
                    .iter()
                    .all(|p| *p == 128)
            );
        }
    }

    #[test]
    fn mirroring_and_the_kernel() {
        assert_eq!(
            (-3..5).map(|i| mirror(i, 3)).collect::<Vec<_>>(),
            vec![2, 1, 0, 0, 1, 2, 2, 1]
        );
        let k = gaussian_kernel(1.0);
        assert_eq!(k.len(), 7);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(k[3] > k[2] && (k[2] - k[4]).abs() < 1e-15);
    }
}
