//! Result rows and results for the unit tests of this crate (one depth-2 pipeline grid).

use ecnp_core::results::{
    ExperimentResult, PaperPoint, ResultRow, RobotCell, RobotPaperPoint, RobotResult, RowCondition,
    RowNoise,
};

/// A raw-σ Gaussian row at the first boundary of a depth-2 pipeline (clean accuracy 80%).
pub fn row(cond: &str, seed: u64, sigma: f64, retained: f64) -> ResultRow {
    ResultRow {
        model_key: format!("{cond}{seed}"),
        arch: Some(ecnp_core::arch::ArchKind::Pipeline),
        depth: Some(2),
        norm: None,
        width: None,
        condition: RowCondition::parse_trained(cond).expect("a condition's name"),
        e0: None,
        seed,
        noise: RowNoise::Noise(ecnp_core::NoiseKind::Gaussian),
        level: sigma,
        boundaries: Some(ecnp_core::noise::Boundaries::First),
        snr_matched: false,
        budget: Default::default(),
        snr_scale: None,
        accuracy: retained * 0.8,
        clean_accuracy: 80.0,
        retained,
        draws: None,
        non_finite: None,
    }
}

/// The perturbation a test names: a noise kind, else one of Experiment 6's changes.
pub fn noise(name: &str) -> RowNoise {
    match name.parse::<ecnp_core::NoiseKind>() {
        Ok(k) => RowNoise::Noise(k),
        Err(_) => RowNoise::Change(
            name.parse()
                .expect("a noise kind's or a seam change's name"),
        ),
    }
}

/// A smoke-preset result of `rows`, its seeds taken from them, with one paper value: the
/// baseline's 58.3 ± 1.1 at σ = 0.1.
pub fn result(rows: Vec<ResultRow>) -> ExperimentResult {
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort();
    seeds.dedup();
    ExperimentResult {
        init: "pytorch".into(),
        preset: "smoke".into(),
        preset_changes: vec!["epochs 30 → 1".into()],
        seeds,
        epochs: 1,
        train_images: 200,
        test_images: 200,
        normalization: ([0.5; 3], [0.2; 3]),
        device: "Cpu".into(),
        threads: 2,
        rows,
        paper: vec![PaperPoint {
            condition: "baseline".into(),
            depth: Some(2),
            norm: None,
            noise: "gaussian".into(),
            sigma: 0.1,
            retained: 58.3,
            std: Some(1.1),
        }],
        ..ExperimentResult::new("exp1", "E1", ecnp_core::results::TableKind::Seeds)
    }
}

/// A robot cell of 90 trials: `successes` verified grasps of `seam` under `noise` at `sigma` (the
/// rest of its fields placeholders).
pub fn robot_cell(noise: &str, sigma: f64, seam: &str, successes: u64) -> RobotCell {
    RobotCell {
        noise: noise.into(),
        sigma,
        seam: seam.into(),
        successes,
        trials: 90,
        per_run: vec![],
        placed: successes,
        mean_attempts: 1.0,
        wilson_lo: 0.0,
        wilson_hi: 1.0,
    }
}

/// An Experiment 5 result at `preset`: seeds 1, 2, 3 of `trials_per_run` trials, two grasp attempts,
/// the paper's E0, these cells and the paper's counts.
pub fn robot_result(
    preset: &str,
    trials_per_run: u64,
    cells: Vec<RobotCell>,
    paper: Vec<RobotPaperPoint>,
) -> RobotResult {
    RobotResult {
        experiment: "exp5".into(),
        schema: ecnp_core::results::SCHEMA,
        title: "Experiment 5".into(),
        preset: preset.into(),
        preset_changes: vec![],
        seeds: vec![1, 2, 3],
        trials_per_run,
        e0: 0.4264,
        p_clean: [0.5, 0.0, 0.42],
        max_attempts: 2,
        cells,
        paper,
        perception: vec![],
        pairs: vec![],
        workspace: None,
    }
}
