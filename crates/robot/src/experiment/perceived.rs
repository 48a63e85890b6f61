//! Where a camera's perception put the cube, per cell, from the trial records: the first look of
//! every seam-off trial (taken with the cube at rest and the arm where it looks from, so every
//! trial of a cell at one position looked at the same scene), against the simulator's resting
//! position (a workspace trial's: its pose's x, y at the resting height).

use super::trials::{TrialJob, TrialRecord};
use ecnp_core::position::SeamMode;
use ecnp_core::results::PerceptionErrors;
use std::collections::HashMap;

/// The errors of each cell's first looks, in the cells' order of `all`; `rest` is the resting
/// cube's centre at the scene's position (a record with a pose rests at its x, y, `rest`'s height).
pub fn perception_errors(
    all: &[TrialJob],
    done: &HashMap<String, TrialRecord>,
    rest: [f64; 3],
) -> Vec<PerceptionErrors> {
    let mut out: Vec<PerceptionErrors> = vec![];
    let mut cells: Vec<&TrialJob> = vec![];
    for j in all.iter().filter(|j| j.seam == SeamMode::Off) {
        if !cells
            .iter()
            .any(|c| c.source == j.source && c.noise == j.noise && c.sigma == j.sigma)
        {
            cells.push(j);
        }
    }
    for c in cells {
        let records = all
            .iter()
            .filter(|j| {
                j.seam == SeamMode::Off
                    && j.source == c.source
                    && j.noise == c.noise
                    && j.sigma == c.sigma
            })
            .filter_map(|j| done.get(&j.key()));
        // Each error with the cube's radial direction where it lay.
        let (mut errors, mut radials, mut blind) = (vec![], vec![], 0);
        for r in records {
            let truth = r.pose.map_or(rest, |p| [p.x, p.y, rest[2]]);
            match (r.blind.first(), r.targets.first()) {
                (Some(1), _) | (_, None) => blind += 1,
                (_, Some(t)) => {
                    let norm = truth.iter().map(|x| x * x).sum::<f64>().sqrt();
                    errors.push([t[0] - truth[0], t[1] - truth[1], t[2] - truth[2]]);
                    radials.push(truth.map(|x| x / norm));
                }
            }
        }
        let n = errors.len().max(1) as f64;
        let bias = std::array::from_fn(|k| errors.iter().map(|e| e[k]).sum::<f64>() / n);
        let squared: f64 = errors
            .iter()
            .map(|e| e.iter().map(|x| x * x).sum::<f64>())
            .sum();
        let along: f64 = errors
            .iter()
            .zip(&radials)
            .map(|(e, radial)| (0..3).map(|k| e[k] * radial[k]).sum::<f64>().powi(2))
            .sum();
        out.push(PerceptionErrors {
            noise: c.noise_name().to_string(),
            sigma: c.sigma,
            looks: errors.len() as u64,
            blind,
            bias,
            rms: (squared / n).sqrt(),
            radial_share: if squared > 0.0 { along / squared } else { 0.0 },
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth_errors::ErrorSource;

    #[test]
    fn first_looks_split_into_radial_and_tangential_error_and_blind_ones_are_counted() {
        let truth = [0.0, 0.0, 0.5];
        let job = |trial: u64, seam: SeamMode| TrialJob {
            noise: None,
            sigma: 1.0,
            source: Some(ErrorSource::Dropout),
            seam,
            calibration: Default::default(),
            seed: 1,
            trial,
        };
        let rec = |j: TrialJob, targets: Vec<[f64; 3]>, blind: Vec<usize>| TrialRecord {
            key: j.key(),
            job: j,
            success: true,
            placed: true,
            attempts: 2,
            targets,
            blind,
            pose: None,
            seconds: 0.0,
        };
        let all = vec![
            job(0, SeamMode::Off),
            job(1, SeamMode::Off),
            job(2, SeamMode::Off),
            job(0, SeamMode::Conservation),
        ];
        let done: HashMap<String, TrialRecord> = [
            // 3 cm along the radial axis (z), then 4 cm across it (x): 9 of 25 parts radial.
            rec(all[0].clone(), vec![[0.0, 0.0, 0.53]], vec![]),
            rec(all[1].clone(), vec![[0.04, 0.0, 0.5]], vec![]),
            // Blind at the first look; the second attempt's target is not a first look.
            rec(all[2].clone(), vec![[9.0, 9.0, 9.0]], vec![1]),
            // The conservation seam's targets are after the seam: never counted.
            rec(all[3].clone(), vec![[1.0, 1.0, 1.0]], vec![]),
        ]
        .into_iter()
        .map(|r| (r.key.clone(), r))
        .collect();
        let e = perception_errors(&all, &done, truth);
        assert_eq!(e.len(), 1);
        assert_eq!(
            (e[0].noise.as_str(), e[0].looks, e[0].blind),
            ("dropout", 2, 1)
        );
        assert!(
            (e[0].radial_share - 9.0 / 25.0).abs() < 1e-12
                && (e[0].rms - (0.0025f64 / 2.0).sqrt()).abs() < 1e-12,
            "{:?}",
            e[0]
        );
        assert!((e[0].bias[0] - 0.02).abs() < 1e-12 && (e[0].bias[2] - 0.015).abs() < 1e-12);
    }
}
