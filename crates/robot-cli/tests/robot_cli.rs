//! `ecnp robot …` and `ecnp reproduce exp5` end to end: the demo's phase log and recording, Table 7's
//! shape, a killed run resuming without redoing finished trials, and the missing-library and
//! missing-model errors.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The Menagerie Panda folder; under CI its absence fails the test, elsewhere the test is skipped
/// by name (`ecnp_testkit`).
fn model_dir() -> Option<PathBuf> {
    ecnp_testkit::env_dir(
        "ECNP_MENAGERIE_DIR",
        "the Menagerie franka_emika_panda folder",
    )
}

/// `ecnp`, beside this package's `ecnp-robot` (a workspace build puts both in one folder): these
/// tests go through `ecnp robot …` and `ecnp reproduce exp5`, as users do.
fn ecnp() -> Command {
    let bin = Path::new(env!("CARGO_BIN_EXE_ecnp-robot")).with_file_name("ecnp");
    assert!(
        bin.is_file(),
        "{}: missing; run the tests with `cargo test --workspace` (as `make test` does)",
        bin.display()
    );
    Command::new(bin)
}

/// Run `c`, insist that it succeeds (printing what it said if not) and return its stdout.
fn succeeds(c: &mut Command) -> String {
    let o = c.output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{s}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    s
}

fn lines(p: &Path) -> usize {
    std::fs::read_to_string(p)
        .map(|s| s.lines().count())
        .unwrap_or(0)
}

#[test]
fn demo_prints_the_phase_log_and_records() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("traj.csv");
    let s = succeeds(
        ecnp()
            .args([
                "robot",
                "demo",
                "--noise",
                "none",
                "--seam",
                "off",
                "--model-dir",
            ])
            .arg(&dir)
            .arg("--record")
            .arg(&csv),
    );
    let order = [
        "home",
        "pre_grasp",
        "descend",
        "close",
        "test_lift",
        "lift",
        "transport",
        "place",
        "retreat",
    ];
    let logged: Vec<&str> = s
        .lines()
        .filter_map(|l| l.split_whitespace().nth(1))
        .filter(|w| order.contains(w))
        .collect();
    assert_eq!(logged, order);
    assert!(
        s.contains("success (verified grasp): true · placed: true · attempts: 1"),
        "{s}"
    );
    let rec = std::fs::read_to_string(&csv).unwrap();
    assert!(rec.starts_with("t,tcp_x,tcp_y,tcp_z,cube_x,cube_y,cube_z,finger_1,finger_2\n"));
    assert!(rec.lines().count() > 300, "{} samples", rec.lines().count());
}

