//! A reproduction run, from request to tables: [`reproduce`].

use crate::error::HarnessError;
pub use crate::request::Request;
use crate::robot::{self, RobotRun};
use crate::setup::{Plan, VisionSetup};
use ecnp_core::Progress;
use ecnp_core::registry::{self, Engine, Experiment};
use ecnp_report::AnyResult;
use ecnp_vision::{grid, run};
use std::path::{Path, PathBuf};

/// What a run produced.
#[derive(Debug)]
pub struct Outcome {
    /// Every result, in the order run (vision, theory, robot).
    pub results: Vec<AnyResult>,
    /// The report page, when the run built it (`all`).
    pub report: Option<PathBuf>,
}

/// Run `req`: every vision experiment (training what is missing), the modular ones (Experiment 6),
/// the theory, every robot experiment; then print the tables and, for `all`, build the report. Every experiment file and
/// preset is checked before anything runs. Progress, the tables and the paths written go to
/// `progress`.
pub fn reproduce(req: &Request, progress: &mut dyn Progress) -> Result<Outcome, HarnessError> {
    let plan = Plan::new(&req.selection)?;
    let mut model_dir = req.model_dir.clone();
    // What killed runs left where the vision engine does not look (it cleans models/, evals/ and
    // results/ itself).
    for dir in [req.run_dir().robot(), req.run_dir().report()] {
        ecnp_core::io::remove_stale_temporaries(&dir);
    }
    if !plan.robot.is_empty() {
        // Fail early on a missing libmujoco or robot model, before hours of training.
        robot::check_libmujoco()?;
        let dir = crate::menagerie::ensure(req.model_dir.as_deref(), progress)?;
        robot::delegate(&[
            "verify-model".to_string(),
            "--model-dir".into(),
            dir.display().to_string(),
        ])?;
        model_dir = Some(dir);
    }
    let mut results = vec![];
    if !plan.vision.is_empty() || plan.theory.is_some() {
        results = run_vision(req, &plan, progress)?;
    }
    for e in &plan.robot {
        results.extend(run_robot(req, e, model_dir.as_deref())?);
    }
    progress.line("");
    for t in ecnp_report::catalogue::selected_tables(
        &ecnp_report::Runs::from_results(&req.out, results.clone()),
        None,
    ) {
        progress.line(&t.to_text());
    }
    progress.line(&format!(
        "results written to {}",
        req.run_dir().results().display()
    ));
    let report = if req.selection == ecnp_core::registry::Selection::All {
        let page =
            ecnp_report::html::build(&ecnp_report::Runs::one(&req.out)?, &req.run_dir().report())?;
        progress.line(&format!("report written to {}", page.display()));
        Some(page)
    } else {
        None
    };
    Ok(Outcome { results, report })
}

/// A duration for people: seconds, minutes or hours.
fn human(seconds: f64) -> String {
    match seconds {
        s if s < 90.0 => format!("{s:.0} s"),
        s if s < 5400.0 => format!("{:.0} min", s / 60.0),
        s => format!("{:.1} h", s / 3600.0),
    }
}

fn run_vision(
    req: &Request,
    plan: &Plan,
    progress: &mut dyn Progress,
) -> Result<Vec<AnyResult>, HarnessError> {
    let setup = VisionSetup::load(req, plan, progress)?;
    // Every result slot is free or holds this very spec's result before anything trains: a folder
    // holding another spec's result is refused now, not after hours of training.
    for e in &setup.experiments {
        req.run_dir()
            .result_slot(e.name(), &e.head().result_key)
            .map_err(ecnp_vision::VisionError::from)?;
    }
    progress.line(&format!(
        "ecnp reproduce {} · preset {} · data {} · {:?} · {} threads per model · {} job{} · out {}",
        req.selection,
        req.preset,
        setup.source.display(),
        setup.device,
        setup.threads,
        req.jobs,
        if req.jobs == 1 { "" } else { "s" },
        req.out.display()
    ));
    let todo = {
        let ctx = setup.context(req, progress);
        run::plan(&ctx, setup.experiments.iter().flat_map(|e| e.models()))?
    };
    progress.line(&plan_line(req, &setup, &todo));
    if let Some(note) = setup.prepared.note() {
        progress.line(&note);
    }
    if req.jobs > 1 && !setup.experiments.is_empty() {
        // A worker that failed (killed, out of memory) leaves its model to this run's pass below,
        // which resumes it from its snapshot; an error of the work itself recurs there, in full.
        if let Err(e) = crate::workers::run_workers(req, progress) {
            progress.line(&format!("{e}"));
            progress.line("this run makes what the workers left");
        }
    }
    let mut ctx = setup.context(req, progress);
    let mut results = vec![];
    for e in &setup.experiments {
        if !e.head().changes.is_empty() {
            ctx.progress.line(&format!(
                "{}: preset {} changes: {}",
                e.name(),
                e.head().preset,
                e.head().changes.join("; ")
            ));
        }
        results.push(AnyResult::Vision(e.run(&mut ctx)?));
    }
    if plan.theory.is_some() {
        results.push(AnyResult::Theory(grid::run_theory(
            &mut ctx,
            &setup.theory_sources,
        )?));
    }
    Ok(results)
}

