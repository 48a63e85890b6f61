//! `ecnp reproduce` of Experiments 1–4, the theory and the controls at the smoke preset, end to
//! end: result files, table shapes, R(0) = 100, the checkpoints PyTorch can open, a second run that
//! reuses every model and writes the same bytes, and the controls (SNR scales, and a conservation
//! model evaluated as l2fixed). Killing and resuming is `faults.rs`'s (ten kill points) and
//! `jobs.rs`'s (a killed worker).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;

use ecnp_core::results::ExperimentResult;

/// The data folder: the real copy when configured, else a synthetic one in the official layout.
fn data_dir(tmp: &Path) -> PathBuf {
    ecnp_vision::data::synthetic::test_data_dir(tmp)
}

fn reproduce(data: &Path, out: &Path) -> Command {
    reproduce_exp("exp1,exp2,exp3", data, out)
}

fn reproduce_exp(which: &str, data: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args([
        "reproduce",
        which,
        "--preset",
        "smoke",
        "--threads",
        "2",
        "--device",
        "cpu",
        "--out",
    ])
    .arg(out)
    .arg("--data-dir")
    .arg(data)
    // The shipped experiment files, whatever the test's working directory.
    .arg("--experiments-dir")
    .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments"));
    c
}

fn result(out: &Path, exp: &str) -> ExperimentResult {
    let bytes = std::fs::read(out.join("results").join(format!("{exp}.json"))).unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

fn finished_models(out: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(out.join("models")) else {
        return vec![];
    };
    // A model being saved is a temporary folder that already holds its meta.json until it is
    // renamed: a run killed at that moment leaves it for the next run to remove, so it is not a
    // finished model.
    let saved = |p: &Path| {
        p.file_name().is_some_and(|n| {
            !n.to_string_lossy().contains(".tmp.") && !n.to_string_lossy().starts_with('.')
        })
    };
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| saved(p) && p.join("meta.json").is_file())
        .collect();
    v.sort();
    v
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn smoke_reproduce_of_exp1_to_4_the_theory_and_the_controls() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());

    // 1. An uninterrupted run.
    let full = tmp.path().join("full");
    let out = reproduce(&data, &full).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (exp, rows, sigmas) in [("exp1", 15 * 6, 6), ("exp2", 8 * 5, 5), ("exp3", 2 * 20, 5)] {
        let r = result(&full, exp);
        assert_eq!(r.rows.len(), rows, "{exp}");
        assert_eq!(r.preset, "smoke");
        assert!(
            r.preset_changes.iter().any(|c| c == "epochs 30 → 1"),
            "{:?}",
            r.preset_changes
        );
        let distinct: std::collections::BTreeSet<String> =
            r.rows.iter().map(|x| x.level.to_string()).collect();
        assert_eq!(distinct.len(), sigmas);
        for row in r.rows.iter().filter(|x| x.level == 0.0) {
            assert_eq!(row.retained, 100.0, "R(0) must be exactly 100: {row:?}");
            assert_eq!(row.accuracy, row.clean_accuracy);
        }
        let csv = std::fs::read_to_string(full.join("results").join(format!("{exp}.csv"))).unwrap();
        assert_eq!(csv.lines().count(), rows + 1);
    }
    // Exp 3's systematic-bias cells (σ > 0) are measured over 30 bias vectors each: draw 0 is the
    // row's own value and one of the 30, so (Samuelson's inequality) it lies within
    // sd·(n − 1)/√n of their mean.
    let e3 = result(&full, "exp3");
    let drawn: Vec<&ecnp_core::results::ResultRow> =
        e3.rows.iter().filter(|r| r.draws.is_some()).collect();
    assert_eq!(drawn.len(), 2 * 4, "2 models × 4 σ > 0");
    for r in &drawn {
        let d = r.draws.unwrap();
        assert!(
            r.noise.name() == "systematic_bias" && r.level > 0.0 && d.count == 30,
            "{r:?}"
        );
        let bound = d.sd * (d.count - 1) as f64 / (d.count as f64).sqrt();
        assert!(
            d.sd >= 0.0 && (r.retained - d.mean).abs() <= bound + 1e-9,
            "{r:?}"
        );
    }
    assert!(
        e3.rows
            .iter()
            .filter(|r| r.noise.name() != "systematic_bias" || r.level == 0.0)
            .all(|r| r.draws.is_none())
    );
    // Exp 3 reuses Exp 2's depth-3 models: 15 + 6 new = 21 models in all.
    assert_eq!(finished_models(&full).len(), 21);
    assert!(stdout.contains("[exp3 1/2] reuse"), "{stdout}");
    // Table 2: 6 σ rows; its header has both conditions' ours/paper columns and Welch's p.
    assert!(
        stdout.contains("│ σ   │ baseline (ours) │ baseline (paper) │ penalty (ours)"),
        "{stdout}"
    );
    assert!(stdout.contains("Welch p"));
    assert!(stdout.contains("│ 0.2 │"));
    assert!(stdout.contains("σ=0.1 conservation: ours (paper)"));
    assert!(stdout.contains("│ systematic_bias │"));

    // 2. The checkpoints open in PyTorch's safetensors, with BN running statistics included.
    let venv = std::env::var_os("VIRTUAL_ENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    let python = venv.join("bin/python");
    assert!(
        python.is_file(),
        "{} not found: run `make setup` (it creates the torch venv) or set VIRTUAL_ENV",
        python.display()
    );
    let weights = finished_models(&full)[0].join("model.safetensors");
    let out = Command::new(python)
        .args(["-c", "import sys; from safetensors.torch import load_file; d = load_file(sys.argv[1]); print(sorted(d)[0], len(d), tuple(d['module_a.conv1.weight'].shape))"])
        .arg(&weights)
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(s.contains("(32, 3, 3, 3)"), "{s}");

    // 3. A second run of the same selection reuses all 21 models, trains nothing, and writes the
    // same result bytes.
    let results_before: Vec<Vec<u8>> = ["exp1", "exp2", "exp3"]
        .iter()
        .map(|e| std::fs::read(full.join(format!("results/{e}.json"))).unwrap())
        .collect();
    let meta_before: Vec<SystemTime> = finished_models(&full)
        .iter()
        .map(|p| mtime(&p.join("meta.json")))
        .collect();
    let out = reproduce(&data, &full).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    // One line per job: Exp 1's 15, Exp 2's 8 and Exp 3's 2 (its models are Exp 2's).
    assert_eq!(
        stdout.matches("] reuse pipeline").count(),
        15 + 8 + 2,
        "{stdout}"
    );
    assert_eq!(stdout.matches(" train pipeline").count(), 0, "{stdout}");
    let meta_after: Vec<SystemTime> = finished_models(&full)
        .iter()
        .map(|p| mtime(&p.join("meta.json")))
        .collect();
    assert_eq!(meta_after, meta_before, "a model was saved again");
    let results_after: Vec<Vec<u8>> = ["exp1", "exp2", "exp3"]
        .iter()
        .map(|e| std::fs::read(full.join(format!("results/{e}.json"))).unwrap())
        .collect();
    assert!(
        results_after == results_before,
        "a rerun changed a result file"
    );

    // The theory on what is trained (Exp 1 and 2; the E0 sweep is not run here, so its other
    // budgets are left out): Eq. 1 must bound every sample of every baseline. The budget's
    // attenuation is strict only where E(x + ε) > E0, i.e. 2⟨x, ε⟩ > −E(ε): at d = E0 = 64 that
    // fails for about a third of the samples at σ = 0.1 (⟨x, ε⟩ has sd 8σ against E(ε) = 64σ²),
    // and for about 2% at σ = 0.5; on average the noise is always reduced.
    let out = reproduce_exp("theory", &data, &full).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("model(s) of e0 not trained") && !stdout.contains(" train pipeline"),
        "{stdout}"
    );
    let t: ecnp_core::results::TheoryResult =
        serde_json::from_slice(&std::fs::read(full.join("results/theory.json")).unwrap()).unwrap();
    // Conservation: Exp 1's 5 models and Exp 2's depths 3–5, × 5 σ; baselines: Exp 1's 5 at
    // depth 2 (2 boundaries) and Exp 2's depths 3–5 (3 + 4 + 5 boundaries), × 5 σ.
    assert_eq!(t.attenuation.len(), (5 + 3) * 5);
    assert_eq!(t.compounding.len(), (5 * 2 + 3 + 4 + 5) * 5);
    assert!(
        t.compounding.iter().all(|r| r.share_within == 1.0),
        "Eq. 1 is a bound"
    );
    assert!(
        t.attenuation
            .iter()
            .all(|r| r.conserved_energy < r.noise_energy),
        "{:?}",
        t.attenuation
    );
    assert!(
        t.attenuation
            .iter()
            .filter(|r| r.sigma >= 0.5)
            .all(|r| r.share_attenuated > 0.9),
        "{:?}",
        t.attenuation
    );
    assert!(
        t.attenuation
            .iter()
            .filter(|r| r.sigma == 0.1)
            .all(|r| r.share_attenuated < 0.9),
        "{:?}",
        t.attenuation
    );
    assert!(stdout.contains("Theorem 2.1 on trained models"), "{stdout}");

    // Experiment 4 (ResNet-18 with and without BN) at the smoke preset: 6 models × 6 σ × raw and
    // SNR-matched σ, every matched row carrying its model's three boundary RMS.
    let out = reproduce_exp("exp4", &data, &full).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r4 = result(&full, "exp4");
    assert_eq!(r4.rows.len(), 72);
    assert!(
        r4.rows
            .iter()
            .filter(|x| x.level == 0.0)
            .all(|x| x.retained == 100.0)
    );
    assert_eq!(
        r4.rows
            .iter()
            .filter(|x| x.norm == Some(ecnp_core::arch::Norm::None))
            .count(),
        36
    );
    assert!(
        r4.rows
            .iter()
            .all(|x| x.snr_matched == x.snr_scale.as_ref().is_some_and(|s| s.len() == 3))
    );
    assert!(
        stdout.contains("feature scale: raw-σ retention measured and predicted from the clean RMS"),
        "{stdout}"
    );
    assert!(
        stdout.contains("without BatchNorm — retained %") && stdout.contains("clean acc % (paper)"),
        "{stdout}"
    );
    assert!(
        r4.preset_changes
            .iter()
            .any(|c| c.starts_with("ResNet width ×1 → ×0.125")),
        "{:?}",
        r4.preset_changes
    );

    // The controls on Exp 1's grid: 30 models (10 shared with Exp 1) × 6 σ × raw/SNR-matched.
    let out = reproduce_exp("controls", &data, &full).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(stdout.matches("] reuse pipeline").count(), 10, "{stdout}");
    let rc = result(&full, "controls");
    assert_eq!(rc.rows.len(), 30 * 6 * 2);
    for row in &rc.rows {
        assert_eq!(row.snr_matched, row.snr_scale.is_some(), "{row:?}");
        if let Some(scale) = &row.snr_scale {
            // Depth 2 has two boundaries. Conservation (E0 = 64 = d) and rmsnorm put every sample
            // at per-dimension RMS 1 there, so their SNR-matched σ is the raw σ.
            assert_eq!(scale.len(), 2, "{row:?}");
            for s in scale {
                if ["conservation", "l2fixed", "rmsnorm"].contains(&row.condition.name()) {
                    assert!((s - 1.0).abs() < 1e-4, "{row:?}");
                } else {
                    assert!(*s > 0.0 && s.is_finite(), "{row:?}");
                }
            }
        }
    }
    // The controls have no paper values: their seed tables carry no "(paper)" columns.
    assert!(
        stdout.lines().any(|l| l.contains("│ σ ")
            && l.contains("│ layernorm_affine ")
            && !l.contains("(paper)")),
        "{stdout}"
    );
    assert!(stdout.contains("gaussian (SNR-matched)"), "{stdout}");

    // The smoke preset's models are near chance: the claims may not call anything reproduced
    // (Exp 1–4 and the controls are run by now).
    let results: std::collections::BTreeMap<String, ecnp_report::AnyResult> =
        ecnp_report::read_results(&full)
            .unwrap()
            .into_iter()
            .map(|r| (r.id().to_string(), r))
            .collect();
    let judged = ecnp_report::claims::claims(&ecnp_report::claims::ClaimsFile::builtin(), &results);
    // Exp 4's own claims ("Exp 4: …"; exp4_seeds' "Exp 4 at seeds …" are not run here).
    assert!(
        judged
            .iter()
            .filter(|c| c.text.starts_with("Exp 4:"))
            .all(|c| c.verdict != ecnp_report::claims::Verdict::NotRun)
    );
    for c in &judged {
        assert!(
            c.verdict != ecnp_report::claims::Verdict::Reproduced,
            "smoke results reproduce a claim: {c:?}"
        );
    }

    // `ecnp eval --condition`: a conservation model run as l2fixed (and as rmsnorm, E0 = d) computes
    // the same function, so every accuracy agrees with its own condition's, noise draws included.
    let cons = rc
        .rows
        .iter()
        .find(|x| x.condition.name() == "conservation")
        .unwrap()
        .model_key
        .clone();
    let eval = |extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args([
                "eval",
                "--threads",
                "2",
                "--device",
                "cpu",
                "--sigmas",
                "0.2,1",
                "--test-per-class",
                "20",
                "--model",
                &cons,
                "--out",
            ])
            .arg(&full)
            .arg("--data-dir")
            .arg(&data)
            .args(extra)
            .output()
            .unwrap();
        let s = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{s}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Drop the header line, which names the condition.
        s.lines().skip(1).collect::<Vec<_>>().join("\n")
    };
    let own = eval(&[]);
    assert_eq!(own.lines().count(), 4, "{own}");
    assert_eq!(eval(&["--condition", "l2fixed"]), own);
    assert_eq!(eval(&["--condition", "rmsnorm"]), own);
    // A budget that is no number, or one without the condition it is for, is refused where it
    // enters (once it ran the conservation model with NaN features and printed a finite score).
    for (extra, why) in [
        (
            vec!["--condition", "conservation", "--e0", "nan"],
            "--e0 NaN: a budget must be finite and > 0",
        ),
        (vec!["--e0", "8"], "--condition"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args([
                "eval",
                "--threads",
                "1",
                "--device",
                "cpu",
                "--test-per-class",
                "2",
                "--model",
                &cons,
                "--out",
            ])
            .arg(&full)
            .arg("--data-dir")
            .arg(&data)
            .args(&extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(why),
            "{extra:?}: {err}"
        );
    }

    // No temporary folders are left behind.
    let leftovers: Vec<_> = std::fs::read_dir(full.join("models"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp."))
        .collect();
    assert!(leftovers.is_empty(), "stray temporaries: {leftovers:?}");
}

/// Experiment 8 at the smoke preset (a narrow transformer, one epoch): every model of the grid
/// (two norms × baseline, conservation and per-token conservation × three seeds) trained and
/// evaluated at every block boundary, raw and SNR-matched.
#[test]
fn smoke_reproduce_of_experiment_8_the_transformer() {
    use ecnp_core::arch::{ArchKind, Norm};
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let out_dir = tmp.path().join("exp8");
    let out = reproduce_exp("exp8", &data, &out_dir).output().unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r = result(&out_dir, "exp8");
    // 18 models × 6 σ × raw and SNR-matched.
    assert_eq!(r.rows.len(), 18 * 6 * 2);
    assert!(
        r.preset_changes
            .iter()
            .any(|c| c == "transformer width 128 → 32, depth 6 → 2, heads 4 → 2"),
        "{:?}",
        r.preset_changes
    );
    let cells: std::collections::BTreeSet<(String, Option<Norm>)> = r
        .rows
        .iter()
        .map(|x| (x.condition.name().to_string(), x.norm))
        .collect();
    assert_eq!(cells.len(), 6, "{cells:?}");
    for row in &r.rows {
        assert_eq!(row.arch, Some(ArchKind::Vit));
        assert!(
            row.retained.is_finite() && row.clean_accuracy > 0.0,
            "{row:?}"
        );
        if row.level == 0.0 {
            assert_eq!(row.retained, 100.0, "R(0) must be exactly 100: {row:?}");
        }
        // An SNR-matched cell scales σ at each of the 3 boundaries (the embedding and 2 blocks).
        assert_eq!(
            row.snr_scale.as_ref().map(Vec::len),
            row.snr_matched.then_some(3),
            "{row:?}"
        );
    }
}

/// Experiment 8's modular case at the smoke preset (one seed): the transformer split at its seam,
/// U and U′ whole transformers of the first blocks, every D the remaining blocks behind the seam;
/// every seam condition × every change measured, and a power-of-two gain undone bit for bit by
/// every seam that rescales each sample (or each token) to a fixed energy.
#[test]
fn smoke_reproduce_of_experiment_8_modular() {
    use ecnp_core::arch::ArchKind;
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let out_dir = tmp.path().join("exp8_modular");
    let out = reproduce_exp("exp8_modular", &data, &out_dir)
        .args(["--seeds", "42", "--jobs", "1"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r = result(&out_dir, "exp8_modular");
    // 5 seams × (4 gains + U′ + 3 shifts × 5 severities + 5 σ × raw and SNR-matched).
    assert_eq!(r.rows.len(), 5 * 30);
    assert!(
        r.preset_changes
            .iter()
            .any(|c| c == "transformer width 128 → 32, depth 3 → 2, heads 4 → 2"),
        "{:?}",
        r.preset_changes
    );
    // U's calibration is measured on its residual stream: 65 tokens of width 32 per sample.
    let (ukey, _) = r.boundary_rms.iter().next().unwrap();
    let cal = ecnp_vision::seam::Calibration::load(
        &out_dir
            .join("evals")
            .join(format!("{ukey}.seam-calibration.json")),
    )
    .unwrap();
    assert_eq!(cal.slots, 65 * 32);
    for row in &r.rows {
        assert_eq!(
            (row.arch, row.depth),
            (Some(ArchKind::VitDownstream), Some(3)),
            "{row:?}"
        );
        assert!(row.retained.is_finite(), "{row:?}");
        if matches!(
            row.condition.name(),
            "conservation" | "conservation_token" | "conservation_inference"
        ) && row.noise.name() == "gain"
        {
            assert_eq!(row.accuracy, row.clean_accuracy, "{row:?}");
        }
    }
}
