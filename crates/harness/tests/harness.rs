//! The orchestration without the binary: a smoke run of Experiment 1 through [`ecnp_harness::reproduce`],
//! run again to show it reuses everything, and requests that must fail before anything is written.

use std::path::{Path, PathBuf};

use ecnp_core::Preset;
use ecnp_harness::{HarnessError, Request, reproduce};
use ecnp_report::AnyResult;
use ecnp_vision::compute::{Compute, DeviceChoice};

/// The data folder: the real copy when configured, else a synthetic one in the official layout.
fn data_dir(tmp: &Path) -> PathBuf {
    ecnp_vision::data::synthetic::test_data_dir(tmp)
}

fn request(selection: &str, data: &Path, out: &Path) -> Request {
    Request {
        selection: selection.parse().unwrap(),
        preset: Preset::Smoke,
        out: out.to_path_buf(),
        experiments_dir: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments")),
        seeds: None,
        data_dir: Some(data.to_path_buf()),
        model_dir: None,
        compute: Compute {
            device: DeviceChoice::Cpu,
            threads: Some(2),
        },
        jobs: 1,
        worker_exe: None,
        overrides: Default::default(),
    }
}

fn run(req: &Request) -> (Result<ecnp_harness::Outcome, HarnessError>, Vec<String>) {
    let mut lines = vec![];
    let outcome = reproduce(req, &mut |l: &str| lines.push(l.to_string()));
    (outcome, lines)
}

#[test]
fn a_smoke_run_of_exp1_then_a_run_that_reuses_it() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let out = tmp.path().join("run");
    let req = Request {
        seeds: Some(vec![42, 123]),
        ..request("exp1", &data, &out)
    };
    let (first, lines) = run(&req);
    let first = first.unwrap();
    assert!(first.report.is_none(), "only `all` builds the report");
    let [AnyResult::Vision(r)] = first.results.as_slice() else {
        panic!("{:?}", first.results)
    };
    // 3 conditions × 2 seeds (set by the request) × 6 σ; the request's seeds are a stated change.
    assert_eq!(r.rows.len(), 3 * 2 * 6);
    assert_eq!(
        (r.experiment.as_str(), r.preset.as_str(), r.seeds.as_slice()),
        ("exp1", "smoke", [42, 123].as_slice())
    );
    assert!(
        r.preset_changes
            .contains(&"seeds set by --seeds to [42, 123]".to_string()),
        "{:?}",
        r.preset_changes
    );
    assert!(
        r.rows
            .iter()
            .filter(|x| x.level == 0.0)
            .all(|x| x.retained == 100.0)
    );
    assert!(
        lines[0].starts_with("ecnp reproduce exp1 · preset smoke · data "),
        "{lines:?}"
    );
    assert_eq!(
        lines
            .iter()
            .filter(|l| l.contains("] train pipeline"))
            .count(),
        6,
        "{lines:?}"
    );
    assert!(
        lines[1].starts_with("plan: 6 models, 0 already trained, 6 to train (≈ "),
        "{lines:?}"
    );
    assert!(
        lines.iter().any(|l| l.contains("│ σ   │ baseline (ours)")),
        "the tables go to the same sink"
    );
    assert_eq!(
        lines.last().unwrap(),
        &format!("results written to {}", out.join("results").display())
    );
    let on_disk = ecnp_report::read_results(&out).unwrap();
    assert_eq!(on_disk.len(), 1);

    // Again: nothing is trained or evaluated, and the result is the same, bit for bit.
    let (second, lines) = run(&req);
    let second = second.unwrap();
    assert_eq!(
        lines
            .iter()
            .filter(|l| l.contains("] reuse pipeline"))
            .count(),
        6,
        "{lines:?}"
    );
    assert!(
        lines[1].starts_with("plan: 6 models, 6 already trained, 0 to train (≈ 0 s"),
        "{lines:?}"
    );
    assert!(
        !lines
            .iter()
            .any(|l| l.contains("] train ") || l.contains("evaluated")),
        "{lines:?}"
    );
    let (AnyResult::Vision(a), AnyResult::Vision(b)) = (&first.results[0], &second.results[0])
    else {
        panic!()
    };
    assert_eq!(a, b);
}

#[test]
fn bad_requests_fail_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let out = tmp.path().join("never");
    let err = |req: &Request| {
        let (r, lines) = run(req);
        assert!(lines.is_empty(), "{lines:?}");
        assert!(!out.exists(), "{} was created", out.display());
        r.unwrap_err().to_string()
    };
    // An unknown id cannot make a request: the selection is parsed where the request is made.
    let e = "exp1,exp9"
        .parse::<ecnp_core::registry::Selection>()
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("unknown experiment 'exp9' (expected one of: exp1, exp2,"),
        "{e}"
    );
    let e = err(&Request {
        seeds: Some(vec![]),
        ..request("exp1", &data, &out)
    });
    assert_eq!(e, "--seeds needs at least one seed");
    // A file without the preset asked for: the same error for every engine, before any training.
    let dir = tmp.path().join("experiments");
    std::fs::create_dir_all(&dir).unwrap();
    let exp2 = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/exp2.toml"),
    )
    .unwrap();
    let cut = exp2
        .find("[presets.smoke]")
        .expect("exp2 has a smoke preset");
    let rest = &exp2[cut + "[presets.smoke]".len()..];
    let next = rest
        .find("\n[")
        .map_or(exp2.len(), |i| cut + "[presets.smoke]".len() + i);
    std::fs::write(
        dir.join("exp2.toml"),
        format!("{}{}", &exp2[..cut], &exp2[next..]),
    )
    .unwrap();
    let e = err(&Request {
        experiments_dir: Some(dir),
        ..request("exp1,exp2", &data, &out)
    });
    assert!(
        e.contains("experiment exp2 defines no 'smoke' preset"),
        "{e}"
    );

    // A folder whose exp2 result came from another spec: refused before exp1 (or anything) trains.
    let taken = tmp.path().join("taken");
    std::fs::create_dir_all(taken.join("results")).unwrap();
    let other = serde_json::json!({
        "experiment": "exp2", "title": "t", "table": "depth", "preset": "smoke", "preset_changes": [], "seeds": [42], "epochs": 1,
        "train_images": 1, "test_images": 1, "normalization": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], "device": "Cpu", "threads": 1,
        "rows": [], "paper": [], "spec_key": "0000000000000000"
    });
    std::fs::write(
        taken.join("results/exp2.json"),
        serde_json::to_vec(&other).unwrap(),
    )
    .unwrap();
    let (r, _) = run(&request("exp1,exp2", &data, &taken));
    let e = r.unwrap_err().to_string();
    assert!(
        e.contains("results/exp2.json: made by a different exp2 spec (key 0000000000000000"),
        "{e}"
    );
    assert!(
        !taken.join("models").exists(),
        "a model was trained before the slot was checked"
    );
}
