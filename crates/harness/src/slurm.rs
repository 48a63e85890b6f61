//! Slurm job arrays: one array task per model to train, then one job that assembles the results.
//!
//! `submit` resolves the request here (every file checked, the data found, the keys computed),
//! calibrates the training step as `reproduce`'s plan does, and writes a submission folder
//! `<out>/slurm/<id>/`:
//! * `request.json`: the request with absolute paths, read by every job;
//! * `models.txt`: the keys of the models to train, one per line: task i trains line i;
//! * `train.sbatch`: the array (`--cpus-per-task` = threads per model, `--mem`, `--time` from the
//!   calibration, `--gres=gpu:1` with CUDA); each task writes its exit code to `status/<i>`;
//! * `finish.sbatch`: `reproduce` of the same request (everything is there, so it evaluates what is
//!   missing and writes the results, and the report for `all`), submitted with
//!   `--dependency=afterok:<array>`.
//!
//! The tasks share `<out>` through the per-model locks, so a task that Slurm requeues, or that
//! runs while another run works on the same folder, resumes or reuses instead of duplicating. A
//! failed task's model is made again by rerunning `submit` (it lists only what is missing).

use std::path::{Path, PathBuf};
use std::process::Command;

use ecnp_core::Progress;
use ecnp_vision::compute::DeviceChoice;

use crate::error::{HarnessError, SlurmError};
use crate::request::Request;
use crate::setup::VisionSetup;

/// Settings of a submission beyond the request.
#[derive(Clone, Debug)]
pub struct SubmitOptions {
    /// Memory per task (`--mem`), e.g. `8G`.
    pub mem: String,
    /// Time limit per task in minutes (None: twice the calibrated estimate of the slowest model,
    /// plus 10 minutes).
    pub task_minutes: Option<u64>,
    /// Time limit of the finishing job in minutes.
    pub finish_minutes: u64,
    /// Further `#SBATCH` options, written as given (`--partition=gpu`, `--account=x`).
    pub extra: Vec<String>,
    /// Write the folder and print the commands, submit nothing.
    pub dry_run: bool,
    /// The `ecnp` binary the jobs run.
    pub exe: PathBuf,
    /// The `sbatch` to call.
    pub sbatch: PathBuf,
}

/// What `submit` wrote and submitted.
#[derive(Clone, Debug)]
pub struct Submission {
    /// The submission folder.
    pub dir: PathBuf,
    /// Array tasks (models to train).
    pub tasks: usize,
    /// The array's job id (None: dry run, or nothing to train).
    pub train_job: Option<String>,
    /// The finishing job's id (None: dry run).
    pub finish_job: Option<String>,
}

fn absolute(p: &Path) -> Result<PathBuf, HarnessError> {
    std::path::absolute(p).map_err(HarnessError::io(p))
}

/// A shell word: single-quoted, so that no path or option is split or expanded.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Write and (unless a dry run) submit the job array and the finishing job for `req`.
pub fn submit(
    req: &Request,
    opts: &SubmitOptions,
    progress: &mut dyn Progress,
) -> Result<Submission, HarnessError> {
    let req = pinned(req)?;
    let setup = VisionSetup::load(&req, &crate::setup::Plan::new(&req.selection)?, progress)?;
    let plan = {
        let ctx = setup.context(&req, progress);
        ecnp_vision::run::plan(
            &ctx,
            setup
                .experiments
                .iter()
                .filter_map(|e| e.grid())
                .flat_map(|r| &r.models),
        )?
    };
    let id = format!(
        "{}-{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        std::process::id()
    );
    let dir = ecnp_core::RunDir::new(&req.out).slurm().join(&id);
    std::fs::create_dir_all(dir.join("logs")).map_err(HarnessError::io(&dir))?;
    std::fs::create_dir_all(dir.join("status")).map_err(HarnessError::io(&dir))?;
    let keys: Vec<&str> = plan.to_train.iter().map(|t| t.key.as_str()).collect();
    // A task's limit allows for training its model from the start, snapshot or not.
    let slowest = plan.to_train.iter().map(|t| t.seconds).fold(0.0, f64::max);
    let task_minutes = opts
        .task_minutes
        .unwrap_or(((2.0 * slowest) / 60.0).ceil() as u64 + 10);
    let scripts = Scripts {
        req: &req,
        opts,
        dir: &dir,
        threads: setup.threads,
    };
    scripts.write(&keys, task_minutes)?;
    progress.line(&format!(
        "slurm: {} models to train as array tasks ({} threads, {} memory, {task_minutes} min each, from a calibrated {:.0} s for the slowest), then one finishing job; folder {}",
        keys.len(),
        setup.threads,
        opts.mem,
        slowest,
        dir.display()
    ));
    let mut sub = Submission {
        dir: dir.clone(),
        tasks: keys.len(),
        train_job: None,
        finish_job: None,
    };
    let train_script = dir.join("train.sbatch").display().to_string();
    let finish_script = dir.join("finish.sbatch").display().to_string();
    if opts.dry_run {
        if !keys.is_empty() {
            progress.line(&format!("dry run: sbatch --parsable {train_script}"));
            progress.line(&format!(
                "dry run: sbatch --parsable --dependency=afterok:<that id> {finish_script}"
            ));
        } else {
            progress.line(&format!("dry run: sbatch --parsable {finish_script}"));
        }
        return Ok(sub);
    }
    let mut finish_args = vec![];
    if !keys.is_empty() {
        let id = sbatch(opts, &[train_script])?;
        finish_args.push(format!("--dependency=afterok:{id}"));
        sub.train_job = Some(id);
    }
    finish_args.push(finish_script);
    sub.finish_job = Some(sbatch(opts, &finish_args)?);
    scripts.file(
        "submitted.txt",
        &format!(
            "train {}\nfinish {}\n",
            sub.train_job.as_deref().unwrap_or("-"),
            sub.finish_job.as_deref().unwrap_or("-")
        ),
    )?;
    progress.line(&format!(
        "submitted: array {} ({} tasks), finishing job {}",
        sub.train_job.as_deref().unwrap_or("(none)"),
        keys.len(),
        sub.finish_job.as_deref().unwrap_or("-")
    ));
    Ok(sub)
}

