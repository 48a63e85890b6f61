//! What the machine a run is on offers it.

/// The cores this process may use (its CPU affinity and cgroup quota, as the standard library
/// reads them), at least 1 where the count cannot be read. Every default that divides a machine
/// among threads and jobs (libtorch's intra-op threads, `--jobs`, the plan's wall time, the
/// benches, the robot's episode workers) starts from this one count, so they agree.
pub fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cores_are_the_ones_the_process_may_use_and_never_zero() {
        assert!(cores() >= 1);
        if let Ok(n) = std::thread::available_parallelism() {
            assert_eq!(cores(), n.get());
        }
    }
}