/// The plan's line: how many models, how many to train, and how long that takes here.
fn plan_line(req: &Request, setup: &VisionSetup, todo: &run::Plan) -> String {
    // The calibration times one model on the threads asked for; side-by-side jobs on the CPU
    // divide the models among them and share the cores only where they ask for more threads than
    // there are. How jobs share one GPU was never measured here: no estimate for them.
    let parallel = match req.jobs {
        1 => String::new(),
        jobs if setup.device.is_cuda() => format!("; {jobs} jobs side by side share the GPU"),
        jobs => {
            let cores = ecnp_core::machine::cores();
            let threads = setup.threads.max(1) as usize;
            format!(
                ", ≈ {} with {jobs} jobs of {threads} thread{} side by side on {cores} cores",
                human(todo.wall_seconds(jobs, threads, cores)),
                if threads == 1 { "" } else { "s" }
            )
        }
    };
    let resumed = match todo.resumed() {
        (0, _) => String::new(),
        (1, epochs) => format!(", 1 of them resuming from a snapshot of {epochs} epochs"),
        (n, epochs) => format!(", {n} of them resuming from snapshots of {epochs} epochs in all"),
    };
    format!(
        "plan: {} models, {} already trained, {} to train{resumed} (≈ {} of training one at a time{parallel}, from a calibration of each architecture's training step here), then the evaluations",
        todo.models,
        todo.reused,
        todo.models - todo.reused,
        human(todo.train_seconds())
    )
}

/// Run one robot experiment through the robot binary (once per `max_attempts` of a sensitivity
/// experiment) and read its results back.
fn run_robot(
    req: &Request,
    e: &Experiment,
    model_dir: Option<&Path>,
) -> Result<Vec<AnyResult>, HarnessError> {
    let Engine::Robot { max_attempts } = e.engine else {
        unreachable!("the plan holds robot experiments only")
    };
    // A run's results are named after its file's experiment (`exp5`), a sensitivity run's after
    // that and its attempts.
    let base = e.file.and_then(|f| f.strip_suffix(".toml")).unwrap_or(e.id);
    let runs: Vec<Option<usize>> = if max_attempts.is_empty() {
        vec![None]
    } else {
        max_attempts.iter().map(|n| Some(*n)).collect()
    };
    let mut results = vec![];
    for attempts in runs {
        let run = RobotRun {
            preset: req.preset,
            out: &req.out,
            model_dir,
            experiments_dir: req.experiments_dir.as_deref(),
            threads: req.compute.threads,
            max_attempts: attempts,
            experiment: base,
        };
        robot::delegate(&run.args())?;
        let name = attempts.map_or_else(
            || base.to_string(),
            |n| registry::attempts_run_name(base, n),
        );
        results.push(read_result(&req.run_dir().result_json(&name))?);
    }
    Ok(results)
}

/// The result the robot binary wrote at `path`, refused unless it is the experiment its name says.
fn read_result(path: &Path) -> Result<AnyResult, HarnessError> {
    let r = ecnp_report::read_result(path)?;
    if path
        .file_stem()
        .is_none_or(|s| s.to_string_lossy() != r.id())
    {
        return Err(ecnp_report::ReportError::Misnamed {
            path: path.to_path_buf(),
            id: r.id().to_string(),
        }
        .into());
    }
    Ok(r)
}