/// `req` with every path made absolute and the experiments folder fixed now (tasks run in other
/// folders, on other nodes), as one job in this process.
fn pinned(req: &Request) -> Result<Request, HarnessError> {
    Ok(Request {
        out: absolute(&req.out)?,
        data_dir: req.data_dir.as_deref().map(absolute).transpose()?,
        experiments_dir: Some(match &req.experiments_dir {
            Some(d) => absolute(d)?,
            // The run's own default (./experiments, else the built-in copies), fixed now.
            None => absolute(Path::new("experiments"))?,
        })
        .filter(|d| d.is_dir()),
        model_dir: req.model_dir.as_deref().map(absolute).transpose()?,
        jobs: 1,
        worker_exe: None,
        ..req.clone()
    })
}

/// `sbatch --parsable <args>`: the job id it prints.
fn sbatch(opts: &SubmitOptions, args: &[String]) -> Result<String, HarnessError> {
    let o = Command::new(&opts.sbatch)
        .arg("--parsable")
        .args(args)
        .output()
        .map_err(|source| SlurmError::NoSbatch {
            sbatch: opts.sbatch.clone(),
            source,
        })?;
    if !o.status.success() {
        return Err(SlurmError::Refused {
            args: args.join(" "),
            stderr: String::from_utf8_lossy(&o.stderr).trim().to_string(),
        }
        .into());
    }
    // `--parsable` prints `<id>` or `<id>;<cluster>`.
    Ok(String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or_default()
        .to_string())
}

/// The files of one submission's folder: its request, its models and its two job scripts.
struct Scripts<'a> {
    req: &'a Request,
    opts: &'a SubmitOptions,
    dir: &'a Path,
    threads: i32,
}

