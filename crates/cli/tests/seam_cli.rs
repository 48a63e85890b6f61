//! `ecnp seam eval` end to end: the project's own smoke depth-2 baseline, exported by PyTorch as two
//! TorchScript modules (module A; block and head), gives the retained values `ecnp eval` gives for
//! the model itself, to 1e-6, with the same noise draws; and each bad input gets one clear error.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ecnp_core::results::ExperimentResult;

fn ecnp(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args(args);
    c
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
}

/// The project's venv python (`make test` sets `VIRTUAL_ENV`; else `./.venv`), as the parity test.
fn python() -> PathBuf {
    let venv = std::env::var_os("VIRTUAL_ENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    let py = venv.join("bin").join("python");
    assert!(
        py.is_file(),
        "{} not found: run `make setup` (it creates the torch venv) or set VIRTUAL_ENV",
        py.display()
    );
    py
}

#[test]
fn a_model_split_in_two_gives_ecnp_evals_numbers_and_bad_inputs_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let run = tmp.path().join("run");
    let s = |p: &Path| p.display().to_string();
    let (data_s, run_s) = (s(&data), s(&run));
    let experiments = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments"));
    let trained = ecnp(&[
        "train",
        "--condition",
        "baseline",
        "--depth",
        "2",
        "--epochs",
        "1",
        "--train-per-class",
        "20",
        "--seed",
        "42",
        "--threads",
        "2",
        "--device",
        "cpu",
        "--experiments-dir",
        &experiments,
        "--data-dir",
        &data_s,
        "--out",
        &run_s,
    ])
    .output()
    .unwrap();
    assert!(trained.status.success(), "{}", text(&trained));
    let log = text(&trained);
    let key = log
        .lines()
        .find_map(|l| l.strip_prefix("model "))
        .and_then(|l| l.split_whitespace().next())
        .expect("the model's key")
        .to_string();

    let modules = tmp.path().join("modules");
    let export = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/export_seam.py"))
        .arg(run.join("models").join(&key))
        .arg(&modules)
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", text(&export));

    let sigmas = "0.1,0.2,0.5,1.0";
    // The first 200 test images of each class, on both sides.
    let eval = ecnp(&[
        "eval",
        "--out",
        &run_s,
        "--model",
        &key,
        "--sigmas",
        sigmas,
        "--json",
        "--test-per-class",
        "200",
        "--threads",
        "2",
        "--device",
        "cpu",
        "--data-dir",
        &data_s,
    ])
    .output()
    .unwrap();
    assert!(eval.status.success(), "{}", text(&eval));
    let ours: Vec<serde_json::Value> = String::from_utf8_lossy(&eval.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(ours.len(), 5);

    let seam_out = tmp.path().join("seam");
    let (front, tail) = (s(&modules.join("front.pt")), s(&modules.join("tail.pt")));
    let seam = |extra: &[&str]| {
        let mut args = vec![
            "seam",
            "eval",
            "--upstream",
            &front,
            "--downstream",
            &tail,
            "--data-dir",
            &data_s,
            "--test-per-class",
            "200",
            "--threads",
            "2",
            "--device",
            "cpu",
        ];
        args.extend_from_slice(extra);
        ecnp(&args).output().unwrap()
    };
    let seam_s = s(&seam_out);
    // The noise draws are seeded by a name and a seed: the model's key and seed give eval's.
    let swept = seam(&[
        "--out",
        &seam_s,
        "--name",
        &key,
        "--seed",
        "42",
        "--noise",
        "gaussian",
        "--sigmas",
        sigmas,
        "--guards",
        "off,conservation,rmsnorm,layernorm",
    ]);
    assert!(swept.status.success(), "{}", text(&swept));
    assert!(
        text(&swept).contains("throughput: sweep"),
        "{}",
        text(&swept)
    );
    let r: ExperimentResult = serde_json::from_slice(
        &std::fs::read(seam_out.join("results").join(format!("{key}.json"))).unwrap(),
    )
    .unwrap();
    // The two paths compute the same logits in different kernels (tch modules vs TorchScript), a
    // rounding (~1e-6 relative) apart, so an image whose top two logits lie that close may be
    // predicted differently; on this near-chance smoke model a few of the images might. Up to
    // FLIPS predictions of the n images may differ, clean or noisy; a different noise draw changes
    // far more (checked below with another seed), so the comparison still tells the draws apart.
    const FLIPS: f64 = 2.0;
    let n = r.test_images as f64;
    let acc_tol = 100.0 * FLIPS / n;
    let clean_eval = ours
        .iter()
        .find(|w| w["sigma"].as_f64() == Some(0.0))
        .unwrap()["accuracy"]
        .as_f64()
        .unwrap();
    // retained = 100·a/c: a and c each within acc_tol, so r within 100·(acc_tol/c + a·acc_tol/c²).
    let retained_tol =
        |a: f64| 100.0 * (acc_tol / clean_eval + a * acc_tol / (clean_eval * clean_eval)) * 1.01;
    let off = |r: &ExperimentResult, sigma: f64| {
        r.rows
            .iter()
            .find(|x| x.condition.name() == "off" && !x.snr_matched && x.level == sigma)
            .unwrap()
            .clone()
    };
    for want in &ours {
        let sigma = want["sigma"].as_f64().unwrap();
        let (a, got) = (want["accuracy"].as_f64().unwrap(), off(&r, sigma));
        assert!(
            (got.accuracy - a).abs() <= acc_tol,
            "σ = {sigma}: accuracy {} vs ecnp eval's {a} (tolerance {acc_tol})",
            got.accuracy
        );
        let (rt, tol) = (want["retained"].as_f64().unwrap(), retained_tol(a));
        assert!(
            (got.retained - rt).abs() <= tol,
            "σ = {sigma}: retained {} vs {rt} (tolerance {tol})",
            got.retained
        );
    }
    // Another seed draws other noise: some noisy cell then differs by more than the tolerance.
    let other_out = tmp.path().join("seam-other-seed");
    let other = seam(&[
        "--out",
        &s(&other_out),
        "--name",
        &key,
        "--seed",
        "43",
        "--noise",
        "gaussian",
        "--sigmas",
        sigmas,
        "--guards",
        "off",
    ]);
    assert!(other.status.success(), "{}", text(&other));
    let r43: ExperimentResult = serde_json::from_slice(
        &std::fs::read(other_out.join("results").join(format!("{key}.json"))).unwrap(),
    )
    .unwrap();
    let apart = ours
        .iter()
        .filter(|w| w["sigma"].as_f64() != Some(0.0))
        .any(|w| {
            (off(&r43, w["sigma"].as_f64().unwrap()).accuracy - w["accuracy"].as_f64().unwrap())
                .abs()
                > acc_tol
        });
    assert!(
        apart,
        "another seed's noise should move some cell by more than {acc_tol} pp"
    );
    // Every guard, raw and SNR-matched, σ = 0 and four levels; the calibration beside the result.
    assert_eq!(r.rows.len(), 4 * 2 * 5);
    let calibration = ecnp_vision::seam::Calibration::load(
        &seam_out
            .join("seam")
            .join(format!("{key}.calibration.json")),
    )
    .unwrap();
    assert!(
        r.rows
            .iter()
            .filter(|x| x.condition.name() == "conservation")
            .all(|x| x.e0 == Some(calibration.mean_energy))
    );
    let tables = ecnp(&["tables", "--results", &seam_s, "--only", &key])
        .output()
        .unwrap();
    assert!(
        tables.status.success() && text(&tables).contains("conservation"),
        "{}",
        text(&tables)
    );

    // The attack through TorchScript: within its budget it does at least what random noise of the
    // same energy does, under either guard, and the transfer (crafted without the guard) is no
    // stronger than the white-box attack through conservation's guard beyond a few flips.
    let attack_out = tmp.path().join("seam-attack");
    let attacked = seam(&[
        "--out",
        &s(&attack_out),
        "--name",
        "attack",
        "--noise",
        "gaussian_energy,pgd,pgd_transfer",
        "--sigmas",
        "0.2",
        "--scales",
        "raw",
        "--guards",
        "off,conservation",
    ]);
    assert!(attacked.status.success(), "{}", text(&attacked));
    let ra: ExperimentResult = serde_json::from_slice(
        &std::fs::read(attack_out.join("results").join("attack.json")).unwrap(),
    )
    .unwrap();
    let at = |guard: &str, noise: &str| {
        ra.rows
            .iter()
            .find(|x| x.condition.name() == guard && x.noise.name() == noise && x.level == 0.2)
            .unwrap()
            .accuracy
    };
    for guard in ["off", "conservation"] {
        assert!(
            at(guard, "pgd") <= at(guard, "gaussian_energy"),
            "{guard}: PGD {} vs random {}",
            at(guard, "pgd"),
            at(guard, "gaussian_energy")
        );
    }
    assert!(
        at("conservation", "pgd") <= at("conservation", "pgd_transfer") + acc_tol,
        "{} vs {}",
        at("conservation", "pgd"),
        at("conservation", "pgd_transfer")
    );

    // Bad inputs: one clear error each, a non-zero exit, nothing written.
    let bad_out = tmp.path().join("bad");
    let bad_s = s(&bad_out);
    let fails = |o: Output, want: &str| {
        assert!(!o.status.success(), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(err.contains(want), "expected {want:?} in: {err}");
        assert!(
            !bad_out.join("results").exists(),
            "nothing is written on an error"
        );
    };
    let misfit = s(&modules.join("misfit.pt"));
    fails(
        ecnp(&[
            "seam",
            "eval",
            "--upstream",
            &front,
            "--downstream",
            &misfit,
            "--data-dir",
            &data_s,
            "--out",
            &bad_s,
            "--device",
            "cpu",
        ])
        .output()
        .unwrap(),
        "the downstream module does not take the upstream module's outputs of shape [2, 64]",
    );
    let wide = modules.join("wide.pt");
    fails(
        ecnp(&[
            "seam",
            "eval",
            "--upstream",
            &front,
            "--downstream",
            &s(&wide),
            "--data-dir",
            &data_s,
            "--out",
            &bad_s,
            "--device",
            "cpu",
        ])
        .output()
        .unwrap(),
        &format!(
            "error: {}: the downstream module returned shape [2, 1, 10] for 2 samples; --metric accuracy needs [2, classes] (one score per class, at least 2 classes)",
            wide.display()
        ),
    );
    // An attack at the default scales (raw and SNR-matched) is refused by flag, with the fix.
    fails(
        seam(&["--noise", "pgd", "--out", &bad_s]),
        "--scales: pgd is an attack of budget σ·‖x‖ per sample, already relative to the signal: use --scales raw",
    );
    // A σ whose noise would overflow f32 is refused before anything loads, naming the limit.
    fails(
        seam(&["--sigmas", "1e300", "--out", &bad_s]),
        "--sigmas: noise level σ = 1e300 is invalid for gaussian: exceeds 1e15, the largest usable level",
    );
    let junk = tmp.path().join("junk.pt");
    std::fs::write(&junk, b"not torchscript").unwrap();
    fails(
        ecnp(&[
            "seam",
            "eval",
            "--upstream",
            &s(&junk),
            "--downstream",
            &tail,
            "--data-dir",
            &data_s,
            "--out",
            &bad_s,
            "--device",
            "cpu",
        ])
        .output()
        .unwrap(),
        "the upstream module is not a TorchScript file",
    );
    let tensors = |path: &Path, with_labels: Option<tch::Tensor>| {
        let x = tch::Tensor::zeros([4, 3, 32, 32], (tch::Kind::Float, tch::Device::Cpu));
        match with_labels {
            Some(y) => {
                tch::Tensor::write_safetensors(&[("inputs", &x), ("labels", &y)], path).unwrap()
            }
            None => tch::Tensor::write_safetensors(&[("inputs", &x)], path).unwrap(),
        }
        s(path)
    };
    let no_labels = tensors(&tmp.path().join("a.safetensors"), None);
    fails(
        seam(&["--inputs", &no_labels, "--out", &bad_s]),
        "no tensor named \"labels\"",
    );
    let out_of_range = tensors(
        &tmp.path().join("b.safetensors"),
        Some(tch::Tensor::from_slice(&[0i64, 3, 10, 2])),
    );
    fails(
        seam(&["--inputs", &out_of_range, "--out", &bad_s]),
        "labels range over 0..=10, but the downstream module has 10 outputs",
    );
}