#[test]
fn exp5_smoke_table_and_resume_after_kill() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let cmd = |threads: &str| {
        let mut c = ecnp();
        c.args([
            "reproduce",
            "exp5",
            "--preset",
            "smoke",
            "--threads",
            threads,
            "--model-dir",
        ])
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .arg("--experiments-dir")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments"));
        c
    };
    let trials = out.join("robot/exp5-trials.jsonl");
    // Its own process group, killed whole as Ctrl-C would (ecnp runs the robot binary as a child).
    let mut child = cmd("1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while lines(&trials) < 8 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no trials finished"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let group = format!("-{}", child.id());
    assert!(
        Command::new("kill")
            .args(["-9", "--", &group])
            .status()
            .unwrap()
            .success()
    );
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let before = lines(&trials);
    assert!(before < 60, "killed too late");
    let o = cmd("2").output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{s}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The resumed run skipped what was done (a half-written last line is redone).
    let skipped: usize = s
        .lines()
        .find(|l| l.contains("already done"))
        .and_then(|l| l.split(", ").nth(1))
        .and_then(|w| w.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(
        skipped + 1 >= before && skipped <= before,
        "skipped {skipped} of {before}"
    );
    // The log is append-only: the kill's half-written line (if any) stays, unread, beside the 60.
    let text = std::fs::read_to_string(&trials).unwrap();
    let keys: std::collections::BTreeSet<String> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| v["key"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(keys.len(), 60, "one record per trial");
    assert!(lines(&trials) <= 61, "none twice");
    // Table 7: the clean control plus 3 kinds × 3 σ, each with our counts and the paper's.
    for row in [
        "│ none            │ 0     │",
        "│ depth_drift     │ 0.04  │",
        "│ gaussian        │ 0.06  │",
    ] {
        assert!(s.contains(row), "{row}\n{s}");
    }
    assert!(
        s.contains("41/90"),
        "the paper's depth-drift baseline at 0.04 m"
    );
    let r: ecnp_core::results::RobotResult =
        serde_json::from_slice(&std::fs::read(out.join("results/exp5.json")).unwrap()).unwrap();
    assert_eq!(r.cells.len(), 20);
    assert!(
        r.cells
            .iter()
            .all(|c| c.trials == 3 && c.per_run.len() == 3)
    );
    let clean: Vec<_> = r.cells.iter().filter(|c| c.noise == "none").collect();
    assert!(
        clean.iter().all(|c| c.successes == 3),
        "the clean control must succeed: {clean:?}"
    );
    assert!((r.e0 - 0.4264).abs() < 0.002);

    // The max_attempts sensitivity runs: files of their own, the main run's trials untouched, and
    // a success under one attempt is a success under three (retries only follow a failure).
    let main_trials = std::fs::read(&trials).unwrap();
    let mut c = ecnp();
    c.args([
        "reproduce",
        "exp5_attempts",
        "--preset",
        "smoke",
        "--threads",
        "2",
        "--model-dir",
    ])
    .arg(&dir)
    .arg("--out")
    .arg(&out);
    let o = c.output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{s}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(std::fs::read(&trials).unwrap(), main_trials);
    let read = |n: usize| -> ecnp_core::results::RobotResult {
        serde_json::from_slice(
            &std::fs::read(out.join(format!("results/exp5_attempts{n}.json"))).unwrap(),
        )
        .unwrap()
    };
    let (one, three) = (read(1), read(3));
    assert_eq!(
        (
            one.max_attempts,
            three.max_attempts,
            one.experiment.as_str()
        ),
        (1, 3, "exp5_attempts1")
    );
    assert_eq!(lines(&out.join("robot/exp5_attempts1-trials.jsonl")), 60);
    for ((a, b), c) in one.cells.iter().zip(&r.cells).zip(&three.cells) {
        assert!(
            a.successes <= b.successes && b.successes <= c.successes,
            "{a:?} {b:?} {c:?}"
        );
    }
    assert!(
        s.contains("success vs grasp attempts allowed per trial"),
        "{s}"
    );
}

#[test]
fn exp5_camera_smoke_sees_the_cube_and_reports_where_it_put_it() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let s = succeeds(
        ecnp()
            .args([
                "reproduce",
                "exp5_camera",
                "--preset",
                "smoke",
                "--threads",
                "2",
                "--model-dir",
            ])
            .arg(&dir)
            .arg("--out")
            .arg(&out),
    );
    let r: ecnp_core::results::RobotResult =
        serde_json::from_slice(&std::fs::read(out.join("results/exp5_camera.json")).unwrap())
            .unwrap();
    // (clean + 7 sources × 3 levels) × 2 seams, 1 trial × 3 runs each; E0 from the clean camera.
    assert_eq!((r.cells.len(), r.perception.len()), (44, 22));
    assert_eq!(lines(&out.join("robot/exp5_camera-trials.jsonl")), 132);
    assert!((r.e0 - 0.4264).abs() < 0.002, "{}", r.e0);
    let clean = &r.perception[0];
    assert_eq!(
        (clean.noise.as_str(), clean.looks, clean.blind),
        ("none", 3, 0)
    );
    assert!(
        clean.rms < 2e-3,
        "the clean camera finds the cube within 2 mm: {clean:?}"
    );
    assert!(
        r.cells
            .iter()
            .filter(|c| c.noise == "none")
            .all(|c| c.successes == 3)
    );
    // At a 40 mm depth step the cube vanishes into the table: every look blind, no grasp, no panic.
    let coarse = r
        .perception
        .iter()
        .find(|p| p.noise == "quantisation" && p.sigma == 40.0)
        .unwrap();
    assert_eq!((coarse.looks, coarse.blind), (0, 3));
    // Turned 82°, the waiting hand hides the cube; through the arm the same mount sees it.
    let at = |source: &str| {
        r.perception
            .iter()
            .find(|p| p.noise == source && p.sigma == 82.0)
            .unwrap()
            .blind
    };
    assert_eq!((at("occlusion"), at("viewpoint")), (3, 0));
    assert!(
        s.contains("exp5_camera: where perception put the cube"),
        "{s}"
    );
}

#[test]
fn exp5_workspace_smoke_places_each_trial_and_pairs_every_strategy_with_off() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let s = succeeds(
        ecnp()
            .args([
                "reproduce",
                "exp5_workspace",
                "--preset",
                "smoke",
                "--threads",
                "2",
                "--model-dir",
            ])
            .arg(&dir)
            .arg("--out")
            .arg(&out),
    );
    let r: ecnp_core::results::RobotResult =
        serde_json::from_slice(&std::fs::read(out.join("results/exp5_workspace.json")).unwrap())
            .unwrap();
    // (clean + 3 kinds × 3 σ) × (off + 4 strategies), 1 trial × 3 runs each.
    assert_eq!(r.cells.len(), 50);
    assert_eq!(lines(&out.join("robot/exp5_workspace-trials.jsonl")), 150);
    let seams: std::collections::BTreeSet<&str> = r.cells.iter().map(|c| c.seam.as_str()).collect();
    assert_eq!(
        seams.into_iter().collect::<Vec<_>>(),
        [
            "conservation",
            "conservation_oracle",
            "conservation_table_plane",
            "conservation_workspace",
            "off"
        ]
    );
    // Every strategy paired with off in every cell: 3 pairs each (one trial a run).
    assert_eq!(r.pairs.len(), 40);
    assert!(
        r.pairs
            .iter()
            .all(|p| p.first == "off" && p.counts.n() == 3),
        "{:?}",
        r.pairs
    );
    let w = r.workspace.as_ref().expect("the workspace is recorded");
    assert!(
        w.e0.is_some_and(|e| (0.3364..0.5589).contains(&e)) && w.strategies.len() == 4,
        "{w:?}"
    );
    // The clean cell: off, the oracle and the plane pick every cube up; every record has its pose.
    let clean = |seam: &str| {
        r.cells
            .iter()
            .find(|c| c.noise == "none" && c.seam == seam)
            .unwrap()
            .successes
    };
    assert_eq!(
        (
            clean("off"),
            clean("conservation_oracle"),
            clean("conservation_table_plane")
        ),
        (3, 3, 3)
    );
    let log = std::fs::read_to_string(out.join("robot/exp5_workspace-trials.jsonl")).unwrap();
    assert!(
        log.lines().all(|l| l.contains("\"pose\":{\"x\":")),
        "every trial records where its cube lay"
    );
    assert!(
        s.contains("conservation_workspace (gap pp)")
            && s.contains("conservation_oracle: the simulator's true position"),
        "{s}"
    );
}

