//! The plan of a run before it starts: how many models there are, how many are already trained
//! or resuming from a snapshot, and the wall time the rest will take with these jobs and threads.

use std::collections::BTreeMap;
use std::time::Instant;

use tch::{Device, Tensor};

use super::Context;
use crate::checkpoint;
use crate::error::VisionError;
use crate::experiment::ModelJob;
use crate::train;

/// What a run will do, for the plan printed before it starts.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Distinct models in the run's grids.
    pub models: usize,
    /// Of those, already trained under the output folder.
    pub reused: usize,
    /// The models to train, in the order the run meets them.
    pub to_train: Vec<ToTrain>,
}

impl Plan {
    /// Estimated training time of the models left to train, one at a time, seconds (from
    /// [`step_seconds`] measured here), less the epochs their snapshots already hold.
    pub fn train_seconds(&self) -> f64 {
        // A fold from +0, not `sum`: the sum of no f64 is −0, which a plan prints as "≈ -0 s".
        self.to_train
            .iter()
            .fold(0.0, |total, t| total + t.remaining_seconds)
    }

    /// Estimated wall time of the training with `jobs` workers of `threads` threads each on
    /// `cores` cores: the models dealt in the run's order to whichever worker is free first, as
    /// the workers take them, each model's time stretched by how far the workers oversubscribe
    /// the cores (jobs × threads / cores, at least 1). Jobs that fit the cores do not slow each
    /// other on the CPU (measured: `docs/timings.md`, "The run's plan").
    pub fn wall_seconds(&self, jobs: usize, threads: usize, cores: usize) -> f64 {
        let jobs = jobs.max(1);
        let stretch = ((jobs * threads.max(1)) as f64 / cores.max(1) as f64).max(1.0);
        let mut free_at = vec![0.0f64; jobs];
        for t in &self.to_train {
            let first = free_at
                .iter_mut()
                .min_by(|a, b| a.total_cmp(b))
                .expect("at least one job");
            *first += t.remaining_seconds * stretch;
        }
        free_at.into_iter().fold(0.0, f64::max)
    }

    /// The models to train that resume from a snapshot, and the epochs those snapshots hold.
    pub fn resumed(&self) -> (usize, usize) {
        let from: Vec<usize> = self
            .to_train
            .iter()
            .map(|t| t.epochs_done)
            .filter(|e| *e > 0)
            .collect();
        (from.len(), from.iter().sum())
    }
}

/// One model a run has to train.
#[derive(Clone, Debug, PartialEq)]
pub struct ToTrain {
    /// The model's key.
    pub key: String,
    /// Estimated seconds to train it from the start (what a scheduler's time limit must allow,
    /// should its snapshot turn out unusable).
    pub seconds: f64,
    /// Epochs its latest snapshot holds (0: it starts from scratch).
    pub epochs_done: usize,
    /// Estimated seconds of the epochs still to train.
    pub remaining_seconds: f64,
}

