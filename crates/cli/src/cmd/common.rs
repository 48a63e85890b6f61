//! Flags and set-up shared by the subcommands that run models.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use ecnp_vision::data::{self, Cifar10, Normalization, Source};
use tch::Device;

/// Where to compute.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DeviceChoice {
    /// CUDA when libtorch sees a GPU, else the CPU.
    Auto,
    /// The CPU.
    Cpu,
    /// The first CUDA GPU (an error if there is none).
    Cuda,
}

/// Flags for data, device and threads.
#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// CIFAR-10 location (default: $ECNP_DATA_DIR, then the user cache).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Device.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,
    /// Intra-op threads (default: all cores).
    #[arg(long)]
    pub threads: Option<i32>,
}

impl RunArgs {
    /// Set libtorch's threads and return (device, threads).
    pub fn setup(&self) -> Result<(Device, i32)> {
        let threads = self.threads.unwrap_or_else(|| {
            std::thread::available_parallelism().map(|n| n.get() as i32).unwrap_or(1)
        });
        if threads < 1 {
            bail!("--threads must be at least 1, got {threads}");
        }
        tch::set_num_threads(threads);
        tch::set_num_interop_threads(1);
        let device = match self.device {
            DeviceChoice::Cpu => Device::Cpu,
            DeviceChoice::Auto => Device::cuda_if_available(),
            DeviceChoice::Cuda => {
                if !tch::Cuda::is_available() {
                    bail!("--device cuda: libtorch sees no CUDA GPU on this machine (use --device cpu)");
                }
                Device::Cuda(0)
            }
        };
        Ok((device, threads))
    }

    /// Load CIFAR-10 and its normalisation.
    pub fn load_data(&self) -> Result<(Source, Cifar10, Normalization)> {
        let (source, cifar) = data::load(self.data_dir.as_deref())?;
        let norm = cifar.train.channel_stats();
        Ok((source, cifar, norm))
    }
}
