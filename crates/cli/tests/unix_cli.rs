//! `ecnp` behaves like a Unix tool: at the end of a pipe `ecnp tables | head -2` ends quietly with
//! status 0, the help's lists are the closed sets themselves, and a bad flag value exits 2 with
//! the set's names.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

#[test]
fn a_closed_pipe_ends_ecnp_tables_quietly() {
    // The kept paper-preset results print ~150 kB of tables, more than a pipe's 64 kB buffer, so
    // the writer meets the closed pipe for certain.
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../measured/paper");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .arg("tables")
        .arg("--results")
        .arg(&results)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut first = [0u8; 64];
    out.read_exact(&mut first).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(0),
        "exit 0 like ripgrep: {:?}: {err}",
        o.status
    );
    assert!(err.is_empty(), "nothing on stderr: {err}");
}

#[test]
fn the_help_lists_every_experiment_and_every_noise_kind() {
    let help = |cmd: &str| {
        String::from_utf8(
            Command::new(env!("CARGO_BIN_EXE_ecnp"))
                .args([cmd, "--help"])
                .output()
                .unwrap()
                .stdout,
        )
        .unwrap()
    };
    let reproduce = help("reproduce")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    for id in ecnp_core::registry::ids() {
        assert!(
            reproduce.contains(&format!("{id},")) || reproduce.contains(&format!("{id})")),
            "reproduce --help misses {id}: {reproduce}"
        );
    }
    let eval = help("eval");
    for kind in ecnp_core::NoiseKind::ALL {
        assert!(
            eval.contains(kind.name()),
            "eval --help misses {kind}: {eval}"
        );
    }
}

#[test]
fn reproduce_list_prints_the_registry_and_refuses_an_experiment_beside_it() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_ecnp"))
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["reproduce", "--list"]);
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(
        String::from_utf8(o.stdout).unwrap(),
        ecnp_core::registry::markdown_list()
    );
    // --list is the whole request; without it an experiment is required. Both are usage errors.
    let o = run(&["reproduce", "--list", "exp1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("'--list' cannot be used"));
    let o = run(&["reproduce"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("<EXPERIMENT>"));
}

/// The help's line of possible values for `flag` (clap writes `[possible values: a, b, c]`).
fn possible_values(help: &str, flag: &str) -> Vec<String> {
    let at = help
        .find(&format!("{flag} <"))
        .unwrap_or_else(|| panic!("no {flag} in {help}"));
    let rest = &help[at..];
    let list = rest
        .split("[possible values: ")
        .nth(1)
        .unwrap_or_else(|| panic!("{flag} lists no possible values"));
    list[..list.find(']').unwrap()]
        .split(", ")
        .map(String::from)
        .collect()
}

#[test]
fn every_closed_set_flag_offers_the_whole_set_and_refuses_the_rest_with_it() {
    use ecnp_core::closed_set::ClosedSet;
    let help = |args: &[&str]| {
        String::from_utf8(
            Command::new(env!("CARGO_BIN_EXE_ecnp"))
                .args(args)
                .arg("--help")
                .output()
                .unwrap()
                .stdout,
        )
        .unwrap()
    };
    let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let (train, eval, seam) = (help(&["train"]), help(&["eval"]), help(&["seam", "eval"]));
    // Each flag's values are the set itself, so none can go stale as the set grows.
    assert_eq!(
        possible_values(&train, "--condition"),
        names(ecnp_core::ConditionKind::NAMES)
    );
    assert_eq!(
        possible_values(&train, "--init"),
        names(ecnp_vision::model::init::InitScheme::NAMES)
    );
    assert_eq!(
        possible_values(&train, "--device"),
        names(ecnp_vision::compute::DeviceChoice::NAMES)
    );
    assert_eq!(
        possible_values(&eval, "--noise"),
        names(ecnp_core::NoiseKind::NAMES)
    );
    assert_eq!(
        possible_values(&eval, "--boundaries"),
        names(ecnp_core::noise::Boundaries::NAMES)
    );
    assert_eq!(
        possible_values(&seam, "--guards"),
        names(ecnp_core::seam::GuardKind::NAMES)
    );
    assert_eq!(
        possible_values(&help(&["reproduce"]), "--preset"),
        names(ecnp_core::Preset::NAMES)
    );
    let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["train", "--condition", "magic"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("invalid value 'magic' for '--condition <CONDITION>'")
            && err.contains("layernorm_affine"),
        "{err}"
    );
}

#[test]
fn tables_refuses_a_preset_without_documents_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ecnp"))
        .args(["tables", "--documents", "smoke", "--measured"])
        .arg(dir.path())
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--documents smoke: no document is written at that preset"),
        "{err}"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
