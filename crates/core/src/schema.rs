//! The version of the result files' layout: written into every result (`results/`, the
//! tolerance map) and checked on reading.

/// The version of the result files' layout this build writes. Files without one are version 1
/// (every reader here still reads them); a file of a newer version is refused with a message.
pub const SCHEMA: u32 = 2;

/// The schema of a file that names none: version 1.
pub(crate) fn legacy_schema() -> u32 {
    1
}

/// Refuse a file written by a newer ecnp, whose fields this build cannot know.
pub fn check_schema(found: u32, what: &str) -> Result<(), String> {
    if found > SCHEMA {
        return Err(format!(
            "{what} has schema {found}, newer than this ecnp's {SCHEMA}: upgrade ecnp to read it (or rerun it with this one into another folder)"
        ));
    }
    Ok(())
}