#[test]
fn exp5_workspace_camera_smoke_looks_from_out_of_the_view_and_adds_the_oracles_noise() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let s = succeeds(
        ecnp()
            .args([
                "reproduce",
                "exp5_workspace_camera",
                "--preset",
                "smoke",
                "--threads",
                "2",
                "--model-dir",
            ])
            .arg(&dir)
            .arg("--out")
            .arg(&out),
    );
    let r: ecnp_core::results::RobotResult = serde_json::from_slice(
        &std::fs::read(out.join("results/exp5_workspace_camera.json")).unwrap(),
    )
    .unwrap();
    // (clean + 2 kinds × 3 σ) × (off + 3 strategies), 1 trial × 3 runs; every strategy paired.
    assert_eq!(
        (r.cells.len(), r.pairs.len(), r.perception.len()),
        (28, 21, 7)
    );
    // The clean camera finds every cube at its pose within 2 mm, and off, the oracle's and the
    // plane's strategies pick each one up.
    let clean = &r.perception[0];
    assert_eq!(
        (clean.noise.as_str(), clean.looks, clean.blind),
        ("none", 3, 0)
    );
    assert!(clean.rms < 2e-3, "{clean:?}");
    let grasped = |seam: &str| {
        r.cells
            .iter()
            .find(|c| c.noise == "none" && c.seam == seam)
            .unwrap()
            .successes
    };
    assert_eq!(
        (
            grasped("off"),
            grasped("conservation_oracle"),
            grasped("conservation_table_plane")
        ),
        (3, 3, 3)
    );
    // Depth drift on top of the camera moves z alone: its first looks share the clean x, y.
    let drift = r
        .perception
        .iter()
        .find(|p| p.noise == "depth_drift" && p.sigma == 0.02)
        .unwrap();
    assert_eq!(
        (drift.bias[0], drift.bias[1]),
        (clean.bias[0], clean.bias[1])
    );
    assert!(
        s.contains("where perception put the cube")
            && s.contains("conservation_table_plane (gap pp)"),
        "{s}"
    );
    // The smoke preset's coverage map: the region's corners (a 20 cm step) at +15°, every cube
    // found within 2 mm, and the preset says what it changed.
    let map = r
        .workspace
        .as_ref()
        .and_then(|w| w.coverage.as_ref())
        .expect("a camera's workspace grid keeps its coverage map");
    assert_eq!(
        map.looks
            .iter()
            .map(|l| (l.at, l.yaw_deg))
            .collect::<Vec<_>>(),
        [
            ([0.4, -0.15], 15.0),
            ([0.6, -0.15], 15.0),
            ([0.4, 0.05], 15.0),
            ([0.6, 0.05], 15.0)
        ]
    );
    assert!(map.worst().0 < 2e-3 && map.worst().1 == 0, "{map:?}");
    assert!(
        r.preset_changes.contains(
            &"coverage map a 5 cm grid at yaw [-15.0, 0.0, 15.0]° → a 20 cm grid at yaw [15.0]°"
                .to_string()
        ),
        "{:?}",
        r.preset_changes
    );
    assert!(s.contains("The camera's coverage of the region"), "{s}");
}

