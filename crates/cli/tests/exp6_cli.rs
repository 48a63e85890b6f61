//! Experiment 6 at the smoke preset, end to end (two seeds): the result's grid, the training-free
//! seam's budget equal to the calibration kept beside U, gains undone exactly by every seam that
//! rescales each sample, a second run that trains and measures nothing and writes the same bytes,
//! and two workers (`--jobs 2`, claiming seeds) that give the same bytes again.

use std::path::Path;
use std::process::Command;

use ecnp_core::results::ExperimentResult;

fn reproduce(data: &Path, out: &Path, jobs: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args([
            "reproduce",
            "exp6",
            "--preset",
            "smoke",
            "--seeds",
            "42,123",
            "--threads",
            "1",
            "--jobs",
            jobs,
            "--device",
            "cpu",
            "--out",
        ])
        .arg(out)
        .arg("--data-dir")
        .arg(data)
        .arg("--experiments-dir")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments"))
        .output()
        .unwrap()
}

#[test]
fn exp6_smoke_grid_calibration_gains_and_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let out = tmp.path().join("run");
    let first = reproduce(&data, &out, "1");
    let log = String::from_utf8_lossy(&first.stdout).to_string()
        + &String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{log}");
    let bytes = std::fs::read(out.join("results/exp6.json")).unwrap();
    let r: ExperimentResult = serde_json::from_slice(&bytes).unwrap();
    // 2 seeds × 7 seams × (4 gains + the fine-tuned U + 3 shifts × 5 severities + 5 σ × raw/SNR).
    assert_eq!(r.rows.len(), 2 * 7 * 30);
    assert_eq!(r.seeds, [42, 123]);
    assert!(
        r.preset_changes
            .iter()
            .any(|c| c.contains("seeds set by --seeds")),
        "{:?}",
        r.preset_changes
    );
    // Per seed, the training-free seam's E0 is the calibration measured on U's clean outputs.
    for seed in [42, 123] {
        let rows: Vec<_> = r
            .rows
            .iter()
            .filter(|x| x.seed == seed && x.condition.name() == "conservation_inference")
            .collect();
        let e0 = rows[0].e0.unwrap();
        assert!(rows.iter().all(|x| x.e0 == Some(e0)));
        let upstream = r.boundary_rms.keys().find(|k| {
            let c = ecnp_vision::seam::Calibration::load(
                &out.join("evals").join(format!("{k}.seam-calibration.json")),
            );
            c.is_ok_and(|c| c.mean_energy == e0)
        });
        assert!(
            upstream.is_some(),
            "seed {seed}: no calibration file with E0 = {e0}"
        );
    }
    // A power-of-two gain scales every energy exactly, so a seam that rescales each sample to a
    // fixed energy undoes it bit for bit: D∘U keeps every prediction.
    for seam in [
        "conservation",
        "conservation_inference",
        "rmsnorm",
        "l2fixed",
    ] {
        for x in r
            .rows
            .iter()
            .filter(|x| x.condition.name() == seam && x.noise.name() == "gain")
        {
            assert_eq!(
                x.accuracy, x.clean_accuracy,
                "{seam} at gain {} (seed {})",
                x.level, x.seed
            );
        }
    }
    let tables = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["tables", "--only", "exp6", "--results"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&tables.stdout);
    assert!(
        tables.status.success()
            && text.contains("Conservation at inference only")
            && text.contains("gain ×4"),
        "{text}"
    );
    // Everything is reused: nothing trained, nothing measured, the same result.
    let second = reproduce(&data, &out, "1");
    let log = String::from_utf8_lossy(&second.stdout).to_string()
        + &String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{log}");
    assert!(
        log.contains("] reuse ")
            && !log.contains("] train ")
            && !log.contains("cells measured")
            && !log.contains("changed seam signals"),
        "{log}"
    );
    assert_eq!(std::fs::read(out.join("results/exp6.json")).unwrap(), bytes);
    // Two workers claim the seeds and make them whole; the run only assembles, and the result
    // is the one-process run's, byte for byte.
    let parallel = tmp.path().join("parallel");
    let third = reproduce(&data, &parallel, "2");
    let log = String::from_utf8_lossy(&third.stdout).to_string()
        + &String::from_utf8_lossy(&third.stderr);
    assert!(third.status.success(), "{log}");
    // (Which worker takes which seed is a race; between them they make both.)
    let made: usize = log
        .lines()
        .filter(|l| l.starts_with('w') && l.contains(" done: made "))
        .map(|l| {
            l.split(" done: made ")
                .nth(1)
                .and_then(|t| t.split(',').next())
                .and_then(|n| n.parse::<usize>().ok())
                .unwrap()
        })
        .sum();
    assert_eq!(made, 2, "{log}");
    let assembled: Vec<&str> = log.lines().filter(|l| !l.starts_with('w')).collect();
    assert!(
        !assembled
            .iter()
            .any(|l| l.contains("] train ") || l.contains("cells measured")),
        "{log}"
    );
    assert_eq!(
        std::fs::read(parallel.join("results/exp6.json")).unwrap(),
        bytes
    );
}
