//! Parallel workers on one machine (`reproduce --jobs N`).
//!
//! Every sweep is a set of independent models keyed by their config hash. With `jobs > 1`, the run
//! starts N worker processes (`ecnp worker <request.json> <index>`), each of which walks the
//! plan's models and claims the next one that is neither whole nor held: its lock taken without
//! waiting ([`ecnp_core::io::WorkLock::try_acquire`]), it is trained (or resumed from its epoch
//! snapshot) and evaluated, one model at a time, with the request's threads. A lock dies with its
//! process, so a killed worker's model goes to whichever worker reaches it next, from its last
//! snapshot. Experiment 6 is split by seed instead (a seed's U, U′ and Ds depend on each other).
//! Once every worker has finished, the run itself goes through the experiments as with one job:
//! everything is there, so it only assembles the results (and runs the theory and the robot, which
//! are not split). The workers die with the run (`PR_SET_PDEATHSIG`).

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};

use ecnp_core::Progress;
use ecnp_vision::compute::{Compute, DeviceChoice};

use crate::error::{HarnessError, WorkerFailed};
use crate::request::Request;

/// The subcommand of the worker program that runs [`work`].
pub const SUBCOMMAND: &str = "worker";

/// The default number of jobs for `compute` on this machine: on the CPU, the cores divided by the
/// threads per model (at least 1); with CUDA, 1 (several jobs share one GPU only when asked).
/// With `--threads` left at all cores this is 1, as before `--jobs` existed. Why jobs of one
/// thread rather than one job of all of them: the measurements in `docs/timings.md`.
pub fn default_jobs(compute: &Compute) -> usize {
    let cores = ecnp_core::machine::cores();
    match compute.device {
        DeviceChoice::Cuda => 1,
        _ => match compute.threads {
            Some(t) if t >= 1 => (cores / t as usize).max(1),
            _ => 1,
        },
    }
}

/// `compute` with its threads per model filled in for `jobs` workers side by side: on the CPU,
/// with `--threads` not given and several jobs, the cores divided by the jobs (at least 1), so
/// that `--jobs 2` on 2 cores runs two 1-thread models instead of two 2-thread models fighting
/// over the cores (and its models match a `--threads 1` run's). Given threads, one job, or CUDA:
/// unchanged.
pub fn threads_per_job(compute: Compute, jobs: usize) -> Compute {
    threads_for(compute, jobs, ecnp_core::machine::cores())
}

fn threads_for(compute: Compute, jobs: usize, cores: usize) -> Compute {
    match (compute.device, compute.threads) {
        (DeviceChoice::Cuda, _) | (_, Some(_)) => compute,
        _ if jobs <= 1 => compute,
        _ => Compute {
            threads: Some(i32::try_from((cores / jobs).max(1)).unwrap_or(i32::MAX)),
            ..compute
        },
    }
}

/// Start `req.jobs` workers on `req`, stream their lines to `progress` (prefixed `w<i>`), and wait
/// for all of them. An error names every worker that failed; what the others finished is kept.
pub fn run_workers(req: &Request, progress: &mut dyn Progress) -> Result<(), HarnessError> {
    let exe = req.worker_exe.as_deref().ok_or(HarnessError::NoWorkerExe)?;
    let dir = req.run_dir().locks();
    std::fs::create_dir_all(&dir).map_err(HarnessError::io(&dir))?;
    let path = dir.join(format!("request-{}.json", std::process::id()));
    let worker_req = Request {
        jobs: 1,
        worker_exe: None,
        ..req.clone()
    };
    let json = serde_json::to_vec_pretty(&worker_req).expect("a request serialises");
    ecnp_core::io::write_atomic(&path, &json).map_err(HarnessError::io(&path))?;
    let result = spawn_and_wait(exe, &path, req.jobs, progress);
    let _ = std::fs::remove_file(&path);
    result
}

