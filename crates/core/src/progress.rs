//! Where a library's output goes. No library crate of ecnp prints: each takes a [`Progress`] from its
//! caller, which chooses the format (the CLI prints lines to stdout and draws a bar on a terminal;
//! a test collects the lines). A closure taking `&str` is a `Progress` that ignores the steps.

/// The sink for a run's human-readable lines and its step counter.
pub trait Progress {
    /// One finished line (no trailing newline).
    fn line(&mut self, line: &str);

    /// `done` of `total` steps of the current unit of work (a model's training); the default
    /// ignores it.
    fn step(&mut self, done: usize, total: usize) {
        let _ = (done, total);
    }
}

impl<F: FnMut(&str)> Progress for F {
    fn line(&mut self, line: &str) {
        self(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_closure_collects_lines() {
        let mut lines = vec![];
        {
            let mut sink = |l: &str| lines.push(l.to_string());
            let p: &mut dyn Progress = &mut sink;
            p.line("a");
            p.step(1, 2);
            p.line("b");
        }
        assert_eq!(lines, ["a", "b"]);
    }
}
