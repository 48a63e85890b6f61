//! `reproduce --jobs N`: workers side by side give the same bytes as one job at the same threads per
//! model, train each model once, and a worker killed mid-run costs nothing but its unfinished
//! epoch.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::outcome;

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments")
}

/// `ecnp reproduce exp1` at the smoke preset on two seeds (six models), one thread per model.
fn reproduce(data: &Path, out: &Path, jobs: usize) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.args([
        "reproduce",
        "exp1",
        "--preset",
        "smoke",
        "--seeds",
        "42,123",
        "--threads",
        "1",
        "--device",
        "cpu",
        "--jobs",
        &jobs.to_string(),
        "--out",
    ])
    .arg(out)
    .arg("--data-dir")
    .arg(data)
    .arg("--experiments-dir")
    .arg(shipped());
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

#[test]
fn two_jobs_equal_one_job_and_train_each_model_once() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let one = tmp.path().join("one");
    ok(&reproduce(&data, &one, 1).output().unwrap());
    let two = tmp.path().join("two");
    let log = ok(&reproduce(&data, &two, 2).output().unwrap());
    assert!(log.contains("1 threads per model · 2 jobs"), "{log}");
    assert_eq!(
        log.matches("] train pipeline").count(),
        6,
        "six models, each trained once\n{log}"
    );
    for w in ["w0 worker 0 done", "w1 worker 1 done"] {
        assert!(log.contains(w), "{log}");
    }
    assert!(
        log.lines()
            .filter(|l| l.starts_with("w0 ") && l.contains("] train "))
            .count()
            >= 1,
        "both workers trained\n{log}"
    );
    assert!(
        log.lines()
            .filter(|l| l.starts_with("w1 ") && l.contains("] train "))
            .count()
            >= 1,
        "both workers trained\n{log}"
    );
    assert_eq!(
        outcome(&two),
        outcome(&one),
        "--jobs 2 differs from --jobs 1"
    );
    assert!(
        !std::fs::read_dir(two.join("locks")).unwrap().any(|e| e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with("request-")),
        "the request file goes"
    );

    // A worker killed mid-run: the run goes on, makes what it left, and ends with the same bytes.
    let killed = tmp.path().join("killed");
    let child = reproduce(&data, &killed, 2)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let parent = child.id();
    let t0 = Instant::now();
    let victim = loop {
        let kids = Command::new("pgrep")
            .args(["-P", &parent.to_string()])
            .output()
            .unwrap();
        let pids: Vec<u32> = String::from_utf8_lossy(&kids.stdout)
            .lines()
            .filter_map(|l| l.trim().parse().ok())
            .collect();
        // Once a worker has started training (a model lock beside the request), it is killed.
        let locks = std::fs::read_dir(killed.join("locks"))
            .map(|r| r.count())
            .unwrap_or(0);
        if pids.len() == 2 && locks >= 2 {
            break pids[0];
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the workers never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        Command::new("kill")
            .args(["-9", &victim.to_string()])
            .status()
            .unwrap()
            .success()
    );
    let log = ok(&child.wait_with_output().unwrap());
    assert!(
        log.contains("this run makes what the workers left"),
        "{log}"
    );
    assert_eq!(
        outcome(&killed),
        outcome(&one),
        "a run that lost a worker differs from --jobs 1"
    );
}
