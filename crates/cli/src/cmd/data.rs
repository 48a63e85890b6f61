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
    /// Download cifar-10-binary.tar.gz into the user cache (resuming an interrupted download), verify
    /// its SHA-256 and MD5 and unpack it. $ECNP_CIFAR_URL names a mirror or a local copy,
    /// $ECNP_CIFAR_SHA256 / $ECNP_CIFAR_MD5 its checksums (default: the official archive's).
    Fetch,
    /// Fetch the Menagerie franka_emika_panda folder for Experiment 5 into the user cache, every file
    /// checked against menagerie.sha256 ($ECNP_MENAGERIE_URL names a mirror or a local folder).
    FetchRobot,
}

/// Run a `data` subcommand.
pub fn run(cmd: DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Check { data_dir } => check(data_dir),
        DataCommand::FetchRobot => fetch_robot(),
        DataCommand::Fetch => {
            let root = data::cache_root();
            let origin = fetch::CifarOrigin::from_env();
            println!("fetching {} into {}", origin.location, root.display());
            let dest = fetch::fetch(&root, &origin, &mut super::common::Console::new())?;
            let pinned: Vec<String> = [("SHA-256", &origin.pins.sha256), ("MD5", &origin.pins.md5)]
                .iter()
                .filter_map(|(k, v)| v.as_ref().map(|v| format!("{k} {v}")))
                .collect();
            println!(
                "installed CIFAR-10 at {} ({} verified)",
                dest.display(),
                if pinned.is_empty() {
                    "no checksum".into()
                } else {
                    pinned.join(", ")
                }
            );
            Ok(())
        }
    }
}

fn fetch_robot() -> Result<()> {
    use ecnp_harness::menagerie;
    let dest = menagerie::cache_dir();
    let base = std::env::var(menagerie::URL_ENV)
        .ok()
        .filter(|v| !v.trim().is_empty())
        .unwrap_or_else(menagerie::upstream);
    println!(
        "fetching the Menagerie Panda from {base} into {}",
        dest.display()
    );
    if dest.exists() {
        std::fs::remove_dir_all(&dest)?;
    }
    menagerie::fetch(&base, &dest, &mut super::common::Console::new())?;
    println!(
        "installed the Menagerie Panda at {} (every file's SHA-256 verified)",
        dest.display()
    );
    Ok(())
}

fn check(data_dir: Option<PathBuf>) -> Result<()> {
    let loc = data::resolve(data_dir.as_deref());
    let source = Source::find(&loc.path, loc.origin.name())?;
    let cifar = source.load()?;
    let kind = match source {
        Source::Dir(_) => "folder",
        Source::Archive(_) => "archive",
    };
    println!(
        "CIFAR-10 at {} ({}, from {})",
        source.path().display(),
        kind,
        loc.origin
    );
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
