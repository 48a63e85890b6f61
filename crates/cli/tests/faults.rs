//! Fault injection: a smoke `reproduce` killed at ten seeded moments and resumed each time ends with
//! exactly the uninterrupted run's result files and no temporary left; a training killed in its
//! second epoch resumes from its snapshot to the uninterrupted run's weights, bit for bit; two runs on one folder train
//! each model once; a full disk is a clear error that loses nothing finished; every bad input is one
//! clear error, a non-zero exit and nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The data folder: the real copy when configured, else a synthetic one in the official layout.
fn data_dir(tmp: &Path) -> PathBuf {
    ecnp_vision::data::synthetic::test_data_dir(tmp)
}

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments")
}

/// `ecnp reproduce exp1` at the smoke preset on two seeds (six models).
fn reproduce(data: &Path, out: &Path, experiments: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args([
        "reproduce",
        "exp1",
        "--preset",
        "smoke",
        "--seeds",
        "42,123",
        "--threads",
        "2",
        "--device",
        "cpu",
        "--out",
    ])
    .arg(out)
    .arg("--data-dir")
    .arg(data)
    .arg("--experiments-dir")
    .arg(experiments);
    c
}

fn ok(o: &Output) -> String {
    let s = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{s}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    s
}

/// The uninterrupted run every comparison of this binary is against, made once.
struct Reference {
    /// Holds `reference/` (the run) and the data.
    dir: tempfile::TempDir,
    /// The data it ran on.
    data: PathBuf,
    /// How long it took, seconds (beside whatever else the test binary ran, as the runs
    /// compared with it are).
    seconds: f64,
}

fn reference() -> &'static Reference {
    static REFERENCE: std::sync::OnceLock<Reference> = std::sync::OnceLock::new();
    REFERENCE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let data = data_dir(dir.path());
        let t0 = Instant::now();
        ok(&reproduce(&data, &dir.path().join("reference"), &shipped())
            .output()
            .unwrap());
        Reference {
            seconds: t0.elapsed().as_secs_f64(),
            dir,
            data,
        }
    })
}

/// Every file under `dir` (relative path → bytes), leaving out what records wall-clock time.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().path()) {
            if e.is_dir() {
                stack.push(e);
            } else {
                out.push((
                    e.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&e).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut left: Vec<PathBuf> = files(dir)
        .into_iter()
        .map(|(p, _)| p)
        .filter(|p| p.to_string_lossy().contains(".tmp."))
        .collect();
    // A folder that a killed save left behind counts too.
    for sub in ["models", "evals", "results"] {
        if let Ok(rd) = std::fs::read_dir(dir.join(sub)) {
            left.extend(
                rd.map(|e| e.unwrap().path())
                    .filter(|p| p.file_name().unwrap().to_string_lossy().contains(".tmp.")),
            );
        }
    }
    left
}

/// The results and evaluations a run leaves (model metadata records training seconds, so models
/// are compared by their weights).
fn outcome(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files(dir)
        .into_iter()
        .filter(|(p, _)| {
            p.starts_with("results") || p.starts_with("evals") || p.ends_with("model.safetensors")
        })
        .collect()
}

#[test]
fn killed_at_ten_points_then_resumed_equals_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let Reference {
        dir,
        data,
        seconds: span,
    } = reference();
    let (reference, span) = (dir.path().join("reference"), *span);

    let killed = tmp.path().join("killed");
    // Ten kill moments over the run's length, drawn from a fixed seed (a 64-bit LCG) and sorted:
    // each resumed run is killed after the gap to the next moment, so the kills fall across the
    // whole run (each restart also loads the data again, so the work is never all done early).
    let mut state: u64 = 0x5eed_ecb9;
    let mut moments: Vec<f64> = (0..10)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            span * ((state >> 11) as f64 / (1u64 << 53) as f64)
        })
        .collect();
    moments.sort_by(f64::total_cmp);
    let (mut kills, mut last) = (0, 0.0);
    for at in moments {
        let mut child = reproduce(data, &killed, &shipped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_secs_f64(at - last));
        last = at;
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
    }
    eprintln!("killed {kills} of 10 runs over a {span:.1} s run");
    assert!(
        kills >= 8,
        "only {kills} of the 10 runs were still running when killed"
    );
    ok(&reproduce(data, &killed, &shipped()).output().unwrap());
    assert_eq!(
        outcome(&killed),
        outcome(&reference),
        "the resumed results differ from the uninterrupted run's"
    );
    assert!(
        temporaries(&killed).is_empty(),
        "{:?}",
        temporaries(&killed)
    );
}

