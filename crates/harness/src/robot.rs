//! The robot engine: the `ecnp-robot` binary beside the running one, started as a child process
//! after checking that the libmujoco it needs is where the build put it (a missing library would
//! otherwise surface as the dynamic loader's terse error).

use std::path::{Path, PathBuf};
use std::process::Command;

use ecnp_core::Preset;

use crate::error::{HarnessError, RobotLaunchError};

/// The libmujoco file the robot binary was linked against.
pub const LIBMUJOCO: &str = "libmujoco.so.3.17.0";

/// Overrides where libmujoco is looked for (a relocated install); it is put on the robot binary's
/// LD_LIBRARY_PATH.
pub const MUJOCO_DIR_ENV: &str = "ECNP_MUJOCO_DIR";

/// The robot binary's file name.
pub const ROBOT_BINARY: &str = "ecnp-robot";

/// Where libmujoco should be: `$ECNP_MUJOCO_DIR`, else where the build found it (the robot binary's
/// rpath).
fn mujoco_dir() -> Option<PathBuf> {
    match std::env::var_os(MUJOCO_DIR_ENV).filter(|v| !v.is_empty()) {
        Some(v) => Some(PathBuf::from(v)),
        None => option_env!("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from),
    }
}

/// The `ecnp-robot` binary beside the running one.
pub fn robot_binary() -> Result<PathBuf, HarnessError> {
    let me = std::env::current_exe().map_err(RobotLaunchError::CurrentExe)?;
    let bin = me.with_file_name(ROBOT_BINARY);
    if !bin.is_file() {
        return Err(RobotLaunchError::BinaryMissing(bin).into());
    }
    Ok(bin)
}

/// Check libmujoco is loadable: in the build's folder or on LD_LIBRARY_PATH.
pub fn check_libmujoco() -> Result<(), HarnessError> {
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
    let looked = if looked.is_empty() {
        "nowhere: the build recorded no MUJOCO_DYNAMIC_LINK_DIR".to_string()
    } else {
        looked.join(", ")
    };
    Err(RobotLaunchError::LibraryMissing {
        library: LIBMUJOCO,
        looked,
    }
    .into())
}

/// Make the child die with this process: a kill of `ecnp` (even SIGKILL, which it cannot catch)
/// must not leave `ecnp-robot` running on, re-parented to init, writing beside a rerun. The child
/// asks the kernel for SIGKILL when its parent dies (`PR_SET_PDEATHSIG`, checked against a parent
/// that died before the request took effect) and runs in its own process group.
pub(crate) fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    cmd.process_group(0);
    // SAFETY: the closure runs in the forked child before exec and calls only async-signal-safe
    // functions (prctl, getppid, _exit).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// Run `ecnp-robot` with `args`, its output streaming to this process's; an error if it fails.
pub fn delegate(args: &[String]) -> Result<(), HarnessError> {
    check_libmujoco()?;
    let bin = robot_binary()?;
    let mut cmd = Command::new(&bin);
    cmd.args(args);
    die_with_parent(&mut cmd);
    if let Some(d) = std::env::var_os(MUJOCO_DIR_ENV) {
        let mut paths = vec![PathBuf::from(d)];
        if let Some(p) = std::env::var_os("LD_LIBRARY_PATH") {
            paths.extend(std::env::split_paths(&p));
        }
        let joined =
            std::env::join_paths(paths).map_err(|source| RobotLaunchError::LibraryPath {
                var: MUJOCO_DIR_ENV,
                source,
            })?;
        cmd.env("LD_LIBRARY_PATH", joined);
    }
    let status = cmd.status().map_err(|source| RobotLaunchError::Start {
        bin: bin.clone(),
        source,
    })?;
    match status.code() {
        Some(0) => Ok(()),
        // The loader exits with 127 when a shared library is missing.
        Some(127) => Err(RobotLaunchError::SharedLibrary(bin).into()),
        Some(code) => Err(RobotLaunchError::Failed {
            command: args.first().cloned().unwrap_or_default(),
            code,
        }
        .into()),
        None => Err(RobotLaunchError::Killed.into()),
    }
}

/// One robot run of a reproduction: what `ecnp-robot reproduce` is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotRun<'a> {
    /// The preset.
    pub preset: Preset,
    /// The output folder.
    pub out: &'a Path,
    /// The Menagerie folder (None: the robot binary's own default).
    pub model_dir: Option<&'a Path>,
    /// The experiments folder (None: `./experiments`, else the built-in copy).
    pub experiments_dir: Option<&'a Path>,
    /// Worker threads (None: every core).
    pub threads: Option<i32>,
    /// Grasp attempts per trial instead of the file's (a sensitivity run).
    pub max_attempts: Option<usize>,
    /// The experiment file's id (`exp5`, `exp5_noclamp`).
    pub experiment: &'a str,
}

impl RobotRun<'_> {
    /// The robot binary's arguments for this run.
    pub fn args(&self) -> Vec<String> {
        self.args_of("reproduce")
    }

    /// The robot binary's arguments to run again `per_cell` kept trials of every cell of this
    /// run (`ecnp verify`).
    pub fn verify_args(&self, per_cell: u64) -> Vec<String> {
        let mut args = self.args_of("verify");
        args.extend(["--per-cell".into(), per_cell.to_string()]);
        args
    }

    /// This run's flags after the robot binary's `command`.
    fn args_of(&self, command: &str) -> Vec<String> {
        let mut args: Vec<String> = vec![
            command.into(),
            "--experiment".into(),
            self.experiment.into(),
            "--preset".into(),
            self.preset.name().into(),
            "--out".into(),
            self.out.display().to_string(),
        ];
        if let Some(d) = self.model_dir {
            args.extend(["--model-dir".into(), d.display().to_string()]);
        }
        if let Some(d) = self.experiments_dir {
            args.extend(["--experiments-dir".into(), d.display().to_string()]);
        }
        if let Some(t) = self.threads {
            args.extend(["--threads".into(), t.to_string()]);
        }
        if let Some(n) = self.max_attempts {
            args.extend(["--max-attempts".into(), n.to_string()]);
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_becomes_the_robot_binarys_flags() {
        let out = Path::new("runs/q");
        let run = RobotRun {
            preset: Preset::Quick,
            out,
            model_dir: Some(Path::new("/m")),
            experiments_dir: None,
            threads: Some(2),
            max_attempts: Some(3),
            experiment: "exp5",
        };
        assert_eq!(
            run.args().join(" "),
            "reproduce --experiment exp5 --preset quick --out runs/q --model-dir /m --threads 2 --max-attempts 3"
        );
        let plain = RobotRun {
            model_dir: None,
            threads: None,
            max_attempts: None,
            experiment: "exp5_noclamp",
            ..run
        };
        assert_eq!(
            plain.args().join(" "),
            "reproduce --experiment exp5_noclamp --preset quick --out runs/q"
        );
        assert_eq!(
            plain.verify_args(2).join(" "),
            "verify --experiment exp5_noclamp --preset quick --out runs/q --per-cell 2"
        );
    }
}
