//! Where libtorch computes: the device and the intra-op threads, chosen once per process.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tch::Device;

use crate::error::VisionError;

/// Which device to compute on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// CUDA when libtorch sees a GPU, else the CPU.
    #[default]
    Auto,
    /// The CPU.
    Cpu,
    /// The first CUDA GPU (an error if there is none).
    Cuda,
}

impl DeviceChoice {
    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DeviceChoice::Auto => "auto",
            DeviceChoice::Cpu => "cpu",
            DeviceChoice::Cuda => "cuda",
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DeviceChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<DeviceChoice, String> {
        [DeviceChoice::Auto, DeviceChoice::Cpu, DeviceChoice::Cuda]
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| format!("unknown device '{s}' (expected auto, cpu or cuda)"))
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
        let threads = self.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get() as i32).unwrap_or(1));
        if threads < 1 {
            return Err(VisionError::Config(format!("--threads must be at least 1, got {threads}")));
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
                    return Err(VisionError::Config("--device cuda: libtorch sees no CUDA GPU on this machine (use --device cpu)".into()));
                }
                Device::Cuda(0)
            }
        };
        Ok((device, threads))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_bad_threads_are_refused() {
        for d in [DeviceChoice::Auto, DeviceChoice::Cpu, DeviceChoice::Cuda] {
            assert_eq!(d.name().parse::<DeviceChoice>().unwrap(), d);
        }
        assert_eq!("tpu".parse::<DeviceChoice>().unwrap_err(), "unknown device 'tpu' (expected auto, cpu or cuda)");
        let err = Compute { device: DeviceChoice::Cpu, threads: Some(0) }.setup().unwrap_err().to_string();
        assert_eq!(err, "--threads must be at least 1, got 0");
    }
}
