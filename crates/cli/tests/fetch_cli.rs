//! Fetching CIFAR-10 for real, from a local mirror (its own process on 127.0.0.1, serving an
//! archive rebuilt in the official layout from the test data): a fresh cache filled through the real
//! download code, resumed after the server drops the connection half-way; a truncated download, a
//! wrong checksum and no server at all each give their clear error and install nothing; and a
//! `reproduce` or a `train` with nothing in the cache fetches first, then runs.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// A `cifar-10-binary.tar.gz` in the official layout under `dir`: the real batches when the test
/// data is configured, else synthetic ones.
fn archive(dir: &Path) -> PathBuf {
    let src = match std::env::var_os("ECNP_DATA_DIR").filter(|d| !d.is_empty()) {
        Some(d) => PathBuf::from(d),
        None => {
            let d = dir.join("src/cifar-10-batches-bin");
            ecnp_vision::data::synthetic::write_dir(&d, 3).unwrap();
            d
        }
    };
    let serve = dir.join("serve");
    std::fs::create_dir_all(&serve).unwrap();
    let out = serve.join("cifar-10-binary.tar.gz");
    // Pack the folder under its official name, whatever the source folder is called.
    let stage = dir.join("stage");
    std::fs::create_dir_all(&stage).unwrap();
    std::os::unix::fs::symlink(
        std::fs::canonicalize(&src).unwrap(),
        stage.join("cifar-10-batches-bin"),
    )
    .unwrap();
    let ok = Command::new("tar")
        .args(["-C"])
        .arg(&stage)
        .args(["-h", "-I", "gzip -1", "-cf"])
        .arg(&out)
        .arg("cifar-10-batches-bin")
        .status()
        .unwrap();
    assert!(ok.success());
    out
}

struct Mirror {
    child: Child,
    port: u16,
}

impl Mirror {
    fn start(dir: &Path, mode: &str) -> Mirror {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/mirror.py");
        let mut child = Command::new("python3")
            .arg(script)
            .arg(dir)
            .arg(mode)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.as_mut().unwrap())
            .read_line(&mut line)
            .unwrap();
        Mirror {
            child,
            port: line.trim().parse().expect("the mirror prints its port"),
        }
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}/cifar-10-binary.tar.gz", self.port)
    }

    /// Stop it and return its request log.
    fn stop(mut self) -> String {
        let _ = self.child.kill();
        let out = self.child.wait_with_output().unwrap();
        String::from_utf8_lossy(&out.stderr).into_owned()
    }
}

fn ecnp(cache: &Path, url: &str, sha256: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecnp"));
    c.env("ECNP_CACHE", cache)
        .env_remove("ECNP_DATA_DIR")
        .env("ECNP_CIFAR_URL", url)
        .env("ECNP_CIFAR_SHA256", sha256)
        .env("ECNP_CIFAR_MD5", "");
    c
}

fn installed(cache: &Path) -> bool {
    cache.join("cifar-10-batches-bin").exists()
}

