//! The energy operators of the paper's §2, on slices.
//!
//! * energy `E(x) = Σ xᵢ²` (Definition 2.1);
//! * budget `B(x, E0) = x · sqrt(E0 / max(E(x), 1e-8))` (Definition 2.3);
//! * conservation `C(x_in, y) = y · sqrt(E(x_in) / max(E(y), 1e-8))` (Definition 2.2);
//! * density conservation `C_ρ(x_in, y) = y · sqrt((d2/d1)·E(x_in) / max(E(y), 1e-8))` (Definition 2.4);
//! * density budget `B_ρ(x, ρ0) = x · sqrt(ρ0·d / max(E(x), 1e-8))`, which sets the per-slot density
//!   `E(x)/d` to `ρ0`.
//!
//! Energies are accumulated in `f64` whatever the element type, so that the f32 batches of the
//! vision crate and the f64 positions of the robot crate share one definition. Batched forms act on
//! row-major `[n, d]` slices, one factor per sample (the paper's "per sample within each minibatch").
//!
//! The floor `1e-8` is the paper's clamp: it only guards the division. Where the clamp bites (a raw
//! output of energy below `1e-8`), conservation no longer preserves energy exactly: the output energy is
//! `E(y)·E(x_in)/1e-8 < E(x_in)`. All operators return finite values for zero inputs.

use crate::error::CoreError;

/// The clamp on an energy in a denominator (the paper's `10⁻⁸`).
pub const ENERGY_FLOOR: f64 = 1e-8;

/// An element type the operators accept (`f32` or `f64`).
pub trait Scalar: Copy + Send + Sync + 'static {
    /// Widen to `f64`.
    fn to_f64(self) -> f64;
    /// Narrow from `f64` (rounding for `f32`).
    fn from_f64(v: f64) -> Self;
}