/// `ecnp train` of one 3-epoch pipeline on 100 images per class.
fn train_three_epochs(data: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args([
        "train",
        "--from",
        "exp1",
        "--epochs",
        "3",
        "--train-per-class",
        "100",
        "--threads",
        "2",
        "--device",
        "cpu",
        "--out",
    ])
    .arg(out)
    .arg("--data-dir")
    .arg(data);
    c
}

/// The epoch snapshots of every model under `out`.
fn snapshots(out: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(out.join("models")) else {
        return vec![];
    };
    let partial: Vec<PathBuf> = rd
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".partial"))
        .collect();
    partial
        .iter()
        .flat_map(|d| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()))
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("epoch-")
        })
        .collect()
}

#[test]
fn killed_mid_training_resumes_from_its_epoch_snapshot_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let reference = tmp.path().join("reference");
    ok(&train_three_epochs(&data, &reference).output().unwrap());
    assert!(
        snapshots(&reference).is_empty(),
        "a finished model keeps no snapshot"
    );

    // Killed as soon as epoch 1's snapshot exists, that is, during epoch 2.
    let killed = tmp.path().join("killed");
    let mut child = train_three_epochs(&data, &killed)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while snapshots(&killed).is_empty() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "training ended before its first snapshot was seen"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "no snapshot after 300 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let kept = snapshots(&killed);
    assert_eq!(kept.len(), 1, "{kept:?}");
    assert!(
        kept[0].ends_with("epoch-0001"),
        "killed during epoch 2, yet {kept:?}"
    );

    let resumed = ok(&train_three_epochs(&data, &killed).output().unwrap());
    assert!(resumed.contains("after epoch 1 of 3"), "{resumed}");
    assert_eq!(
        resumed.matches("(before the resume)").count(),
        1,
        "{resumed}"
    );
    let weights = |dir: &Path| {
        files(dir)
            .into_iter()
            .filter(|(p, _)| p.ends_with("model.safetensors"))
            .collect::<Vec<_>>()
    };
    assert_eq!(weights(&killed).len(), 1);
    assert_eq!(
        weights(&killed),
        weights(&reference),
        "the resumed model's weights differ from the uninterrupted one's"
    );
    assert!(
        snapshots(&killed).is_empty(),
        "the snapshot goes once the model is saved"
    );
    assert!(
        temporaries(&killed).is_empty(),
        "{:?}",
        temporaries(&killed)
    );
}