fn spawn_and_wait(
    exe: &Path,
    request: &Path,
    jobs: usize,
    progress: &mut dyn Progress,
) -> Result<(), HarnessError> {
    let (tx, rx) = std::sync::mpsc::channel::<(usize, String)>();
    let mut children = vec![];
    let mut readers = vec![];
    for i in 0..jobs {
        let mut cmd = Command::new(exe);
        cmd.arg(SUBCOMMAND)
            .arg(request)
            .arg(i.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        crate::robot::die_with_parent(&mut cmd);
        let mut child = cmd.spawn().map_err(|source| HarnessError::WorkerStart {
            exe: exe.to_path_buf(),
            index: i,
            source,
        })?;
        for stream in [
            child
                .stdout
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child.stderr.take().map(|s| Box::new(s) as _),
        ]
        .into_iter()
        .flatten()
        {
            let tx = tx.clone();
            readers.push(std::thread::spawn(move || {
                for line in std::io::BufReader::new(stream)
                    .lines()
                    .map_while(Result::ok)
                {
                    let _ = tx.send((i, line));
                }
            }));
        }
        children.push(child);
    }
    drop(tx);
    let mut last_error = vec![String::new(); jobs];
    for (i, line) in rx {
        if !line.trim().is_empty() {
            last_error[i] = line.clone();
        }
        progress.line(&format!("w{i} {line}"));
    }
    for r in readers {
        let _ = r.join();
    }
    let mut failed = vec![];
    for (i, mut c) in children.into_iter().enumerate() {
        let status = c
            .wait()
            .map_err(|source| HarnessError::WorkerWait { index: i, source })?;
        if !status.success() {
            failed.push(WorkerFailed {
                index: i,
                status: status.to_string(),
                last_line: std::mem::take(&mut last_error[i]),
            });
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(HarnessError::WorkersFailed { failed })
    }
}

/// A worker: read the request at `path` and make every model of its grid experiments and every
/// seed of its modular ones that no other process holds
/// ([`ecnp_vision::engine::VisionExperiment::work`]).
///
/// With `only`, it makes that one model (by key) for every experiment that contains it.
pub fn work(
    path: &Path,
    index: usize,
    only: Option<&str>,
    progress: &mut dyn Progress,
) -> Result<(), HarnessError> {
    let req = read_request(path)?;
    let setup =
        crate::setup::VisionSetup::load(&req, &crate::setup::Plan::new(&req.selection)?, progress)?;
    if let Some(note) = setup.prepared.note() {
        progress.line(&note);
    }
    let mut ctx = setup.context(&req, progress);
    let mut total = ecnp_vision::run::WorkDone::default();
    let mut add = |d: ecnp_vision::run::WorkDone| {
        total.made += d.made;
        total.whole += d.whole;
        total.busy += d.busy;
    };
    // A modular experiment is split by seed (U, U′ and the Ds of one seed depend on each other);
    // a Slurm array task's one model (`only`) is a grid model, so its tasks leave these to the
    // finishing job.
    for e in &setup.experiments {
        add(e.work(&mut ctx, only)?);
    }
    ctx.progress.line(&format!(
        "worker {index} done: made {}, found {} whole, left {} to other workers",
        total.made, total.whole, total.busy
    ));
    Ok(())
}

/// Read a request written by [`run_workers`] or `slurm submit`.
pub fn read_request(path: &Path) -> Result<Request, HarnessError> {
    let bytes = std::fs::read(path).map_err(HarnessError::io(path))?;
    serde_json::from_slice(&bytes).map_err(|source| HarnessError::NotARequest {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_share_the_cores_unless_threads_are_given() {
        let cpu = |threads| Compute {
            device: DeviceChoice::Cpu,
            threads,
        };
        // 2 cores, 2 jobs: one thread each (the header once read "2 threads per model · 2 jobs").
        assert_eq!(threads_for(cpu(None), 2, 2).threads, Some(1));
        assert_eq!(threads_for(cpu(None), 3, 16).threads, Some(5));
        // More jobs than cores: still one thread each.
        assert_eq!(threads_for(cpu(None), 4, 2).threads, Some(1));
        // One job keeps every core (None: libtorch's setup takes them all); given threads win.
        assert_eq!(threads_for(cpu(None), 1, 2).threads, None);
        assert_eq!(threads_for(cpu(Some(2)), 2, 2).threads, Some(2));
        let cuda = Compute {
            device: DeviceChoice::Cuda,
            threads: None,
        };
        assert_eq!(threads_for(cuda, 2, 2), cuda);
    }
}
