//! `ecnp slurm` on a real Slurm: a private one-node cluster (Debian's `slurm-wlm` and `munge`,
//! installed when missing, as CI runs as root) with every file in a temporary folder, started and
//! stopped (by its PIDs) by the test. The smoke sweep of Experiment 1 goes in as a job array; its
//! results must equal a local `reproduce` of the same grid, byte for byte.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod support;
use support::outcome;

fn ok(o: &Output) -> String {
    let s = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{s}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    s
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Slurm's daemons and munge, installed if needed; false when this machine cannot have them.
fn have_slurm() -> bool {
    let present = || {
        [
            "/usr/sbin/slurmctld",
            "/usr/sbin/slurmd",
            "/usr/sbin/munged",
            "/usr/bin/sbatch",
        ]
        .iter()
        .all(|p| Path::new(p).is_file())
    };
    if present() {
        return true;
    }
    if !is_root() {
        return false;
    }
    let install =
        "apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge";
    let o = Command::new("sh").args(["-c", install]).output().unwrap();
    assert!(
        o.status.success(),
        "installing slurm-wlm and munge failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    present()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A one-node cluster whose daemons die with this value.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        for sub in ["state", "spool", "log", "munge"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        let key = dir.join("munge/munge.key");
        std::fs::write(
            &key,
            (0..1024)
                .map(|i| (i * 7919 % 251) as u8)
                .collect::<Vec<u8>>(),
        )
        .unwrap();
        let sh = |cmd: String| {
            let o = Command::new("sh").args(["-c", &cmd]).output().unwrap();
            assert!(
                o.status.success(),
                "{cmd}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            String::from_utf8_lossy(&o.stdout).trim().to_string()
        };
        sh(format!(
            "chmod 700 {0}/munge && chmod 400 {0}/munge/munge.key",
            dir.display()
        ));
        let host = sh("hostname -s".into());
        let cpus = ecnp_core::machine::cores();
        let mem_mb = std::fs::read_to_string("/proc/meminfo")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .unwrap()
            .trim()
            .trim_end_matches(" kB")
            .parse::<u64>()
            .unwrap()
            / 1024
            * 8
            / 10;
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=ecnptest\nSlurmctldHost={host}\nSlurmUser=root\nAuthType=auth/munge\nAuthInfo=socket={d}/munge/munge.socket\n\
                 StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
                 SlurmctldPort={}\nSlurmdPort={}\nSchedulerType=sched/backfill\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
                 ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nReturnToService=2\nSlurmctldLogFile={d}/log/slurmctld.log\n\
                 SlurmdLogFile={d}/log/slurmd.log\nNodeName={host} CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN\n\
                 PartitionName=main Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port()
            ),
        )
        .unwrap();
        let cluster = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
        };
        sh(format!(
            "/usr/sbin/munged --force --key-file={d}/munge/munge.key --socket={d}/munge/munge.socket --pid-file={d}/munge/munged.pid \
             --log-file={d}/log/munged.log --seed-file={d}/munge/seed"
        ));
        sh(format!("/usr/sbin/slurmctld -f {}", conf.display()));
        sh(format!("/usr/sbin/slurmd -f {}", conf.display()));
        let t0 = Instant::now();
        loop {
            let o = cluster
                .cmd("sinfo")
                .args(["-h", "-o", "%t"])
                .output()
                .unwrap();
            if String::from_utf8_lossy(&o.stdout).trim() == "idle" {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the node never came up: {}",
                String::from_utf8_lossy(&o.stdout)
            );
            std::thread::sleep(Duration::from_millis(300));
        }
        cluster
    }

    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Wait until the queue is empty.
    fn drain(&self, limit: Duration) {
        let t0 = Instant::now();
        loop {
            let o = self.cmd("squeue").arg("-h").output().unwrap();
            if o.status.success() && o.stdout.is_empty() {
                return;
            }
            assert!(
                t0.elapsed() < limit,
                "jobs still queued after {limit:?}:\n{}",
                String::from_utf8_lossy(&o.stdout)
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // By the PIDs this test started, never by name.
        for pid_file in ["slurmd.pid", "slurmctld.pid", "munge/munged.pid"] {
            if let Ok(pid) = std::fs::read_to_string(self.dir.join(pid_file)) {
                let _ = Command::new("kill").arg(pid.trim()).status();
            }
        }
    }
}

fn args(data: &Path, out: &Path) -> Vec<String> {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let mut v: Vec<String> = [
        "exp1",
        "--preset",
        "smoke",
        "--seeds",
        "42",
        "--threads",
        "1",
        "--device",
        "cpu",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for (flag, p) in [
        ("--out", out),
        ("--data-dir", data),
        ("--experiments-dir", &shipped),
    ] {
        v.push(flag.into());
        v.push(p.display().to_string());
    }
    v
}

#[test]
fn a_job_array_on_a_real_slurm_equals_a_local_reproduce() {
    if !have_slurm() {
        ecnp_testkit::skip(
            "Slurm's daemons and munge are not installed and this user cannot install them (CI runs as root and does)",
        );
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = ecnp_vision::data::synthetic::test_data_dir(tmp.path());
    let ecnp = env!("CARGO_BIN_EXE_ecnp");

    // A dry run writes the scripts and calls no sbatch (this one would fail).
    let dry = tmp.path().join("dry");
    let o = Command::new(ecnp)
        .args(["slurm", "submit"])
        .args(args(&data, &dry))
        .args(["--dry-run", "--sbatch", "/bin/false"])
        .output()
        .unwrap();
    let log = ok(&o);
    assert!(
        log.contains("3 models to train as array tasks")
            && log.contains("dry run: sbatch --parsable"),
        "{log}"
    );
    let sub = std::fs::read_dir(dry.join("slurm"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let script = std::fs::read_to_string(sub.join("train.sbatch")).unwrap();
    for want in [
        "#SBATCH --array=0-2",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --mem=8G",
        "slurm task",
    ] {
        assert!(script.contains(want), "{want} missing from\n{script}");
    }
    assert_eq!(
        std::fs::read_to_string(sub.join("models.txt"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    assert!(
        !dry.join("models").exists() && !sub.join("submitted.txt").exists(),
        "a dry run trains and submits nothing"
    );

    let cluster = Cluster::start(&tmp.path().join("slurm"));
    let out = tmp.path().join("cluster");
    let o = cluster
        .cmd(ecnp)
        .args(["slurm", "submit"])
        .args(args(&data, &out))
        .args(["--mem", "1G"])
        .output()
        .unwrap();
    let log = ok(&o);
    assert!(log.contains("submitted: array"), "{log}");
    cluster.drain(Duration::from_secs(600));
    let status = ok(&cluster
        .cmd(ecnp)
        .args(["slurm", "status"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(
        status.contains("3 tasks · 3 done · 0 running · 0 failed · 0 pending · finishing job done"),
        "{status}"
    );

    let local = tmp.path().join("local");
    ok(&Command::new(ecnp)
        .arg("reproduce")
        .args(args(&data, &local))
        .args(["--jobs", "1"])
        .output()
        .unwrap());
    assert_eq!(
        outcome(&out),
        outcome(&local),
        "the Slurm run's results differ from the local run's"
    );
    drop(cluster);
}
