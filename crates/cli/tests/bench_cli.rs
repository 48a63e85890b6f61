//! `ecnp bench --json`: the record names the CPU and the huge-page setting libtorch allocated
//! under, which `ecnp` turns on unless the environment already decides it
//! (crates/vision/src/compute.rs), and carries the machine's GEMM limit beside each training
//! step's achieved rate and the memory format it computed in.

use std::process::Command;

/// The JSON object one short `ecnp bench` prints, with `THP_MEM_ALLOC_ENABLE` as given.
fn bench(huge_pages: Option<&str>, resnet_steps: &str, format: &str) -> serde_json::Value {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args([
        "bench",
        "--json",
        "--train-steps",
        "1",
        "--eval-batches",
        "1",
        "--resnet-steps",
        resnet_steps,
        "--threads",
        "1",
        "--device",
        "cpu",
    ]);
    c.args(["--memory-format", format]);
    match huge_pages {
        Some(v) => c.env("THP_MEM_ALLOC_ENABLE", v),
        None => c.env_remove("THP_MEM_ALLOC_ENABLE"),
    };
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn huge_pages_are_on_unless_the_environment_says_otherwise() {
    let on = bench(None, "1", "contiguous");
    assert_eq!(on["huge_pages"], "1", "{on}");
    assert_eq!(on["memory_format"], "contiguous", "{on}");
    // The CPU model the timings are bound to, as the training records name it.
    assert!(on["cpu"].as_str().is_some_and(|c| !c.is_empty()), "{on}");
    assert!(on["train_img_per_s"].as_f64().unwrap() > 0.0, "{on}");
    // The step's rate is its images/s times the counted 47.8 MFLOP an image (model/flops.rs).
    let f = |k: &str| on[k].as_f64().unwrap_or_else(|| panic!("{k} in {on}"));
    assert!(
        (f("train_gflops") / (f("train_img_per_s") * 47.80416e-3) - 1.0).abs() < 0.01,
        "{on}"
    );
    // A training step does less than dense GEMM's rate; a one-step timing may jitter past it, not
    // by 2× (the bound is the ceiling with room for that noise, not a speed goal: `make bench`).
    for k in ["train_gflops", "resnet_train_gflops"] {
        assert!(f(k) > 0.0 && f(k) < 2.0 * f("gemm_gflops"), "{k}: {on}");
    }
    // A user's own setting wins, and the record says so; a ResNet left out is null, not NaN.
    let off = bench(Some("0"), "0", "channels_last");
    assert_eq!(off["huge_pages"], "0");
    assert!(off["resnet_train_gflops"].is_null(), "{off}");
    // Channels-last is the same model computed by other kernels: the same counted FLOPs.
    assert_eq!(off["memory_format"], "channels_last", "{off}");
    let g = |k: &str| off[k].as_f64().unwrap_or_else(|| panic!("{k} in {off}"));
    assert!(
        (g("train_gflops") / (g("train_img_per_s") * 47.80416e-3) - 1.0).abs() < 0.01,
        "{off}"
    );
}

#[test]
fn levers_are_measured_beside_a_control_that_pulls_nothing() {
    let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args([
            "bench",
            "--levers",
            "--json",
            "--pairs",
            "1",
            "--train-steps",
            "1",
            "--eval-batches",
            "1",
            "--threads",
            "1",
            "--device",
            "cpu",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["levers"].as_array().unwrap_or_else(|| panic!("{v}"));
    let names: Vec<&str> = rows.iter().map(|r| r["lever"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "none (control)",
            "inplace-relu",
            "channels-last",
            "adam-in-place"
        ]
    );
    // Two copies of the same step stay identical; so do the levers that keep every bit
    // (channels-last may or may not, by the machine's kernels, so it is not asserted).
    for r in [&rows[0], &rows[1], &rows[3]] {
        assert_eq!(r["bit_identical"], true, "{r}");
    }
    for r in rows {
        let [median, lo, hi] = [0, 1, 2].map(|i| r["train_ratio"][i].as_f64().unwrap());
        assert!(lo > 0.0 && lo <= median && median <= hi, "{r}");
    }
    // A step's parts are all timed.
    for part in ["forward", "backward", "optimiser"] {
        assert!(v["step_ms"][part].as_f64().unwrap() > 0.0, "{v}");
    }
}

#[test]
fn the_sweep_refuses_a_thread_count_it_would_not_use() {
    // Once `--sweep --threads 0` started a sweep (its own threads) without a word.
    for t in ["0", "2"] {
        let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args(["bench", "--sweep", "--threads", t, "--device", "cpu"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(
            err.contains(&format!(
                "--threads {t}: --sweep compares one job of all the cores with one job per core, and sets the threads itself; leave --threads out"
            )),
            "{err}"
        );
    }
    // Elsewhere a zero thread count is named where it enters.
    let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["bench", "--json", "--threads", "0", "--device", "cpu"])
        .output()
        .unwrap();
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("--threads: must be at least 1, got 0"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
