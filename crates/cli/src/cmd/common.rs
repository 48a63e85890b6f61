//! Flags and set-up shared by the subcommands that run models, and the console they report to.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_core::Progress;
use ecnp_vision::compute::{Compute, DeviceChoice};
use ecnp_vision::data::{self, Cifar10, Normalization, Source};
use indicatif::{ProgressBar, ProgressStyle};
use tch::Device;

/// Flags for data, device and threads.
#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// CIFAR-10 location (default: $ECNP_DATA_DIR, then the user cache).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Device (auto: CUDA when libtorch sees a GPU, else the CPU; cuda: an error without a GPU).
    #[arg(long, default_value = "auto", value_parser = ecnp_core::closed_set::parser::<DeviceChoice>())]
    pub device: DeviceChoice,
    /// Intra-op threads per model (default: all cores; with `reproduce --jobs N`, the cores divided by N).
    #[arg(long)]
    pub threads: Option<i32>,
}

impl RunArgs {
    /// The compute settings.
    pub fn compute(&self) -> Compute {
        Compute {
            device: self.device,
            threads: self.threads,
        }
    }

    /// Set libtorch's threads and return (device, threads).
    pub fn setup(&self) -> Result<(Device, i32)> {
        Ok(self.compute().setup()?)
    }

    /// Load CIFAR-10 and its normalisation.
    pub fn load_data(&self) -> Result<(Source, Cifar10, Normalization)> {
        // Found or fetched exactly as `ecnp reproduce` does.
        let (source, cifar) = data::ensure(self.data_dir.as_deref(), &mut Console::new())?;
        let norm = cifar.train.channel_stats();
        Ok((source, cifar, norm))
    }
}

/// The terminal: every library line on stdout, and a step bar for training on stderr (drawn only
/// when stderr is a terminal, so logs and pipes get the lines alone).
#[derive(Default)]
pub struct Console {
    bar: Option<ProgressBar>,
}

impl Console {
    /// A console without a bar until the first step.
    pub fn new() -> Console {
        Console::default()
    }
}

impl Progress for Console {
    fn line(&mut self, line: &str) {
        let print = || {
            println!("{line}");
            let _ = std::io::stdout().flush();
        };
        match &self.bar {
            Some(bar) => bar.suspend(print),
            None => print(),
        }
    }

    fn step(&mut self, done: usize, total: usize) {
        let bar = self.bar.get_or_insert_with(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template("    {bar:30} {pos}/{len} steps {elapsed}")
                    .expect("template"),
            );
            bar
        });
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        if done >= total {
            bar.finish_and_clear();
            self.bar = None;
        }
    }
}