/// The pids of the live processes whose parent is `parent`.
fn children(parent: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            // `pid (comm) state ppid …`; comm may hold spaces, so split after its closing ')'.
            let rest = stat.rsplit_once(") ").map(|(_, r)| r).unwrap_or("");
            let mut f = rest.split_whitespace();
            let state = f.next().unwrap_or("Z");
            f.next().and_then(|p| p.parse::<u32>().ok()) == Some(parent) && state != "Z"
        })
        .collect()
}

fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| !s.rsplit_once(") ").is_some_and(|(_, r)| r.starts_with('Z')))
}

#[test]
fn the_robot_child_dies_with_its_parent() {
    let Some(dir) = model_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let mut parent = ecnp()
        .args([
            "reproduce",
            "exp5",
            "--preset",
            "smoke",
            "--threads",
            "1",
            "--model-dir",
        ])
        .arg(&dir)
        .arg("--out")
        .arg(tmp.path().join("run"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let robot = loop {
        // The first child is the model check (`verify-model`); wait for the run itself.
        if let Some(c) = children(parent.id()).into_iter().find(|c| {
            std::fs::read_to_string(format!("/proc/{c}/cmdline"))
                .unwrap_or_default()
                .contains("reproduce")
        }) {
            break c;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "ecnp-robot never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // SIGKILL the parent alone (not its group): the child must not run on.
    parent.kill().unwrap();
    parent.wait().unwrap();
    let t0 = Instant::now();
    while alive(robot) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "ecnp-robot {robot} outlived ecnp"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn missing_libmujoco_and_model_are_named() {
    let out = ecnp()
        .args(["robot", "demo"])
        .env("ECNP_MUJOCO_DIR", "/no/mujoco")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with(
            "error: libmujoco.so.3.17.0 not found (looked in: /no/mujoco); run `make setup`"
        ),
        "{err}"
    );
    let out = ecnp()
        .args(["robot", "demo", "--model-dir", "/no/panda"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("error: no Franka Panda model at /no/panda (--model-dir)"),
        "{err}"
    );
}
