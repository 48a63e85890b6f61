//! `ecnp robot …`: hands over to the `ecnp-robot` binary beside this one, after checking that the
//! libmujoco it needs is where the build put it (a missing library would otherwise surface as the
//! dynamic loader's terse error).

use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};

/// The libmujoco file the robot binary was linked against.
pub const LIBMUJOCO: &str = "libmujoco.so.3.17.0";

/// Overrides where libmujoco is looked for (a relocated install); it is put on the robot binary's
/// LD_LIBRARY_PATH.
pub const MUJOCO_DIR_ENV: &str = "ECNP_MUJOCO_DIR";

/// Where libmujoco should be: `$ECNP_MUJOCO_DIR`, else where the build found it (the robot binary's
/// rpath).
fn mujoco_dir() -> Option<PathBuf> {
    match std::env::var_os(MUJOCO_DIR_ENV).filter(|v| !v.is_empty()) {
        Some(v) => Some(PathBuf::from(v)),
        None => option_env!("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from),
    }
}

/// The `ecnp-robot` binary beside the running one.
pub fn robot_binary() -> Result<PathBuf> {
    let me = std::env::current_exe().context("cannot locate the running ecnp binary")?;
    let bin = me.with_file_name("ecnp-robot");
    if !bin.is_file() {
        bail!("{}: not found; build the workspace (`make build`) so that ecnp-robot sits beside ecnp", bin.display());
    }
    Ok(bin)
}

/// Check libmujoco is loadable: in the build's folder or on LD_LIBRARY_PATH.
pub fn check_libmujoco() -> Result<()> {
    let mut looked = vec![];
    let mut dirs: Vec<PathBuf> = mujoco_dir().into_iter().collect();
    if std::env::var_os(MUJOCO_DIR_ENV).is_none()
        && let Some(p) = std::env::var_os("LD_LIBRARY_PATH")
    {
        dirs.extend(std::env::split_paths(&p));
    }
    for d in dirs {
        if d.join(LIBMUJOCO).is_file() {
            return Ok(());
        }
        looked.push(d.display().to_string());
    }
    bail!(
        "{LIBMUJOCO} not found (looked in: {}); run `make setup`, which unpacks it from the PyPI wheel \
         mujoco==3.17.0 into .deps/, or put a folder holding it on LD_LIBRARY_PATH",
        if looked.is_empty() { "nowhere: the build recorded no MUJOCO_DYNAMIC_LINK_DIR".to_string() } else { looked.join(", ") }
    )
}

/// Run `ecnp-robot` with `args`, streaming its output; an error if it fails.
pub fn delegate(args: &[String]) -> Result<()> {
    check_libmujoco()?;
    let bin = robot_binary()?;
    let mut cmd = Command::new(&bin);
    cmd.args(args);
    if let Some(d) = std::env::var_os(MUJOCO_DIR_ENV) {
        let mut paths = vec![PathBuf::from(d)];
        if let Some(p) = std::env::var_os("LD_LIBRARY_PATH") {
            paths.extend(std::env::split_paths(&p));
        }
        cmd.env("LD_LIBRARY_PATH", std::env::join_paths(paths)?);
    }
    let status = cmd.status().with_context(|| format!("cannot start {}", bin.display()))?;
    match status.code() {
        Some(0) => Ok(()),
        // The loader exits with 127 when a shared library is missing.
        Some(127) => bail!("{} could not start (exit 127): a shared library is missing; run `make setup`", bin.display()),
        Some(c) => bail!("ecnp robot {} failed (exit {c})", args.first().map(String::as_str).unwrap_or("")),
        None => bail!("ecnp robot was killed by a signal"),
    }
}
