//! `ecnp bench --json`: the record names the huge-page setting libtorch allocated under, which
//! `ecnp` turns on unless the environment already decides it (crates/vision/src/compute.rs).

use std::process::Command;

/// The JSON object one short `ecnp bench` prints, with `THP_MEM_ALLOC_ENABLE` as given.
fn bench(huge_pages: Option<&str>) -> serde_json::Value {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args(["bench", "--json", "--train-steps", "1", "--eval-batches", "1", "--threads", "1", "--device", "cpu"]);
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
    let on = bench(None);
    assert_eq!(on["huge_pages"], "1", "{on}");
    assert!(on["train_img_per_s"].as_f64().unwrap() > 0.0, "{on}");
    // A user's own setting wins, and the record says so.
    assert_eq!(bench(Some("0"))["huge_pages"], "0");
}
