//! `ecnp-robot`: the robot experiment's own binary (the only one linked against libmujoco). Users
//! reach it through `ecnp robot …` and `ecnp reproduce exp5`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ecnp_core::Preset;
use ecnp_core::position::{PositionNoiseKind, Seam, SeamMode};
use ecnp_robot::experiment::{self, Exp5Spec, TrialJob};
use ecnp_robot::robot::Robot;
use ecnp_robot::scene;

/// Experiment 5: the MuJoCo Franka Panda pick-and-place pipeline.
#[derive(Parser)]
#[command(name = "ecnp robot", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one trial and print its phase log with timings.
    Demo {
        /// Menagerie franka_emika_panda folder (default: $ECNP_MENAGERIE_DIR).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        /// Perception noise (none: the clean control).
        #[arg(long, default_value = "depth_drift", value_parser = clap::builder::PossibleValuesParser::new(std::iter::once("none").chain(<PositionNoiseKind as ecnp_core::closed_set::ClosedSet>::NAMES.iter().copied())))]
        noise: String,
        /// σ, m.
        #[arg(long, default_value_t = 0.04)]
        sigma: f64,
        /// The seam.
        #[arg(long, default_value = "conservation", value_parser = ecnp_core::closed_set::parser::<SeamMode>())]
        seam: SeamMode,
        /// Run seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Trial index.
        #[arg(long, default_value_t = 0)]
        trial: u64,
        /// Write the TCP, cube and finger trajectories to this CSV file.
        #[arg(long)]
        record: Option<PathBuf>,
    },
    /// Run Experiment 5 (resumable) and print Table 7.
    Reproduce {
        #[command(flatten)]
        run: RunFlags,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Run again the first trials of every cell of a kept run and compare them with their
    /// records (what `ecnp verify` asks of each robot result); fails naming each that differs.
    Verify {
        #[command(flatten)]
        run: RunFlags,
        /// Trials run again per cell (the first of the first run seed).
        #[arg(long, default_value_t = 2)]
        per_cell: u64,
        /// Worker threads (ignored: a replay is short and runs on one).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// The camera's coverage of the table: the clean perception error with the cube resting at
    /// each position of a grid and each yaw, as a table of mm by yaw, y and x.
    Coverage {
        /// Menagerie franka_emika_panda folder (default: $ECNP_MENAGERIE_DIR).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        /// Folder of experiment TOML files (default: ./experiments, else the built-in copy).
        #[arg(long)]
        experiments_dir: Option<PathBuf>,
        /// The camera experiment whose camera, perception and base errors are used.
        #[arg(long, default_value = "exp5_camera")]
        experiment: String,
        /// x range, m: FROM,TO.
        #[arg(long, value_delimiter = ',', num_args = 1, default_values_t = ecnp_robot::coverage::Region::WORKSPACE.x)]
        x: Vec<f64>,
        /// y range, m: FROM,TO.
        #[arg(long, value_delimiter = ',', num_args = 1, default_values_t = ecnp_robot::coverage::Region::WORKSPACE.y, allow_hyphen_values = true)]
        y: Vec<f64>,
        /// Grid step, m.
        #[arg(long, default_value_t = ecnp_robot::coverage::Region::WORKSPACE.step)]
        step: f64,
        /// The cube's yaws, degrees: a comma-separated list, each within ±45°.
        #[arg(long, value_delimiter = ',', num_args = 1, default_values_t = [0.0], allow_hyphen_values = true)]
        yaw: Vec<f64>,
        /// Another camera position than the experiment's, m: X,Y,Z (to try a mount).
        #[arg(long, value_delimiter = ',', num_args = 1, allow_hyphen_values = true)]
        position: Option<Vec<f64>>,
        /// Another point the camera looks at, m: X,Y,Z.
        #[arg(long, value_delimiter = ',', num_args = 1, allow_hyphen_values = true)]
        look_at: Option<Vec<f64>>,
        /// Another vertical field of view, degrees.
        #[arg(long)]
        fov_y_deg: Option<f64>,
        /// Another image size, pixels: WIDTH,HEIGHT.
        #[arg(long, value_delimiter = ',', num_args = 1)]
        pixels: Option<Vec<usize>>,
        /// Leave the arm out of the image (what a look with the arm moved out of the way sees).
        #[arg(long)]
        arm_hidden: bool,
        /// Move the hand here before each look, m: X,Y,Z (the sequencer's `look_from`; default:
        /// the experiment's, else the arm waits at home).
        #[arg(long, value_delimiter = ',', num_args = 1)]
        look_from: Option<Vec<f64>>,
    },
    /// The controller's tolerance map (fixed perception offsets along x, y, z and radially, both
    /// seams), the Exp 5 cells it predicts, and those beside the measured ones of `--out`.
    Tolerance {
        /// Output folder: writes results/exp5_tolerance.json; reads results/exp5.json and
        /// robot/exp5-trials.jsonl if there.
        #[arg(long, default_value = "runs/quick")]
        out: PathBuf,
        /// The preset of the output folder's runs, recorded in the result (the map has no
        /// reduced form).
        #[arg(long, default_value = "quick", value_parser = ecnp_core::closed_set::parser::<Preset>())]
        preset: Preset,
        /// Menagerie franka_emika_panda folder (default: $ECNP_MENAGERIE_DIR).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        /// Folder of experiment TOML files (default: ./experiments, else the built-in copy).
        #[arg(long)]
        experiments_dir: Option<PathBuf>,
        /// The largest offset, mm.
        #[arg(long, default_value_t = 60.0)]
        max_mm: f64,
        /// The step between offsets, mm.
        #[arg(long, default_value_t = 5.0)]
        step_mm: f64,
        /// Monte Carlo draws per predicted cell.
        #[arg(long, default_value_t = 20_000)]
        draws: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Check a Menagerie folder against the SHA-256 list shipped with ecnp.
    VerifyModel {
        /// The folder.
        #[arg(long)]
        model_dir: Option<PathBuf>,
    },
}

/// Which run of a robot experiment: what `reproduce` makes and `verify` checks.
#[derive(clap::Args)]
struct RunFlags {
    /// The preset (for `verify`: the one the kept run was made at).
    #[arg(long, default_value = "quick", value_parser = ecnp_core::closed_set::parser::<Preset>())]
    preset: Preset,
    /// Output folder (for `verify`: the run folder holding robot/<name>-trials.jsonl).
    #[arg(long, default_value = "runs/quick")]
    out: PathBuf,
    /// Menagerie franka_emika_panda folder (default: $ECNP_MENAGERIE_DIR).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// Folder of experiment TOML files (default: ./experiments, else the built-in copy).
    #[arg(long)]
    experiments_dir: Option<PathBuf>,
    /// Grasp attempts per trial instead of exp5.toml's: a sensitivity run, written as
    /// `exp5_attempts<N>` beside the main one.
    #[arg(long)]
    max_attempts: Option<usize>,
    /// Which robot experiment file: `exp5`, or a variant of it such as `exp5_noclamp`.
    #[arg(long, default_value = "exp5")]
    experiment: String,
}

impl RunFlags {
    /// The experiment file's spec at the asked grasp attempts.
    fn spec(&self) -> Result<Exp5Spec> {
        let spec = Exp5Spec::load(&self.experiment, self.experiments_dir.as_deref())?;
        Ok(match self.max_attempts {
            Some(n) => spec.with_max_attempts(n)?,
            None => spec,
        })
    }
}

fn parse_noise(s: &str) -> Result<Option<PositionNoiseKind>> {
    if s == "none" {
        return Ok(None);
    }
    PositionNoiseKind::from_name(s).map(Some).with_context(|| {
        format!(
            "--noise '{s}' is not one of: none, {}",
            PositionNoiseKind::names(", ")
        )
    })
}

fn demo(
    model_dir: Option<PathBuf>,
    noise: String,
    sigma: f64,
    seam: SeamMode,
    seed: u64,
    trial: u64,
    record: Option<PathBuf>,
) -> Result<()> {
    let kind = parse_noise(&noise)?;
    let dir = scene::resolve_model_dir(model_dir.as_deref())?;
    let robot = Robot::load(&dir, Default::default())?;
    let (p_clean, cons) = experiment::calibrate(&robot)?;
    let job = TrialJob {
        noise: kind,
        sigma: if kind.is_none() { 0.0 } else { sigma },
        source: None,
        seam,
        calibration: Default::default(),
        seed,
        trial,
    };
    let t0 = std::time::Instant::now();
    let Seam::Conservation { e0 } = cons else {
        unreachable!("calibrate returns a conservation seam")
    };
    let (outcome, sim) = experiment::run_trial(
        &robot,
        &Default::default(),
        &job,
        &experiment::Calibrated::new(&robot, e0, None),
        None,
        record.is_some(),
    );
    println!(
        "ecnp robot demo · noise {noise} σ = {} m · seam {} · seed {seed} trial {trial}",
        job.sigma,
        seam.name()
    );
    println!(
        "p_clean = ({:.4}, {:.4}, {:.4}), {cons:?}",
        p_clean[0], p_clean[1], p_clean[2]
    );
    for (i, t) in outcome.targets.iter().enumerate() {
        println!(
            "attempt {}: the controller received ({:.4}, {:.4}, {:.4})",
            i + 1,
            t[0],
            t[1],
            t[2]
        );
    }
    println!(
        "{:>3} {:<10} {:>7} {:>7} {:>8}  {:<4} note",
        "try", "phase", "t0 (s)", "t1 (s)", "wall ms", "ok"
    );
    for r in &outcome.log {
        println!(
            "{:>3} {:<10} {:>7.3} {:>7.3} {:>8.1}  {:<4} {}",
            r.attempt,
            r.phase.name(),
            r.t_start,
            r.t_end,
            r.wall_ms,
            if r.ok { "yes" } else { "no" },
            r.note
        );
    }
    println!(
        "success (verified grasp): {} · placed: {} · attempts: {} · {:.2} s simulated in {:.2} s",
        outcome.success,
        outcome.placed,
        outcome.attempts,
        sim.time(),
        t0.elapsed().as_secs_f64()
    );
    if let (Some(path), Some(samples)) = (record, &sim.record) {
        let mut s = String::from("t,tcp_x,tcp_y,tcp_z,cube_x,cube_y,cube_z,finger_1,finger_2\n");
        for x in samples {
            s.push_str(&format!(
                "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}\n",
                x.t,
                x.tcp[0],
                x.tcp[1],
                x.tcp[2],
                x.cube[0],
                x.cube[1],
                x.cube[2],
                x.fingers[0],
                x.fingers[1]
            ));
        }
        ecnp_core::io::write_atomic(&path, s.as_bytes())
            .with_context(|| format!("{}: cannot write", path.display()))?;
        println!("recorded {} samples to {}", samples.len(), path.display());
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo {
            model_dir,
            noise,
            sigma,
            seam,
            seed,
            trial,
            record,
        } => demo(model_dir, noise, sigma, seam, seed, trial, record),
        Command::Reproduce { run, threads } => {
            let (spec, preset) = (run.spec()?, run.preset);
            spec.resolve(preset)?;
            let (dir, out) = (scene::resolve_model_dir(run.model_dir.as_deref())?, run.out);
            let threads = threads.unwrap_or_else(ecnp_core::machine::cores);
            let mut log = |l: &str| {
                println!("{l}");
                let _ = std::io::stdout().flush();
            };
            let t0 = std::time::Instant::now();
            let result = experiment::run(&spec, preset, &dir, &out, threads, &mut log)?;
            experiment::write_result(&out, &result)?;
            println!(
                "{} finished in {:.0} s\n",
                result.experiment,
                t0.elapsed().as_secs_f64()
            );
            // The tables every command shows for this result (a workspace grid's, a camera's too).
            for t in
                ecnp_report::catalogue::tables_of(&ecnp_core::results::AnyResult::Robot(result))
            {
                println!("{}", t.to_text());
            }
            Ok(())
        }
        Command::Verify {
            run,
            per_cell,
            threads: _,
        } => {
            let (spec, preset) = (run.spec()?, run.preset);
            let (dir, out) = (scene::resolve_model_dir(run.model_dir.as_deref())?, run.out);
            let t0 = std::time::Instant::now();
            let r = experiment::replay(&spec, preset, &dir, &out, per_cell)?;
            for m in &r.mismatches {
                println!("  FAILED {m}");
            }
            println!(
                "{}: {} kept trials run again in {:.1} s, {} differ",
                spec.name,
                r.compared,
                t0.elapsed().as_secs_f64(),
                r.mismatches.len()
            );
            anyhow::ensure!(
                r.mismatches.is_empty(),
                "{}: {} kept trial(s) not given back here; the first: {}",
                spec.name,
                r.mismatches.len(),
                r.mismatches[0]
            );
            anyhow::ensure!(
                r.compared > 0,
                "{}: no kept trial under {} to run again",
                spec.name,
                out.display()
            );
            Ok(())
        }
        Command::Coverage {
            model_dir,
            experiments_dir,
            experiment: id,
            x,
            y,
            step,
            yaw,
            position,
            look_at,
            fov_y_deg,
            pixels,
            arm_hidden,
            look_from,
        } => {
            for (flag, v, n) in [
                ("--x", Some(&x), 2),
                ("--y", Some(&y), 2),
                ("--position", position.as_ref(), 3),
                ("--look-at", look_at.as_ref(), 3),
                ("--look-from", look_from.as_ref(), 3),
            ] {
                if let Some(v) = v {
                    anyhow::ensure!(
                        v.len() == n,
                        "{flag} takes {n} comma-separated values, got {}",
                        v.len()
                    );
                }
            }
            if let Some(p) = &pixels {
                anyhow::ensure!(
                    p.len() == 2,
                    "--pixels takes WIDTH,HEIGHT, got {} values",
                    p.len()
                );
            }
            let spec = Exp5Spec::load(&id, experiments_dir.as_deref())?;
            let mut camera = spec.camera.clone().with_context(|| {
                format!("{id} has no [camera] section: the coverage map is a camera's")
            })?;
            let c = &mut camera.camera;
            if let Some(p) = position {
                c.position = [p[0], p[1], p[2]];
            }
            if let Some(p) = look_at {
                c.look_at = [p[0], p[1], p[2]];
            }
            c.fov_y_deg = fov_y_deg.unwrap_or(c.fov_y_deg);
            if let Some(p) = pixels {
                (c.width, c.height) = (p[0], p[1]);
            }
            c.check()
                .map_err(|why| anyhow::anyhow!("the camera: {why}"))?;
            camera.base.arm_occludes &= !arm_hidden;
            let camera = &camera;
            let dir = scene::resolve_model_dir(model_dir.as_deref())?;
            ecnp_robot::coverage::CoverageSpec {
                step,
                yaw_deg: yaw.clone(),
            }
            .check()
            .map_err(|why| anyhow::anyhow!("--step, --yaw: {why}"))?;
            let region = ecnp_robot::coverage::Region {
                x: [x[0], x[1]],
                y: [y[0], y[1]],
                step,
            };
            let t0 = std::time::Instant::now();
            let look_from = look_from
                .map(|p| [p[0], p[1], p[2]])
                .or(spec.sequencer.look_from);
            let robot = Robot::load(&dir, spec.scene.clone())?;
            let map = ecnp_robot::coverage::coverage(&robot, camera, &region, &yaw, look_from)?;
            println!("{}", ecnp_report::tables::coverage_table(&map).to_text());
            println!(
                "{}: {} looks in {:.0} s",
                spec.name,
                map.looks.len(),
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
        Command::Tolerance {
            out,
            preset,
            model_dir,
            experiments_dir,
            max_mm,
            step_mm,
            draws,
            threads,
        } => {
            anyhow::ensure!(
                max_mm > 0.0 && step_mm > 0.0 && step_mm <= max_mm,
                "--max-mm and --step-mm must be > 0, the step at most the maximum"
            );
            let spec = Exp5Spec::load("exp5", experiments_dir.as_deref())?;
            let dir = scene::resolve_model_dir(model_dir.as_deref())?;
            let robot = Robot::load(&dir, spec.scene.clone())?;
            let threads = threads.unwrap_or_else(ecnp_core::machine::cores);
            let (measured, trials) = ecnp_robot::tolerance::measured_exp5(&out);
            let t0 = std::time::Instant::now();
            let result = ecnp_robot::tolerance::run(
                &robot,
                (&spec, preset),
                (max_mm / 1000.0, step_mm / 1000.0),
                draws,
                threads,
                (measured.as_ref(), &trials),
            )?;
            let path = ecnp_robot::tolerance::write_result(&out, &result)?;
            for t in ecnp_report::tolerance::tables(&result) {
                println!("{}", t.to_text());
            }
            println!(
                "{} trials in {:.0} s; written to {}",
                result.points.len(),
                t0.elapsed().as_secs_f64(),
                path.display()
            );
            Ok(())
        }
        Command::VerifyModel { model_dir } => {
            let dir = scene::resolve_model_dir(model_dir.as_deref())?;
            let n = ecnp_robot::model_files::verify(&dir)?;
            println!("{}: all {n} files match menagerie.sha256", dir.display());
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    ecnp_core::pipe::quiet_on_closed_pipe();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            for line in ecnp_core::error::report_lines(e.as_ref()) {
                eprintln!("{line}");
            }
            ExitCode::FAILURE
        }
    }
}