#[test]
fn cifar_from_a_mirror_resumes_checks_and_installs_nothing_on_failure() {
    let tmp = tempfile::tempdir().unwrap();
    let archive = archive(tmp.path());
    let serve = archive.parent().unwrap().to_path_buf();
    let (sha, _) = ecnp_vision::data::fetch::digests(&archive).unwrap();

    // 1. The server drops the first response half-way: the download resumes with a range request.
    let cache = tmp.path().join("cache1");
    let mirror = Mirror::start(&serve, "drop_once");
    let o = ecnp(&cache, &mirror.url(), &sha)
        .args(["data", "fetch"])
        .output()
        .unwrap();
    let log = mirror.stop();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        log.lines()
            .any(|l| l.contains("bytes=") && !l.ends_with(" -")),
        "no resume in {log}"
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("SHA-256 {sha}")));
    let check = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["data", "check", "--data-dir"])
        .arg(cache.join("cifar-10-batches-bin"))
        .output()
        .unwrap();
    assert!(
        check.status.success()
            && String::from_utf8_lossy(&check.stdout).contains("50000  5000 5000"),
        "{}",
        String::from_utf8_lossy(&check.stdout)
    );
    let left: Vec<String> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left,
        ["cifar-10-batches-bin"],
        "the archive and partial file are gone"
    );

    // 2. A server that always stops half-way: a clear error, nothing installed, the partial file kept;
    //    the next run resumes it from a working mirror.
    let cache = tmp.path().join("cache2");
    let mirror = Mirror::start(&serve, "truncate");
    let o = ecnp(&cache, &mirror.url(), &sha)
        .args(["data", "fetch"])
        .output()
        .unwrap();
    mirror.stop();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("run again to resume") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!installed(&cache) && cache.join("cifar-10-binary.tar.gz.partial").is_file());
    let mirror = Mirror::start(&serve, "ok");
    let o = ecnp(&cache, &mirror.url(), &sha)
        .args(["data", "fetch"])
        .output()
        .unwrap();
    let log = mirror.stop();
    assert!(
        o.status.success() && installed(&cache),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        log.lines().all(|l| !l.ends_with(" -")),
        "the second run only asked for the rest: {log}"
    );

    // 3. A wrong checksum: refused, nothing installed, nothing left to resume from.
    let cache = tmp.path().join("cache3");
    let mirror = Mirror::start(&serve, "ok");
    let o = ecnp(&cache, &mirror.url(), &"0".repeat(64))
        .args(["data", "fetch"])
        .output()
        .unwrap();
    mirror.stop();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("SHA-256") && err.contains("does not match the pinned"),
        "{err}"
    );
    assert!(!installed(&cache) && std::fs::read_dir(&cache).unwrap().count() == 0);

    // 4. No server: the error says where to put the file instead.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let cache = tmp.path().join("cache4");
    let o = ecnp(
        &cache,
        &format!("http://127.0.0.1:{port}/cifar-10-binary.tar.gz"),
        &sha,
    )
    .args(["data", "fetch"])
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("offline? put cifar-10-binary.tar.gz at")
            && err.contains("ECNP_CIFAR_URL"),
        "{err}"
    );
    assert!(!installed(&cache));

    // 5. A reproduce with an empty cache fetches first, then runs.
    let cache = tmp.path().join("cache5");
    let mirror = Mirror::start(&serve, "ok");
    let o = ecnp(&cache, &mirror.url(), &sha)
        .args([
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
        ])
        .arg(tmp.path().join("run"))
        .arg("--experiments-dir")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments"))
        .output()
        .unwrap();
    mirror.stop();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.lines()
            .next()
            .unwrap()
            .starts_with("CIFAR-10 is not in the user cache: fetching http://127.0.0.1:"),
        "{out}"
    );
    assert!(installed(&cache) && tmp.path().join("run/results/exp1.json").is_file());

    // 6. So does `ecnp train`: one way to find or fetch the data for every command.
    let cache = tmp.path().join("cache6");
    let mirror = Mirror::start(&serve, "ok");
    let o = ecnp(&cache, &mirror.url(), &sha)
        .args([
            "train",
            "--epochs",
            "1",
            "--train-per-class",
            "5",
            "--threads",
            "2",
            "--device",
            "cpu",
            "--out",
        ])
        .arg(tmp.path().join("train"))
        .output()
        .unwrap();
    mirror.stop();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.lines()
            .next()
            .unwrap()
            .starts_with("CIFAR-10 is not in the user cache: fetching http://127.0.0.1:"),
        "{out}"
    );
    assert!(installed(&cache));
}

#[test]
fn the_menagerie_panda_from_a_mirror_is_checked_file_by_file() {
    let Some(model) = ecnp_testkit::env_dir(
        "ECNP_MENAGERIE_DIR",
        "the Menagerie franka_emika_panda folder",
    ) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    // A mirror of the folder as it is, and one with a file changed.
    let good = tmp.path().join("good");
    let bad = tmp.path().join("bad");
    for d in [&good, &bad] {
        std::fs::create_dir_all(d).unwrap();
        assert!(
            Command::new("cp")
                .arg("-r")
                .arg(&model)
                .arg(d.join("franka_emika_panda"))
                .status()
                .unwrap()
                .success()
        );
    }
    std::fs::write(bad.join("franka_emika_panda/LICENSE"), b"changed").unwrap();
    let fetch = |serve: &Path, cache: &Path| {
        let mirror = Mirror::start(serve, "ok");
        let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args(["data", "fetch-robot"])
            .env("ECNP_CACHE", cache)
            .env(
                "ECNP_MENAGERIE_URL",
                format!("http://127.0.0.1:{}/franka_emika_panda", mirror.port),
            )
            .output()
            .unwrap();
        mirror.stop();
        o
    };
    let cache = tmp.path().join("cache");
    let o = fetch(&good, &cache);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = std::fs::read_dir(&cache)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path()
        .join("franka_emika_panda");
    assert!(
        dir.join("panda.xml").is_file() && dir.join("assets").is_dir(),
        "{}",
        dir.display()
    );
    let cache = tmp.path().join("cache-bad");
    let o = fetch(&bad, &cache);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("/LICENSE: SHA-256")
            && err.contains("nothing was installed"),
        "{err}"
    );
    let left = Command::new("find")
        .arg(&cache)
        .args(["-type", "f"])
        .output()
        .unwrap();
    assert!(
        left.stdout.is_empty(),
        "nothing half-installed: {}",
        String::from_utf8_lossy(&left.stdout)
    );

    // No server: the error names the Menagerie folder and where it goes, not CIFAR-10's archive.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let cache = tmp.path().join("cache-offline");
    let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["data", "fetch-robot"])
        .env("ECNP_CACHE", &cache)
        .env(
            "ECNP_MENAGERIE_URL",
            format!("http://127.0.0.1:{port}/franka_emika_panda"),
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.lines().count() == 1, "{err}");
    assert!(
        err.contains("offline? put Menagerie's franka_emika_panda folder")
            && err.contains("ECNP_MENAGERIE_DIR"),
        "{err}"
    );
    assert!(!err.contains("cifar") && !err.contains(".tmp."), "{err}");
}
