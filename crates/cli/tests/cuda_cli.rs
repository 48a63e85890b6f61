//! Experiment 4 on a CUDA GPU, end to end at the smoke preset: what a user must see before trusting
//! `ecnp reproduce exp4 --preset paper --device cuda` (full width, the paper's protocol) with hours
//! of a GPU. Runs only where libtorch sees a GPU; elsewhere it is a named skip, under CI too (a GPU
//! is no CI prerequisite), unless `ECNP_REQUIRE_CUDA=1` says this machine has one.

use std::path::Path;
use std::process::Command;

use ecnp_core::results::ExperimentResult;

fn ecnp(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn exp4_trains_on_cuda_and_its_models_score_alike_on_the_cpu() {
    if !tch::Cuda::is_available() {
        ecnp_testkit::optional_hardware(
            "ECNP_REQUIRE_CUDA",
            "libtorch sees no CUDA GPU on this machine",
        );
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let out = tmp.path().join("cuda");
    let experiments = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let (data_s, out_s, exp_s) = (
        data.to_str().unwrap(),
        out.to_str().unwrap(),
        experiments.to_str().unwrap(),
    );
    let o = ecnp(&[
        "reproduce",
        "exp4",
        "--preset",
        "smoke",
        "--device",
        "cuda",
        "--out",
        out_s,
        "--data-dir",
        data_s,
        "--experiments-dir",
        exp_s,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: ExperimentResult =
        serde_json::from_slice(&std::fs::read(out.join("results/exp4.json")).unwrap()).unwrap();
    assert!(
        r.device.starts_with("Cuda"),
        "the result names the device it ran on: {}",
        r.device
    );
    assert_eq!(
        r.rows.iter().filter(|x| !x.snr_matched).count(),
        6 * 6,
        "six models × six σ at raw σ"
    );
    assert!(
        r.rows
            .iter()
            .all(|x| x.retained.is_finite() && x.accuracy >= 0.0 && x.accuracy <= 100.0)
    );
    // Each model, trained on the GPU, evaluated again on the CPU: the same function, so the same
    // clean predictions but where the two devices' reductions (other orders, other kernels)
    // reorder two logits within their rounding (~1e-6 relative). On 100 test images that is at
    // most a flip or two; 2 images is 2 pp.
    for key in r
        .rows
        .iter()
        .map(|x| x.model_key.clone())
        .collect::<std::collections::BTreeSet<_>>()
    {
        let o = ecnp(&[
            "eval",
            "--out",
            out_s,
            "--model",
            &key,
            "--sigmas",
            "0.1",
            "--device",
            "cpu",
            "--threads",
            "1",
            "--json",
            "--data-dir",
            data_s,
            "--test-per-class",
            "10",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let first: serde_json::Value =
            serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().next().unwrap())
                .unwrap();
        assert_eq!(
            first["sigma"].as_f64(),
            Some(0.0),
            "the clean line comes first"
        );
        let cpu = first["accuracy"].as_f64().unwrap();
        let gpu = r
            .rows
            .iter()
            .find(|x| x.model_key == key)
            .unwrap()
            .clean_accuracy;
        assert!(
            (cpu - gpu).abs() <= 2.0,
            "model {key}: clean {gpu} % on the GPU, {cpu} % on the CPU"
        );
    }
}