impl Scripts<'_> {
    /// Write `name` in the folder, atomically.
    fn file(&self, name: &str, text: &str) -> Result<(), HarnessError> {
        let path = self.dir.join(name);
        ecnp_core::io::write_atomic(&path, text.as_bytes()).map_err(HarnessError::io(&path))
    }

    /// The `#SBATCH` header of job `name`.
    fn header(&self, name: &str, minutes: u64, log: &str) -> String {
        let mut h = vec![
            "#!/bin/bash".to_string(),
            format!("#SBATCH --job-name=ecnp-{name}"),
            format!("#SBATCH --cpus-per-task={}", self.threads),
            format!("#SBATCH --mem={}", self.opts.mem),
            format!("#SBATCH --time={minutes}"),
            format!(
                "#SBATCH --output={}",
                self.dir.join("logs").join(log).display()
            ),
            format!("#SBATCH --chdir={}", self.req.out.display()),
        ];
        if self.req.compute.device == DeviceChoice::Cuda {
            h.push("#SBATCH --gres=gpu:1".into());
        }
        h.extend(self.opts.extra.iter().map(|o| format!("#SBATCH {o}")));
        h.join("\n")
    }

    /// `request.json`, `models.txt` (the models `keys` to train, one per array task), the array's
    /// `train.sbatch` (when there is a model to train) and `finish.sbatch`.
    fn write(&self, keys: &[&str], task_minutes: u64) -> Result<(), HarnessError> {
        self.file(
            "request.json",
            &serde_json::to_string_pretty(self.req).expect("a request serialises"),
        )?;
        self.file(
            "models.txt",
            &keys.iter().map(|k| format!("{k}\n")).collect::<String>(),
        )?;
        let exe = quote(&self.opts.exe.display().to_string());
        let request = quote(&self.dir.join("request.json").display().to_string());
        if !keys.is_empty() {
            let status = quote(&self.dir.join("status").display().to_string());
            let models = quote(&self.dir.join("models.txt").display().to_string());
            self.file(
                "train.sbatch",
                &format!(
                    "{}\n#SBATCH --array=0-{}\n#SBATCH --requeue\n\n# Task i trains and evaluates line i of models.txt; its exit code goes to status/<i>.\n\
                     {exe} slurm task {request} \"$SLURM_ARRAY_TASK_ID\" --models {models}\nrc=$?\necho $rc > {status}/\"$SLURM_ARRAY_TASK_ID\"\nexit $rc\n",
                    self.header("train", task_minutes, "train-%a.out"),
                    keys.len() - 1
                ),
            )?;
        }
        let status = quote(&self.dir.join("status").join("finish").display().to_string());
        self.file(
            "finish.sbatch",
            &format!(
                "{}\n\n# Once every model is trained: evaluate what is missing and write the results (and the report for `all`).\n\
                 {exe} slurm finish {request}\nrc=$?\necho $rc > {status}\nexit $rc\n",
                self.header("finish", self.opts.finish_minutes, "finish.out")
            ),
        )
    }
}

/// An array task: make model `index` of `models` (a `models.txt`) for the request at `request`.
pub fn task(
    request: &Path,
    index: usize,
    models: &Path,
    progress: &mut dyn Progress,
) -> Result<(), HarnessError> {
    let text = std::fs::read_to_string(models).map_err(HarnessError::io(models))?;
    let key = text.lines().nth(index).ok_or_else(|| SlurmError::NoTask {
        models: models.to_path_buf(),
        index,
    })?;
    crate::workers::work(request, index, Some(key.trim()), progress)
}

/// The finishing job: `reproduce` of the request at `request`.
pub fn finish(request: &Path, progress: &mut dyn Progress) -> Result<(), HarnessError> {
    let req = crate::workers::read_request(request)?;
    crate::run::reproduce(&req, progress).map(|_| ())
}

/// Where one task of a submission stands.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskState {
    /// The model is trained.
    Done,
    /// A process holds the model's lock.
    Running,
    /// The task ended with this exit code and the model is not there.
    Failed(i32),
    /// Not started yet.
    Pending,
}

/// Where one submission stands.
#[derive(Clone, Debug)]
pub struct SubmissionStatus {
    /// Its folder.
    pub dir: PathBuf,
    /// Each task's model key and state, in task order.
    pub tasks: Vec<(String, TaskState)>,
    /// The finishing job's exit code, once it ended.
    pub finish: Option<i32>,
}

/// The state of every submission under `out`, oldest first.
pub fn status(out: &Path) -> Result<Vec<SubmissionStatus>, HarnessError> {
    let root = ecnp_core::RunDir::new(out).slurm();
    let mut subs: Vec<PathBuf> = std::fs::read_dir(&root)
        .map_err(|source| SlurmError::NoSubmission {
            root: root.clone(),
            out: out.to_path_buf(),
            source,
        })?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("request.json").is_file())
        .collect();
    subs.sort();
    let run = ecnp_core::RunDir::new(out);
    let exit = |p: PathBuf| {
        std::fs::read_to_string(p)
            .ok()
            .and_then(|s| s.trim().parse::<i32>().ok())
    };
    let mut all = vec![];
    for dir in subs {
        let models = std::fs::read_to_string(dir.join("models.txt")).unwrap_or_default();
        let mut tasks = vec![];
        for (i, key) in models
            .lines()
            .map(str::trim)
            .filter(|k| !k.is_empty())
            .enumerate()
        {
            let state = if ecnp_vision::checkpoint::exists(&run, key) {
                TaskState::Done
            } else if run
                .try_lock_model(key)
                .map_err(HarnessError::io(run.locks()))?
                .is_none()
            {
                TaskState::Running
            } else {
                match exit(dir.join("status").join(i.to_string())) {
                    Some(code) => TaskState::Failed(code),
                    None => TaskState::Pending,
                }
            };
            tasks.push((key.to_string(), state));
        }
        let finish = exit(dir.join("status").join("finish"));
        all.push(SubmissionStatus { dir, tasks, finish });
    }
    Ok(all)
}