/// Seconds per training step of `config`'s model on `device`: the median of five timed steps,
/// after three warm-up steps, on random data of its batch size. A short calibration, not a
/// benchmark. Three warm-up steps, since the first steps of a process are slow while libtorch's
/// allocator maps its memory (measured: `docs/timings.md`, "The run's plan").
pub fn step_seconds(
    config: &crate::train::TrainConfig,
    device: Device,
) -> Result<f64, VisionError> {
    const WARM_UP: usize = 3;
    const TIMED: usize = 5;
    use tch::nn::OptimizerConfig;
    let b = config.batch_size as i64;
    // Drawn under the global generator's lock, so that a model initialised beside it in this
    // process (another thread) keeps the weights its seed gives.
    let rng = crate::model::init::lock_global_generator();
    let vs = tch::nn::VarStore::new(device);
    let net = config.arch.init(&vs.root(), config.init);
    let x = Tensor::randn([b, 3, 32, 32], (tch::Kind::Float, device));
    let y = Tensor::randint(10, [b], (tch::Kind::Int64, device));
    drop(rng);
    let mut opt = tch::nn::Adam::default().build(&vs, config.lr)?;
    let mut times = vec![];
    for i in 0..WARM_UP + TIMED {
        let t0 = Instant::now();
        let (loss, _) = train::loss(net.as_ref(), &config.condition, &x, &y)?;
        opt.zero_grad();
        loss.backward();
        opt.step();
        if i >= WARM_UP {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[TIMED / 2])
}

/// The plan of training `jobs` (every model of a run's experiments, in the order the run meets
/// them; repeats counted once) under `ctx.out`: how many models there are, how many are already
/// trained, which resume from a snapshot, and how long the rest should take, from one calibration per architecture and batch
/// size. Experiment 6's downstream modules, which train on cached features in seconds, are left to
/// the caller to leave out.
pub fn plan<'a>(
    ctx: &Context<'_>,
    jobs: impl IntoIterator<Item = &'a ModelJob>,
) -> Result<Plan, VisionError> {
    let mut seen = std::collections::BTreeSet::new();
    let (mut models, mut reused, mut to_train) = (0, 0, vec![]);
    let mut calibrated: BTreeMap<String, f64> = BTreeMap::new();
    for job in jobs {
        let key = job.config.key();
        if !seen.insert(key.clone()) {
            continue;
        }
        models += 1;
        if checkpoint::exists(&ctx.out, &key) {
            reused += 1;
            continue;
        }
        let what = format!("{}/{}", job.config.arch.describe(), job.config.batch_size);
        let per_step = match calibrated.get(&what) {
            Some(s) => *s,
            None => {
                let s = step_seconds(&job.config, ctx.device)?;
                calibrated.insert(what, s);
                s
            }
        };
        let images = job
            .config
            .train_per_class
            .map_or(ctx.data.train.len(), |n| n * 10);
        let per_epoch = per_step * images.div_ceil(job.config.batch_size) as f64;
        let epochs_done = checkpoint::snapshot_epochs(&ctx.out, &key).min(job.config.epochs);
        let remaining_seconds = per_epoch * (job.config.epochs - epochs_done) as f64;
        to_train.push(ToTrain {
            key,
            seconds: per_epoch * job.config.epochs as f64,
            epochs_done,
            remaining_seconds,
        });
    }
    Ok(Plan {
        models,
        reused,
        to_train,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_counts_the_models_resuming_and_the_epochs_their_snapshots_hold() {
        let t = |epochs_done| ToTrain {
            key: "k".into(),
            seconds: 30.0,
            epochs_done,
            remaining_seconds: (30 - epochs_done) as f64,
        };
        let plan = Plan {
            models: 5,
            reused: 1,
            to_train: vec![t(13), t(0), t(13), t(0)],
        };
        assert_eq!(plan.resumed(), (2, 26));
        // The one-at-a-time estimate is what the snapshots leave: 17 + 30 + 17 + 30.
        assert_eq!(plan.train_seconds(), 94.0);
        assert_eq!(
            Plan {
                to_train: vec![t(0)],
                ..plan.clone()
            }
            .resumed(),
            (0, 0)
        );
        // Nothing to train is +0 seconds, not −0.
        let none = Plan {
            to_train: vec![],
            ..plan
        }
        .train_seconds();
        assert!(none == 0.0 && none.is_sign_positive(), "{none}");
    }

    #[test]
    fn the_wall_time_deals_the_models_to_the_jobs_and_stretches_an_oversubscribed_machine() {
        let t = |remaining_seconds| ToTrain {
            key: "k".into(),
            seconds: 30.0,
            epochs_done: 0,
            remaining_seconds,
        };
        let plan = Plan {
            models: 4,
            reused: 0,
            to_train: vec![t(30.0), t(10.0), t(10.0), t(30.0)],
        };
        // One job: the sum, whatever the cores.
        assert_eq!(plan.wall_seconds(1, 1, 2), 80.0);
        assert_eq!(plan.train_seconds(), 80.0);
        // Two 1-thread jobs on 2 cores: 30 | 10 + 10 | then the last 30 goes to the second job, free at 20.
        assert_eq!(plan.wall_seconds(2, 1, 2), 50.0);
        // Two 2-thread jobs on 2 cores share them: every model takes twice as long.
        assert_eq!(plan.wall_seconds(2, 2, 2), 100.0);
        // More jobs than models: the longest model.
        assert_eq!(plan.wall_seconds(8, 1, 8), 30.0);
        assert_eq!(
            Plan {
                to_train: vec![],
                ..plan
            }
            .wall_seconds(2, 1, 2),
            0.0
        );
    }
}