impl Scalar for f32 {
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

impl Scalar for f64 {
    fn to_f64(self) -> f64 {
        self
    }
    fn from_f64(v: f64) -> Self {
        v
    }
}

/// Activation energy `E(x) = ‖x‖²`, accumulated in `f64`.
pub fn energy<T: Scalar>(x: &[T]) -> f64 {
    x.iter()
        .map(|v| {
            let v = v.to_f64();
            v * v
        })
        .sum()
}

/// Per-slot energy density `E(x)/d`. An empty slice has density 0.
pub fn density<T: Scalar>(x: &[T]) -> f64 {
    if x.is_empty() {
        0.0
    } else {
        energy(x) / x.len() as f64
    }
}

/// The scale factor `sqrt(target / max(current, 1e-8))` that every operator applies.
pub fn scale_factor(target_energy: f64, current_energy: f64) -> f64 {
    (target_energy / current_energy.max(ENERGY_FLOOR)).sqrt()
}

/// Theorem 2.1: the noise energy left after `B(x + ε, E0)` when `⟨x, ε⟩ = 0` and `E(x) = E0`,
/// namely `E0·E(ε) / (E0 + E(ε))`. Always below `E(ε)` for `E(ε) > 0` and below `E0` (Corollary 2.1).
pub fn attenuated_noise_energy(e0: f64, noise_energy: f64) -> f64 {
    e0 * noise_energy / (e0 + noise_energy)
}

fn check_budget(e0: f64) -> Result<(), CoreError> {
    if e0.is_finite() && e0 > 0.0 {
        Ok(())
    } else {
        Err(CoreError::BadBudget(e0))
    }
}

fn scale_in_place<T: Scalar>(x: &mut [T], s: f64) {
    for v in x.iter_mut() {
        *v = T::from_f64(v.to_f64() * s);
    }
}

/// Budget `B(x, E0)`: rescale `x` in place to energy exactly `E0`.
pub fn budget_in_place<T: Scalar>(x: &mut [T], e0: f64) -> Result<(), CoreError> {
    check_budget(e0)?;
    let s = scale_factor(e0, energy(x));
    scale_in_place(x, s);
    Ok(())
}

/// Budget `B(x, E0)` returning a new vector.
pub fn budget<T: Scalar>(x: &[T], e0: f64) -> Result<Vec<T>, CoreError> {
    let mut out = x.to_vec();
    budget_in_place(&mut out, e0)?;
    Ok(out)
}

/// Density budget `B_ρ(x, ρ0)`: rescale `x` in place so that `E(x)/d = ρ0`.
pub fn budget_density_in_place<T: Scalar>(x: &mut [T], rho0: f64) -> Result<(), CoreError> {
    check_budget(rho0)?;
    let s = scale_factor(rho0 * x.len() as f64, energy(x));
    scale_in_place(x, s);
    Ok(())
}

/// Conservation `C(x_in, y)`: rescale the raw output `y` in place to the energy of `x_in`.
/// The two may differ in length (total energy is conserved, not density).
pub fn conserve_in_place<T: Scalar>(x_in: &[T], y: &mut [T]) {
    let s = scale_factor(energy(x_in), energy(y));
    scale_in_place(y, s);
}

/// Conservation `C(x_in, y)` returning a new vector.
pub fn conserve<T: Scalar>(x_in: &[T], y: &[T]) -> Vec<T> {
    let mut out = y.to_vec();
    conserve_in_place(x_in, &mut out);
    out
}

/// Density conservation `C_ρ(x_in, y)`: rescale `y` in place so that `E(y)/d2 = E(x_in)/d1`.
/// Equals [`conserve_in_place`] when the lengths agree. An empty `x_in` has density 0.
pub fn conserve_density_in_place<T: Scalar>(x_in: &[T], y: &mut [T]) {
    let target = density(x_in) * y.len() as f64;
    let s = scale_factor(target, energy(y));
    scale_in_place(y, s);
}

/// Density conservation `C_ρ(x_in, y)` returning a new vector.
pub fn conserve_density<T: Scalar>(x_in: &[T], y: &[T]) -> Vec<T> {
    let mut out = y.to_vec();
    conserve_density_in_place(x_in, &mut out);
    out
}

/// Check that a flat batch splits into samples of `sample_len`; returns the number of samples.
pub fn batch_len(len: usize, sample_len: usize) -> Result<usize, CoreError> {
    if sample_len == 0 {
        return Err(CoreError::EmptySample);
    }
    if !len.is_multiple_of(sample_len) {
        return Err(CoreError::RaggedBatch { len, sample_len });
    }
    Ok(len / sample_len)
}

/// Per-sample energies of a row-major `[n, d]` batch.
///
/// # Shapes
/// `x`: `[n·d]`, returns `[n]`.
pub fn energy_batch<T: Scalar>(x: &[T], d: usize) -> Result<Vec<f64>, CoreError> {
    batch_len(x.len(), d)?;
    Ok(x.chunks_exact(d).map(energy).collect())
}

/// [`budget_in_place`] for every sample of a row-major `[n, d]` batch, one factor per sample.
pub fn budget_batch_in_place<T: Scalar>(x: &mut [T], d: usize, e0: f64) -> Result<(), CoreError> {
    batch_len(x.len(), d)?;
    check_budget(e0)?;
    for row in x.chunks_exact_mut(d) {
        budget_in_place(row, e0)?;
    }
    Ok(())
}

/// [`budget_density_in_place`] for every sample of a row-major `[n, d]` batch.
pub fn budget_density_batch_in_place<T: Scalar>(
    x: &mut [T],
    d: usize,
    rho0: f64,
) -> Result<(), CoreError> {
    batch_len(x.len(), d)?;
    check_budget(rho0)?;
    for row in x.chunks_exact_mut(d) {
        budget_density_in_place(row, rho0)?;
    }
    Ok(())
}

/// [`conserve_in_place`] sample by sample: `x_in` is `[n, d1]`, `y` is `[n, d2]`.
pub fn conserve_batch_in_place<T: Scalar>(
    x_in: &[T],
    d1: usize,
    y: &mut [T],
    d2: usize,
) -> Result<(), CoreError> {
    paired_rows(x_in, d1, y, d2)?;
    for (xr, yr) in x_in.chunks_exact(d1).zip(y.chunks_exact_mut(d2)) {
        conserve_in_place(xr, yr);
    }
    Ok(())
}

/// [`conserve_density_in_place`] sample by sample: `x_in` is `[n, d1]`, `y` is `[n, d2]`.
pub fn conserve_density_batch_in_place<T: Scalar>(
    x_in: &[T],
    d1: usize,
    y: &mut [T],
    d2: usize,
) -> Result<(), CoreError> {
    paired_rows(x_in, d1, y, d2)?;
    for (xr, yr) in x_in.chunks_exact(d1).zip(y.chunks_exact_mut(d2)) {
        conserve_density_in_place(xr, yr);
    }
    Ok(())
}

fn paired_rows<T>(x: &[T], d1: usize, y: &[T], d2: usize) -> Result<(), CoreError> {
    let n1 = batch_len(x.len(), d1)?;
    let n2 = batch_len(y.len(), d2)?;
    if n1 != n2 {
        return Err(CoreError::LengthMismatch {
            left: n1,
            right: n2,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    #[test]
    fn energy_golden() {
        // 1² + 2² + 2² = 9
        assert_eq!(energy(&[1.0f32, -2.0, 2.0]), 9.0);
        assert_eq!(density(&[1.0f64, -2.0, 2.0]), 3.0);
    }

    #[test]
    fn budget_golden() {
        // B((3, 4), 1) = (3, 4)/5
        let b = budget(&[3.0f64, 4.0], 1.0).unwrap();
        assert!((b[0] - 0.6).abs() < 1e-15 && (b[1] - 0.8).abs() < 1e-15);
        assert_eq!(budget(&[1.0f64], 0.0), Err(CoreError::BadBudget(0.0)));
        assert!(matches!(
            budget(&[1.0f64], f64::NAN),
            Err(CoreError::BadBudget(_))
        ));
    }

    #[test]
    fn conserve_golden_and_zero_edges() {
        // x_in energy 25, y = (1, 0) → (5, 0)
        assert_eq!(conserve(&[3.0f64, 4.0], &[1.0, 0.0]), vec![5.0, 0.0]);
        // y = 0: output stays 0 (finite); x = 0: output collapses to 0.
        assert_eq!(conserve(&[3.0f64, 4.0], &[0.0, 0.0]), vec![0.0, 0.0]);
        assert_eq!(conserve(&[0.0f64, 0.0], &[1.0, 2.0]), vec![0.0, 0.0]);
        assert_eq!(budget(&[0.0f32; 4], 64.0).unwrap(), vec![0.0; 4]);
    }

    #[test]
    fn density_conservation_equals_conservation_for_equal_dims() {
        let x = [0.3f64, -1.2, 2.5, 0.7];
        let y = [1.0f64, 2.0, -0.5, 0.1];
        let a = conserve(&x, &y);
        let b = conserve_density(&x, &y);
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() < 1e-12);
        }
    }

    #[test]
    fn density_conservation_preserves_density_across_dims() {
        let x = [1.0f64, 1.0, 1.0, 1.0]; // density 1
        let y = [5.0f64, -3.0]; // d2 = 2
        let out = conserve_density(&x, &y);
        assert!((density(&out) - 1.0).abs() < 1e-12);
        let mut z = vec![2.0f32; 12];
        budget_density_in_place(&mut z, 0.25).unwrap();
        assert!((density(&z) - 0.25).abs() < 1e-7);
    }

    #[test]
    fn theorem_2_1_and_corollary() {
        // x ⟂ ε with E(x) = E0: the noise energy after B is E0·E(ε)/(E0+E(ε)).
        let e0 = 64.0;
        for noise_scale in [0.01, 0.3, 1.0, 5.0, 100.0] {
            let x: Vec<f64> = (0..8).map(|i| if i < 4 { 4.0 } else { 0.0 }).collect(); // E = 64
            let eps: Vec<f64> = (0..8)
                .map(|i| if i < 4 { 0.0 } else { noise_scale })
                .collect();
            let noisy: Vec<f64> = x.iter().zip(&eps).map(|(a, b)| a + b).collect();
            let s = scale_factor(e0, energy(&noisy));
            let left: Vec<f64> = eps.iter().map(|e| e * s).collect();
            let want = attenuated_noise_energy(e0, energy(&eps));
            assert!(rel(energy(&left), want) < 1e-12);
            assert!(energy(&left) < energy(&eps));
            assert!(energy(&left) < e0);
        }
        // Corollary 2.1: the left-over noise energy tends to E0.
        assert!((attenuated_noise_energy(64.0, 1e12) - 64.0).abs() < 1e-8);
    }

    #[test]
    fn batch_forms_are_per_sample() {
        let mut x = vec![1.0f32, 0.0, 0.0, 3.0, 4.0, 0.0];
        budget_batch_in_place(&mut x, 3, 4.0).unwrap();
        for e in energy_batch(&x, 3).unwrap() {
            assert!(rel(e, 4.0) < 1e-6, "{e}"); // f32 rounding of the scaled values
        }
        assert_eq!(
            budget_batch_in_place(&mut x, 4, 4.0),
            Err(CoreError::RaggedBatch {
                len: 6,
                sample_len: 4
            })
        );
        let xin = vec![1.0f64, 1.0, 2.0, 2.0]; // rows: E = 2, 8
        let mut y = vec![3.0f64, 0.0, 0.0, 0.0, 0.0, 1.0]; // [2, 3]
        conserve_batch_in_place(&xin, 2, &mut y, 3).unwrap();
        let e = energy_batch(&y, 3).unwrap();
        assert!(rel(e[0], 2.0) < 1e-12 && rel(e[1], 8.0) < 1e-12);
        let mut y3 = vec![1.0f64; 9];
        assert_eq!(
            conserve_batch_in_place(&xin, 2, &mut y3, 3),
            Err(CoreError::LengthMismatch { left: 2, right: 3 })
        );
    }

    #[test]
    fn gradient_of_conservation_matches_finite_differences() {
        // d/dy_j of Σ_i w_i·C(x, y)_i, analytic vs central differences, in f64.
        let x = [0.5f64, -1.5, 2.0];
        let y = [1.0f64, 0.3, -0.7, 2.2];
        let w = [0.2f64, -1.0, 0.5, 0.9];
        let f = |y: &[f64]| -> f64 { conserve(&x, y).iter().zip(&w).map(|(a, b)| a * b).sum() };
        let ex = energy(&x);
        let ey = energy(&y);
        let s = (ex / ey).sqrt();
        let wy: f64 = w.iter().zip(&y).map(|(a, b)| a * b).sum();
        for j in 0..y.len() {
            // ∂/∂y_j [s·Σ w_i y_i] = s·w_j − s·(Σ w_i y_i)·y_j / E(y)
            let analytic = s * w[j] - s * wy * y[j] / ey;
            let h = 1e-6;
            let mut yp = y;
            yp[j] += h;
            let mut ym = y;
            ym[j] -= h;
            let numeric = (f(&yp) - f(&ym)) / (2.0 * h);
            assert!(
                (analytic - numeric).abs() < 1e-7,
                "j={j}: {analytic} vs {numeric}"
            );
        }
    }

    proptest! {
        /// Proposition 2.1 over shapes and scales 1e-6..1e6, with the clamp's documented effect
        /// where E(y) falls below the floor.
        #[test]
        fn proposition_2_1(
            d1 in 1usize..64, d2 in 1usize..64,
            sx in -6i32..=6, sy in -6i32..=6,
            seed in any::<u64>(),
        ) {
            let mut state = seed;
            let mut next = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            };
            let x: Vec<f32> = (0..d1).map(|_| (next() * 10f64.powi(sx)) as f32).collect();
            let y: Vec<f32> = (0..d2).map(|_| (next() * 10f64.powi(sy)) as f32).collect();
            let out = conserve(&x, &y);
            prop_assert!(out.iter().all(|v| v.is_finite()));
            let (ex, ey, eo) = (energy(&x), energy(&y), energy(&out));
            if ey >= ENERGY_FLOOR && ex > 0.0 {
                prop_assert!(rel(eo, ex) < 1e-5, "E(C) = {eo}, E(x) = {ex}");
            } else {
                // Clamp active: E(C) = E(y)·E(x)/1e-8, never above E(x).
                prop_assert!(eo <= ex * (1.0 + 1e-5));
            }
            // The same for B: E(B(x, E0)) = E0 whenever E(x) is above the floor.
            let b = budget(&x, 64.0).unwrap();
            prop_assert!(b.iter().all(|v| v.is_finite()));
            if ex >= ENERGY_FLOOR {
                prop_assert!(rel(energy(&b), 64.0) < 1e-5);
            }
        }

        /// Edge cases: an all-zero side always gives finite output.
        #[test]
        fn zero_inputs_are_finite(d in 1usize..32, scale in -6i32..=6) {
            let v: Vec<f64> = (0..d).map(|i| (i as f64 + 1.0) * 10f64.powi(scale)).collect();
            let zeros = vec![0.0f64; d];
            prop_assert!(conserve(&v, &zeros).iter().all(|x| *x == 0.0));
            prop_assert!(conserve(&zeros, &v).iter().all(|x| *x == 0.0));
            prop_assert!(conserve_density(&zeros, &v).iter().all(|x| x.is_finite()));
        }
    }
}
