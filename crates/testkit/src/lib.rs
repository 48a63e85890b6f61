//! What the project's tests need from the machine they run on, and what a missing piece means.
//!
//! Some tests need more than the source tree: the Menagerie Panda, the real CIFAR-10, root (to
//! mount a small tmpfs), Slurm's daemons. Where such a prerequisite is missing:
//! - under CI (the environment variable `CI` is `true` or `1`; `.ci/run` sets it), the test
//!   **fails**, naming the prerequisite: CI is where every test must run, and a test that
//!   returned early there would pass having checked nothing;
//! - elsewhere (a laptop without the model, a user without root) the test prints
//!   `SKIPPED <test>: <why>` straight to the terminal, past the test harness's output capture, and
//!   passes having asserted nothing, so that a skip is always seen and never mistaken for a pass.
//!
//! A dev-dependency only: nothing in the product links it.

use std::io::Write;
use std::path::PathBuf;

/// Whether this process runs under CI (`CI` set to `true` or `1`, as CI services and `.ci/run`
/// set it).
pub fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// The running test's name (libtest names each test's thread after it).
fn test_name() -> String {
    std::thread::current()
        .name()
        .filter(|n| *n != "main")
        .unwrap_or("this test")
        .to_string()
}

/// The line a skipped test prints.
fn skip_line(test: &str, why: &str) -> String {
    format!("SKIPPED {test}: {why}")
}

/// A prerequisite of the running test is missing (`why` names it and how to provide it): under CI
/// this panics, failing the test; elsewhere it prints the skip by name and returns, and the test
/// should return too.
///
/// # Panics
/// Under CI, always.
pub fn skip(why: &str) {
    let line = skip_line(&test_name(), why);
    if under_ci() {
        panic!("{line} — under CI every prerequisite must be present, so this test fails instead");
    }
    // Past libtest's capture (which takes only the print macros), so the skip is seen.
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// The folder an environment variable names, for a test that needs it: `Some(path)` when `var` is
/// set and non-empty, else [`skip`] with `what` (then `None`).
pub fn env_dir(var: &str, what: &str) -> Option<PathBuf> {
    match std::env::var_os(var).filter(|v| !v.is_empty()) {
        Some(v) => Some(PathBuf::from(v)),
        None => {
            skip(&format!(
                "{var} is not set; it must name {what} (`make test` and `.ci/run` set it)"
            ));
            None
        }
    }
}

/// A test that needs optional hardware (a CUDA GPU) the machine lacks: such hardware is no
/// prerequisite of CI, so the test prints `SKIPPED <test>: <why>` and passes having asserted
/// nothing, under CI too, unless `require` (an environment variable such as `ECNP_REQUIRE_CUDA`)
/// is `1` or `true`: a machine that has the hardware sets it, and there the absence fails the test.
///
/// # Panics
/// When `require` is set.
pub fn optional_hardware(require: &str, why: &str) {
    let line = skip_line(&test_name(), why);
    if std::env::var(require).is_ok_and(|v| v == "true" || v == "1") {
        panic!("{line} — {require} is set, so this machine must have it");
    }
    let _ = writeln!(std::io::stderr(), "{line}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_skip_names_the_test_and_the_reason() {
        assert_eq!(
            skip_line("robot::grasps", "ECNP_MENAGERIE_DIR is not set"),
            "SKIPPED robot::grasps: ECNP_MENAGERIE_DIR is not set"
        );
        // libtest runs each test on a thread named after it.
        assert_eq!(test_name(), "tests::a_skip_names_the_test_and_the_reason");
    }

    #[test]
    fn under_ci_a_missing_prerequisite_fails_and_elsewhere_it_is_skipped() {
        // The decision as a child process sees it: `CI` is the only input.
        let exe = std::env::current_exe().unwrap();
        let run = |ci: Option<&str>| {
            let mut c = std::process::Command::new(&exe);
            c.args([
                "--exact",
                "tests::child_needs_a_missing_folder",
                "--ignored",
            ]);
            match ci {
                Some(v) => c.env("CI", v),
                None => c.env_remove("CI"),
            };
            c.env_remove("ECNP_TESTKIT_ABSENT").output().unwrap()
        };
        for (ci, fails) in [
            (Some("true"), true),
            (Some("1"), true),
            (None, false),
            (Some("false"), false),
        ] {
            let o = run(ci);
            let err = String::from_utf8_lossy(&o.stderr).into_owned()
                + &String::from_utf8_lossy(&o.stdout);
            assert_eq!(!o.status.success(), fails, "CI={ci:?}: {err}");
            assert!(
                err.contains(
                    "SKIPPED tests::child_needs_a_missing_folder: ECNP_TESTKIT_ABSENT is not set"
                ),
                "CI={ci:?}: {err}"
            );
        }
    }

    #[test]
    fn missing_optional_hardware_is_a_named_skip_even_under_ci_unless_required() {
        let exe = std::env::current_exe().unwrap();
        let run = |ci: bool, require: Option<&str>| {
            let mut c = std::process::Command::new(&exe);
            c.args([
                "--exact",
                "tests::child_needs_optional_hardware",
                "--ignored",
            ]);
            if ci {
                c.env("CI", "true")
            } else {
                c.env_remove("CI")
            };
            match require {
                Some(v) => c.env("ECNP_TESTKIT_REQUIRE", v),
                None => c.env_remove("ECNP_TESTKIT_REQUIRE"),
            };
            c.output().unwrap()
        };
        for (ci, require, fails) in [
            (true, None, false),
            (false, None, false),
            (true, Some("1"), true),
            (false, Some("true"), true),
            (true, Some("0"), false),
        ] {
            let o = run(ci, require);
            let err = String::from_utf8_lossy(&o.stderr).into_owned()
                + &String::from_utf8_lossy(&o.stdout);
            assert_eq!(
                !o.status.success(),
                fails,
                "CI={ci} require={require:?}: {err}"
            );
            assert!(
                err.contains("SKIPPED tests::child_needs_optional_hardware: no such device here"),
                "{err}"
            );
        }
    }

    /// Run by the test above in a child process.
    #[test]
    #[ignore = "run as a child process by missing_optional_hardware_is_a_named_skip_even_under_ci_unless_required"]
    fn child_needs_optional_hardware() {
        optional_hardware("ECNP_TESTKIT_REQUIRE", "no such device here");
    }

    /// Run by the test above in a child process, with `CI` set or not.
    #[test]
    #[ignore = "run as a child process by under_ci_a_missing_prerequisite_fails_and_elsewhere_it_is_skipped"]
    fn child_needs_a_missing_folder() {
        let Some(_) = env_dir("ECNP_TESTKIT_ABSENT", "a folder no test provides") else {
            return;
        };
        unreachable!("the variable is never set");
    }
}
