//! `ecnp verify` on a smoke run: the kept models give their numbers back, and a result value
//! moved by 1 pp or one flipped byte of a model's weights fails it, naming the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ecnp(args: &[&str], extra: &[&Path]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args(args);
    for p in extra {
        c.arg(p);
    }
    c.output().unwrap()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

#[test]
fn verify_passes_on_kept_models_and_names_a_tampered_value_or_weight() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let run = tmp.path().join("run");
    let experiments: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let o = ecnp(
        &[
            "reproduce",
            "exp1",
            "--preset",
            "smoke",
            "--seeds",
            "42",
            "--threads",
            "2",
            "--device",
            "cpu",
            "--out",
        ],
        &[
            &run,
            Path::new("--data-dir"),
            &data,
            Path::new("--experiments-dir"),
            &experiments,
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let verify = || {
        ecnp(
            &["verify", "--threads", "2", "--device", "cpu", "--results"],
            &[&run, Path::new("--data-dir"), &data],
        )
    };
    let o = verify();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("verify: every kept number checked (6 cells of 3 models) is given back here within rounding"), "{}", text(&o));

    // A kept value moved by 1 pp: the cell fails, naming the model and the results folder.
    let results = run.join("results/exp1.json");
    let original = std::fs::read(&results).unwrap();
    let mut v: serde_json::Value = serde_json::from_slice(&original).unwrap();
    let row = v["rows"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|r| r["sigma"] == 0.2)
        .unwrap();
    let key = row["model_key"].as_str().unwrap().to_string();
    row["accuracy"] = serde_json::json!(row["accuracy"].as_f64().unwrap() + 1.0);
    std::fs::write(&results, serde_json::to_vec(&v).unwrap()).unwrap();
    let o = verify();
    let out = text(&o);
    assert!(
        !o.status.success()
            && out.contains(&format!(
                "model {key} (exp1), gaussian σ = 0.2 at first boundary"
            )),
        "{out}"
    );
    assert!(
        out.contains("verify: 1 of the kept numbers or files do not check out")
            && out.contains("results"),
        "{out}"
    );
    std::fs::write(&results, &original).unwrap();

    // One flipped byte of a model's weights: its SHA-256 no longer matches, and the file is named.
    let weights = run.join("models").join(&key).join("model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&weights, &bytes).unwrap();
    let o = verify();
    let out = text(&o);
    assert!(
        !o.status.success()
            && out.contains(&weights.display().to_string())
            && out.contains("does not match"),
        "{out}"
    );
}
