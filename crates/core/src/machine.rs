//! What the machine a run is on offers it.

/// The cores this process may use (its CPU affinity and cgroup quota, as the standard library
/// reads them), at least 1 where the count cannot be read. Every default that divides a machine
/// among threads and jobs (libtorch's intra-op threads, `--jobs`, the plan's wall time, the
/// benches, the robot's episode workers) starts from this one count, so they agree.
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The CPU this process runs on, as its records name it: the model name with the family and model
/// numbers (two generations of AMD EPYC share the name "AMD EPYC", and vision timings and last
/// bits differ between them), or the architecture alone where `/proc/cpuinfo` cannot be read.
pub fn cpu() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| cpu_from_cpuinfo(&text))
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// [`cpu`] from the text of a Linux `/proc/cpuinfo` (its first processor's block); `None` when it
/// names no model.
fn cpu_from_cpuinfo(text: &str) -> Option<String> {
    let first = text.split("\n\n").next()?;
    let field = |name: &str| {
        first.lines().find_map(|line| {
            let (k, v) = line.split_once(':')?;
            (k.trim() == name).then(|| v.trim().to_string())
        })
    };
    let name = field("model name").filter(|n| !n.is_empty())?;
    Some(match (field("cpu family"), field("model")) {
        (Some(family), Some(model)) => format!("{name} (family {family}, model {model})"),
        _ => name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_named_with_its_family_and_model() {
        // The first block of this project's Zen 3 machine's /proc/cpuinfo, shortened.
        let zen3 = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2\n\nprocessor\t: 1\ncpu family\t: 23\nmodel\t\t: 49\nmodel name\t: other\n";
        assert_eq!(
            cpu_from_cpuinfo(zen3).as_deref(),
            Some("AMD EPYC (family 25, model 1)")
        );
        // An ARM kernel names no family: the model name alone; no name at all: nothing.
        assert_eq!(
            cpu_from_cpuinfo("processor\t: 0\nmodel name\t: Neoverse-V2\n").as_deref(),
            Some("Neoverse-V2")
        );
        assert_eq!(
            cpu_from_cpuinfo("processor\t: 0\nBogoMIPS\t: 50.00\n"),
            None
        );
        assert!(!cpu().is_empty());
    }

    #[test]
    fn the_cores_are_the_ones_the_process_may_use_and_never_zero() {
        assert!(cores() >= 1);
        if let Ok(n) = std::thread::available_parallelism() {
            assert_eq!(cores(), n.get());
        }
    }
}
