//! `ecnp data check` and `ecnp data fetch`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use ecnp_vision::data::{self, Source, Split, fetch};

/// The `data` subcommands.
#[derive(Subcommand)]
pub enum DataCommand {
    /// Load CIFAR-10 and print record counts, per-class counts and per-channel mean/std.
    Check {
        /// Folder of batch files, a folder holding the archive, or the archive itself
        /// (default: $ECNP_DATA_DIR, then the user cache).
        #[arg(long)]
        data_dir: Option<PathBuf>,
    },
    /// Download the official cifar-10-binary.tar.gz into the user cache, verify its MD5 and unpack it.
    Fetch,
}

/// Run a `data` subcommand.
pub fn run(cmd: DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Check { data_dir } => check(data_dir),
        DataCommand::Fetch => {
            let root = data::cache_root();
            println!("fetching {} into {}", fetch::OFFICIAL_URL, root.display());
            let dest = fetch::fetch_official(&root)?;
            println!("installed CIFAR-10 at {} (MD5 {} verified)", dest.display(), fetch::OFFICIAL_MD5);
            Ok(())
        }
    }
}

fn check(data_dir: Option<PathBuf>) -> Result<()> {
    let loc = data::resolve(data_dir.as_deref());
    let source = Source::find(&loc.path, loc.origin)?;
    let cifar = source.load()?;
    let kind = match source {
        Source::Dir(_) => "folder",
        Source::Archive(_) => "archive",
    };
    println!("CIFAR-10 at {} ({}, from {})", source.path().display(), kind, loc.origin);
    println!("{:<6} {:>8}  per class (0..9)", "split", "records");
    for (name, split) in [("train", &cifar.train), ("test", &cifar.test)] {
        print_counts(name, split);
    }
    let stats = cifar.train.channel_stats();
    println!("channel  mean    std     (training split, pixels scaled to [0, 1])");
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        println!("{:<8} {:.4}  {:.4}", name, stats.mean[c], stats.std[c]);
    }
    Ok(())
}

fn print_counts(name: &str, split: &Split) {
    let counts: Vec<String> = split.class_counts().iter().map(|c| c.to_string()).collect();
    println!("{:<6} {:>8}  {}", name, split.len(), counts.join(" "));
}
