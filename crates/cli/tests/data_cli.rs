//! `ecnp data check` end to end: the real copy when one is configured, and every kind of bad input
//! on synthetic files, checking the exit code and the one-line error.

use std::path::Path;
use std::process::Command;

use ecnp_vision::data::synthetic;

fn ecnp(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(args)
        .env_remove("ECNP_DATA_DIR")
        .output()
        .expect("run ecnp");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn check_real_copy_when_configured() {
    let Some(dir) = ecnp_testkit::env_dir(
        "ECNP_DATA_DIR",
        "the real CIFAR-10 folder (cifar-10-batches-bin)",
    ) else {
        return;
    };
    let (code, out, err) = ecnp(&["data", "check", "--data-dir", dir.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("train     50000  5000 5000 5000 5000 5000 5000 5000 5000 5000 5000"),
        "{out}"
    );
    assert!(
        out.contains("test      10000  1000 1000 1000 1000 1000 1000 1000 1000 1000 1000"),
        "{out}"
    );
    // Channel means of the training split ≈ 0.49, 0.48, 0.45.
    for (line, lo, hi) in [
        ("R ", 0.485, 0.497),
        ("G ", 0.476, 0.488),
        ("B ", 0.440, 0.452),
    ] {
        let l = out.lines().find(|l| l.starts_with(line)).unwrap();
        let mean: f64 = l.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(mean > lo && mean < hi, "{l}");
    }
}

#[test]
fn bad_inputs_give_one_clear_error_and_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cifar");
    synthetic::write_dir(&dir, 1).unwrap();
    let d = dir.to_str().unwrap();

    let (code, out, _) = ecnp(&["data", "check", "--data-dir", d]);
    assert_eq!(code, 0);
    assert!(out.contains("train     50000"), "{out}");

    // A truncated data_batch_3.bin.
    let b3 = dir.join("data_batch_3.bin");
    let full = std::fs::read(&b3).unwrap();
    std::fs::write(&b3, &full[..1_000_000]).unwrap();
    let (code, _, err) = ecnp(&["data", "check", "--data-dir", d]);
    assert_eq!(code, 1);
    assert_eq!(
        err.trim(),
        format!(
            "error: {}: expected 30730000 bytes (10,000 records of 3,073 bytes), found 1000000; \
             the file is truncated or not CIFAR-10 binary",
            b3.display()
        )
    );

    // A label above 9.
    let mut bad = full.clone();
    bad[5 * 3073] = 200;
    std::fs::write(&b3, &bad).unwrap();
    let (code, _, err) = ecnp(&["data", "check", "--data-dir", d]);
    assert_eq!(code, 1);
    assert!(
        err.contains("data_batch_3.bin: record 5 has label 200, expected 0..=9"),
        "{err}"
    );

    // A missing file.
    std::fs::remove_file(&b3).unwrap();
    let (code, _, err) = ecnp(&["data", "check", "--data-dir", d]);
    assert_eq!(code, 1);
    assert!(err.contains("data_batch_3.bin: missing"), "{err}");

    // A wrong path.
    let (code, _, err) = ecnp(&["data", "check", "--data-dir", "/no/such/place"]);
    assert_eq!(code, 1);
    assert!(
        err.starts_with("error: no CIFAR-10 found at /no/such/place (--data-dir)"),
        "{err}"
    );
    assert!(!Path::new("/no/such/place").exists());
}