#[test]
fn two_runs_on_one_folder_train_each_model_once() {
    let tmp = tempfile::tempdir().unwrap();
    let Reference { dir, data, .. } = reference();
    let reference = dir.path().join("reference");
    let shared = tmp.path().join("shared");
    let a = reproduce(data, &shared, &shipped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let b = reproduce(data, &shared, &shipped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (a, b) = (
        ok(&a.wait_with_output().unwrap()),
        ok(&b.wait_with_output().unwrap()),
    );
    let trained = a.matches("] train pipeline").count() + b.matches("] train pipeline").count();
    assert_eq!(
        trained, 6,
        "six models, each trained by one of the two runs\n{a}\n{b}"
    );
    assert_eq!(outcome(&shared), outcome(&reference));
}

#[test]
fn a_full_disk_is_a_clear_error_that_loses_nothing_finished() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let disk = tmp.path().join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    // A 1 MiB tmpfs holds a few of the six checkpoints (about 250 kB each) and no more.
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
        .arg(&disk)
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        ecnp_testkit::skip("mounting a 1 MiB tmpfs failed: it needs root (CI runs as root)");
        return;
    }
    let out = reproduce(&data, &disk.join("run"), &shipped())
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    let finished: Vec<PathBuf> = std::fs::read_dir(disk.join("run/models"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("meta.json").is_file())
        .collect();
    let loads: Vec<bool> = finished
        .iter()
        .map(|p| {
            ecnp_vision::checkpoint::load(
                &ecnp_core::RunDir::new(disk.join("run")),
                &p.file_name().unwrap().to_string_lossy(),
                tch::Device::Cpu,
            )
            .is_ok()
        })
        .collect();
    let left = temporaries(&disk.join("run"));
    let _ = Command::new("umount").arg(&disk).status();
    assert!(!out.status.success(), "{stdout}");
    let line = stderr.lines().next().unwrap_or_default();
    assert!(
        line.starts_with("error: ") && stderr.contains("No space left on device"),
        "{stderr}"
    );
    assert!(!finished.is_empty() && finished.len() < 6, "{finished:?}");
    assert!(loads.iter().all(|l| *l), "every finished model still loads");
    assert!(
        left.is_empty(),
        "a failed write leaves no temporary: {left:?}"
    );
}

#[test]
fn bad_inputs_are_one_clear_error_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let data = data_dir(tmp.path());
    let exp1 = std::fs::read_to_string(shipped().join("exp1.toml")).unwrap();
    let cases: [(&str, String, &str); 10] = [
        (
            "a path as name",
            exp1.replace("name = \"exp1\"", "name = \"../../pwned\""),
            "must be 1 to 64 characters of a-z",
        ),
        (
            "another experiment's name",
            exp1.replace("name = \"exp1\"", "name = \"exp2\""),
            "but the file is experiment exp1's",
        ),
        (
            "no test images",
            exp1.replacen("test_per_class = 20", "test_per_class = 0", 1),
            "presets.smoke.test_per_class must be at least 1",
        ),
        (
            "no training images",
            exp1.replacen("train_per_class = 20", "train_per_class = 0", 1),
            "presets.smoke.train_per_class must be at least 1",
        ),
        (
            "an empty evaluation batch",
            exp1.replace("[eval]", "[eval]\nbatch = 0"),
            "eval.batch must be at least 1",
        ),
        (
            "a negative batch",
            exp1.replace("[eval]", "[eval]\nbatch = -5"),
            "eval.batch must be at least 1",
        ),
        (
            "a negative E0",
            exp1.replace("e0 = [64.0]", "e0 = [-1.0]"),
            "train.e0 values must be finite and > 0",
        ),
        (
            "a zero clip",
            exp1.replace("[train]", "[train]\ngrad_clip = 0.0"),
            "train.grad_clip must be finite and > 0",
        ),
        (
            "a negative λ",
            exp1.replace("lambda = 1e-3", "lambda = -1e-3"),
            "train.lambda must be finite and ≥ 0",
        ),
        (
            "a negative σ",
            exp1.replace("sigmas = [0.0,", "sigmas = [0.0, -0.1,"),
            "eval.sigmas must be finite and ≥ 0",
        ),
    ];
    for (what, text, expected) in cases {
        assert_ne!(text, exp1, "{what}: the case must change the file");
        let dir = tmp.path().join("experiments");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("exp1.toml"), &text).unwrap();
        let out = tmp.path().join("never");
        let o = reproduce(&data, &out, &dir).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what}: exit 0");
        assert_eq!(stderr.lines().count(), 1, "{what}: one line\n{stderr}");
        assert!(
            stderr.starts_with("error: ")
                && stderr.contains(expected)
                && stderr.contains("exp1.toml"),
            "{what}: {stderr}"
        );
        assert!(!out.exists(), "{what}: {} was created", out.display());
    }
    // −0.0 is the clean level, not a crash.
    let dir = tmp.path().join("negzero");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("exp1.toml"),
        exp1.replace("sigmas = [0.0,", "sigmas = [-0.0,"),
    )
    .unwrap();
    ok(&reproduce(&data, &tmp.path().join("negzero-run"), &dir)
        .output()
        .unwrap());
    // `ecnp train` with a non-positive E0 is refused before any training.
    for e0 in ["-1", "0"] {
        let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args([
                "train",
                "--condition",
                "conservation",
                &format!("--e0={e0}"),
                "--epochs",
                "1",
                "--train-per-class",
                "5",
                "--out",
            ])
            .arg(tmp.path().join("train"))
            .arg("--data-dir")
            .arg(&data)
            .output()
            .unwrap();
        assert!(
            !o.status.success()
                && String::from_utf8_lossy(&o.stderr).contains("E0 must be finite and > 0"),
            "--e0 {e0}"
        );
    }
    // A result file of another spec is never replaced; an unreadable one is named.
    let run = tmp.path().join("negzero-run");
    let other = dir.join("exp1.toml");
    std::fs::write(
        &other,
        exp1.replace("sigmas = [0.0,", "sigmas = [-0.0, 0.01,"),
    )
    .unwrap();
    let o = reproduce(&data, &run, &dir).output().unwrap();
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("made by a different exp1 spec"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::write(run.join("results/exp1.json"), b"{").unwrap();
    let o = reproduce(&data, &run, &dir).output().unwrap();
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("exp1.json: not a readable result file"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
