//! A closed pipe is a quiet exit with status 0: `ecnp tables | head -2` ends when `head` has read
//! its lines, with no message, as ripgrep does.
//!
//! Rust's runtime ignores SIGPIPE, so a write to a closed pipe returns `BrokenPipe` and every
//! `println!` turns it into a panic (exit 101 and a backtrace). Here SIGPIPE gets a handler that
//! ends the process at once with status 0: the reader has all it asked for, so nothing failed.
//! Only pipes and sockets raise SIGPIPE, so files being written are unaffected; everything a run
//! finished before that write is on disk already (every file is written atomically, and a
//! temporary left by the interrupted one is removed by the next run).

/// The handler: `_exit` is async-signal-safe, and flushing the buffers to a closed pipe would
/// only fail again.
extern "C" fn exit_quietly(_signal: libc::c_int) {
    // SAFETY: _exit may be called from a signal handler; it runs no destructors.
    unsafe { libc::_exit(0) }
}

/// Let a write to a closed pipe end the process quietly with status 0. Call it first in `main`,
/// before any thread starts.
pub fn quiet_on_closed_pipe() {
    // SAFETY: installing a handler that only calls an async-signal-safe function; no handler of
    // ours is replaced (the runtime's disposition is SIG_IGN).
    unsafe {
        libc::signal(
            libc::SIGPIPE,
            exit_quietly as *const () as libc::sighandler_t,
        );
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;
    use std::process::{Command, Stdio};

    #[test]
    #[ignore = "run by the test below as a child process"]
    fn child_writes_forever() {
        super::quiet_on_closed_pipe();
        let line = "a line the reader stops reading\n".repeat(64);
        loop {
            print!("{line}");
            std::io::stdout().flush().unwrap();
        }
    }

    #[test]
    fn a_write_to_a_closed_pipe_ends_the_process_with_status_0_without_a_word() {
        let exe = std::env::current_exe().unwrap();
        let mut child = Command::new(exe)
            .args([
                "--exact",
                "pipe::tests::child_writes_forever",
                "--ignored",
                "--nocapture",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut out = child.stdout.take().unwrap();
        let mut first = [0u8; 16];
        std::io::Read::read_exact(&mut out, &mut first).unwrap();
        drop(out);
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{:?}", o.status);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{err}"
        );
    }
}
