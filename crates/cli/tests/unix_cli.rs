//! `ecnp` behaves like a Unix tool: at the end of a pipe `ecnp tables | head -2` ends quietly with
//! status 0, and the help's lists are the closed sets themselves.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

#[test]
fn a_closed_pipe_ends_ecnp_tables_quietly() {
    // The kept paper-preset results print ~150 kB of tables, more than a pipe's 64 kB buffer, so
    // the writer meets the closed pipe for certain.
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../measured/paper");
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_ecnp")).arg("tables").arg("--results").arg(&results).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut first = [0u8; 64];
    out.read_exact(&mut first).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "exit 0 like ripgrep: {:?}: {err}", o.status);
    assert!(err.is_empty(), "nothing on stderr: {err}");
}

#[test]
fn the_help_lists_every_experiment_and_every_noise_kind() {
    let help = |cmd: &str| String::from_utf8(Command::new(env!("CARGO_BIN_EXE_ecnp")).args([cmd, "--help"]).output().unwrap().stdout).unwrap();
    let reproduce = help("reproduce").split_whitespace().collect::<Vec<_>>().join(" ");
    for id in ecnp_core::registry::ids() {
        assert!(reproduce.contains(&format!("{id},")) || reproduce.contains(&format!("{id})")), "reproduce --help misses {id}: {reproduce}");
    }
    let eval = help("eval");
    for kind in ecnp_core::NoiseKind::ALL {
        assert!(eval.contains(kind.name()), "eval --help misses {kind}: {eval}");
    }
}
