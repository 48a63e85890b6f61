//! Where libtorch computes: the device and the intra-op threads, chosen once per process.

use serde::{Deserialize, Serialize};
use tch::Device;

use crate::error::VisionError;

ecnp_core::closed_set! {
    /// Which device to compute on.
    #[derive(Default)]
    pub enum DeviceChoice: "device" {
        /// CUDA when libtorch sees a GPU, else the CPU.
        #[default]
        Auto => "auto",
        /// The CPU.
        Cpu => "cpu",
        /// The first CUDA GPU (an error if there is none).
        Cuda => "cuda",
    }
}

/// The compute settings of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Compute {
    /// The device.
    pub device: DeviceChoice,
    /// Intra-op threads (None: every core).
    pub threads: Option<i32>,
}

impl Compute {
    /// Set libtorch's intra-op threads (and, once per process, one inter-op thread) and pick the
    /// device; returns (device, threads).
    pub fn setup(&self) -> Result<(Device, i32), VisionError> {
        let threads = self
            .threads
            .unwrap_or_else(|| i32::try_from(ecnp_core::machine::cores()).unwrap_or(i32::MAX));
        if threads < 1 {
            return Err(VisionError::Flag {
                flag: "--threads",
                why: format!("must be at least 1, got {threads}"),
            });
        }
        tch::set_num_threads(threads);
        // libtorch accepts the inter-op pool's size once per process, before any parallel work; a
        // process that runs several experiments (a test, a notebook) sets it on the first call.
        static INTEROP: std::sync::Once = std::sync::Once::new();
        INTEROP.call_once(|| tch::set_num_interop_threads(1));
        let device = match self.device {
            DeviceChoice::Cpu => Device::Cpu,
            DeviceChoice::Auto => Device::cuda_if_available(),
            DeviceChoice::Cuda => {
                if !tch::Cuda::is_available() {
                    return Err(VisionError::Flag {
                        flag: "--device cuda",
                        why: "libtorch sees no CUDA GPU on this machine (use --device cpu)".into(),
                    });
                }
                Device::Cuda(0)
            }
        };
        Ok((device, threads))
    }
}

/// PyTorch's own switch for backing its large CPU allocations with transparent huge pages.
pub const HUGE_PAGES_ENV: &str = "THP_MEM_ALLOC_ENABLE";

/// Ask libtorch's CPU allocator for transparent huge pages (PyTorch's [`HUGE_PAGES_ENV`]) unless
/// the environment already sets it either way. Call first thing in `main`, before any thread is
/// started and before libtorch allocates (it reads the switch once); workers inherit it.
///
/// Why: a training step allocates and frees activations of tens of MB, beyond glibc's mmap
/// threshold, so every step maps them afresh and faults them in page by page (what that cost,
/// measured: `docs/timings.md`). Only the allocation's alignment and paging change, never a
/// value: a model trained either way has the same weights, byte for byte.
pub fn prefer_huge_pages() {
    if std::env::var_os(HUGE_PAGES_ENV).is_none() {
        // SAFETY: called at the start of `main`, before any other thread exists, so nothing can
        // read the environment while it changes.
        unsafe { std::env::set_var(HUGE_PAGES_ENV, "1") };
    }
}

/// The huge-page switch libtorch's allocator sees in this process ("unset" when none), for the
/// benchmarks' records: a throughput is comparable only under the same setting.
pub fn huge_pages() -> String {
    std::env::var(HUGE_PAGES_ENV).unwrap_or_else(|_| "unset".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_bad_threads_are_refused() {
        for d in [DeviceChoice::Auto, DeviceChoice::Cpu, DeviceChoice::Cuda] {
            assert_eq!(d.name().parse::<DeviceChoice>().unwrap(), d);
        }
        assert_eq!(
            "tpu".parse::<DeviceChoice>().unwrap_err().to_string(),
            "unknown device 'tpu' (expected one of: auto, cpu, cuda)"
        );
        let err = Compute {
            device: DeviceChoice::Cpu,
            threads: Some(0),
        }
        .setup()
        .unwrap_err()
        .to_string();
        assert_eq!(err, "--threads: must be at least 1, got 0");
    }
}
