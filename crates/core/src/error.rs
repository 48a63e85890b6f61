//! The error type of the core crate.

use thiserror::Error;

/// Everything that can go wrong in the core: always a caller's bad argument, named with its value.
#[derive(Debug, Error, PartialEq)]
pub enum CoreError {
    /// A batch slice whose length is not a whole number of samples.
    #[error("batch of {len} values is not a whole number of samples of length {sample_len}")]
    RaggedBatch {
        /// Length of the slice that was passed.
        len: usize,
        /// The per-sample length it was supposed to be a multiple of.
        sample_len: usize,
    },
    /// A sample length of zero.
    #[error("sample length must be at least 1")]
    EmptySample,
    /// An energy budget or density that is not a finite positive number.
    #[error("energy budget must be finite and > 0, got {0}")]
    BadBudget(f64),
    /// A noise level outside its valid range.
    #[error("noise level σ = {shown} is invalid for {kind}: {why}", shown = short_number(*.sigma))]
    BadSigma {
        /// The noise kind's name.
        kind: &'static str,
        /// The rejected level.
        sigma: f64,
        /// What the valid range is.
        why: &'static str,
    },
    /// A noise kind that only makes sense for some sample length (depth drift needs 3-D points).
    #[error("{kind} noise needs samples of length {needed}, got {got}")]
    WrongSampleLen {
        /// The noise kind's name.
        kind: &'static str,
        /// The length it needs.
        needed: usize,
        /// The length it was given.
        got: usize,
    },
    /// Two inputs that must have the same length do not.
    #[error("length mismatch: {left} vs {right}")]
    LengthMismatch {
        /// Length of the first input.
        left: usize,
        /// Length of the second input.
        right: usize,
    },
    /// A statistic that needs more data than it was given.
    #[error("{what} needs at least {needed} values, got {got}")]
    TooFewValues {
        /// The statistic.
        what: &'static str,
        /// How many it needs.
        needed: usize,
        /// How many it got.
        got: usize,
    },
    /// An experiment file without the section of the preset asked for.
    #[error(
        "experiment {experiment} defines no '{preset}' preset (add [presets.{preset}] to its file, or use another preset)"
    )]
    MissingPreset {
        /// The experiment's id.
        experiment: String,
        /// The preset asked for.
        preset: &'static str,
    },
    /// An experiment file with a `[presets.paper]` section.
    #[error(
        "presets.paper: paper is the protocol itself; write it as the file's own settings, not as a preset"
    )]
    PaperPresetDefined,
    /// An experiment id that is not in the registry.
    #[error("unknown experiment '{id}' (expected one of: {known})")]
    UnknownExperiment {
        /// The id asked for.
        id: String,
        /// The registry's ids, comma-separated.
        known: String,
    },
    /// An attack asked to be drawn like noise.
    #[error(
        "{kind} is an attack computed through the model (ecnp-vision's attack), not a noise draw"
    )]
    NeedsModel {
        /// The attack's name.
        kind: &'static str,
    },
    /// An experiment asked of an engine that does not run it.
    #[error("experiment {id} is not a {engine} experiment{hint}")]
    WrongEngine {
        /// The id asked for.
        id: String,
        /// The engine that asked (`vision`, `modular`, `robot`).
        engine: &'static str,
        /// What to ask instead, if anything (starts with its own separator).
        hint: &'static str,
    },
    /// An experiment file that exists but cannot be read.
    #[error("{path}: {why}")]
    SpecUnreadable {
        /// The file.
        path: String,
        /// What the system said.
        why: String,
    },
    /// An experiment file whose `name` is another experiment's.
    #[error(
        "{path}: name = {name:?}, but the file is experiment {id}'s; its results would be written as {name}'s (set name = {id:?})"
    )]
    SpecMisnamed {
        /// The file.
        path: String,
        /// The name it gives.
        name: String,
        /// The experiment it is the file of.
        id: String,
    },
    /// A name that becomes part of a path but is not `[a-z0-9_-]+`.
    #[error("{what} {name:?} must be 1 to 64 characters of a-z, 0-9, _ and - (it names files)")]
    BadName {
        /// What the name is of.
        what: &'static str,
        /// The name.
        name: String,
    },
    /// A measured value that cannot be what it claims to be (a non-finite number, an accuracy
    /// outside [0, 100]): a bug or a misfit input upstream, never written.
    #[error("{experiment}: {what} = {value} of model {model_key} {why}; nothing written")]
    BadValue {
        /// The result's experiment id.
        experiment: String,
        /// The row's model key.
        model_key: String,
        /// Which value (`accuracy`, `clean accuracy`, `retained`).
        what: &'static str,
        /// The value.
        value: f64,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A name outside one of the closed sets.
    #[error("unknown {what} '{value}' (expected one of: {expected})")]
    Parse {
        /// Which set.
        what: &'static str,
        /// The name given.
        value: String,
        /// The set's names.
        expected: String,
    },
}

/// A number as a person writes it: plain where that is short (`0.2`, `2`), else in scientific
/// notation (`1e300`, not Rust's 301-digit plain form).
pub fn short_number(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e6).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// The lines a binary prints for a failed run: the error, then each cause the message does not
/// already say (error types that quote their source in their own text would otherwise print it
/// twice).
pub fn report_lines(e: &(dyn std::error::Error + 'static)) -> Vec<String> {
    let mut lines = vec![format!("error: {e}")];
    let mut said = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !said.contains(&text) {
            lines.push(format!("  caused by: {text}"));
            said.push_str(&text);
        }
        cause = c.source();
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Wrap(&'static str, Option<std::io::Error>);

    impl std::fmt::Display for Wrap {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }

    impl std::error::Error for Wrap {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.1.as_ref().map(|e| e as _)
        }
    }

    #[test]
    fn numbers_are_shown_short() {
        for (x, want) in [
            (0.2, "0.2"),
            (2.0, "2"),
            (1e300, "1e300"),
            (1.5e-7, "1.5e-7"),
            (123456.0, "123456"),
            (f64::NAN, "NaN"),
        ] {
            assert_eq!(short_number(x), want);
        }
    }

    #[test]
    fn a_cause_the_message_already_says_is_not_repeated() {
        let io = || Some(std::io::Error::other("disk full"));
        assert_eq!(
            report_lines(&Wrap("x.json: disk full", io())),
            ["error: x.json: disk full"]
        );
        assert_eq!(
            report_lines(&Wrap("cannot save", io())),
            ["error: cannot save", "  caused by: disk full"]
        );
    }
}
