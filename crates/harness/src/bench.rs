//! `ecnp bench --sweep`: what `--jobs` is for, measured: paper-preset models per hour in steady
//! state (Exp 1's model on all 50,000 images, its epochs after the first) run by `reproduce` with
//! one job of all the cores and with one job per core, each in a fresh folder.

use std::path::Path;
use std::time::Instant;

use ecnp_vision::model::MemoryFormat;

use crate::error::HarnessError;

/// The paper preset's epochs for Exp 1's model: a steady-state epoch's seconds × this is one
/// model's training time.
pub const PAPER_EPOCHS: f64 = 30.0;

/// Epochs each sweep model trains: the first carries the worker's start (data, allocator,
/// kernels), the rest are the steady state.
pub const SWEEP_EPOCHS: usize = 2;

/// One configuration of the sweep bench, measured.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRow {
    /// Worker processes.
    pub jobs: usize,
    /// Threads per worker.
    pub threads: usize,
    /// Models trained.
    pub models: usize,
    /// Wall-clock seconds of the whole `reproduce`, start-up and evaluation included.
    pub seconds: f64,
    /// Median seconds of a steady-state epoch (every epoch after each model's first).
    pub steady_epoch: f64,
}

impl SweepRow {
    /// Paper-preset models an hour in steady state: `jobs` models at once, each taking 30
    /// steady epochs.
    pub fn steady_models_per_hour(&self) -> f64 {
        self.jobs as f64 * 3600.0 / (PAPER_EPOCHS * self.steady_epoch)
    }

    /// Models an hour of this short sweep, start-up included.
    pub fn wall_models_per_hour(&self) -> f64 {
        self.models as f64 * 3600.0 / self.seconds
    }
}

/// Exp 1's experiment file as the sweep bench runs it: the baseline only, its smoke preset made
/// the paper's data for [`SWEEP_EPOCHS`] epochs, and `format` in its [model] table (a keyed
/// setting, so the two formats' models are other models).
pub fn sweep_experiment(exp1: &str, format: MemoryFormat) -> Result<String, HarnessError> {
    let model_table = match format {
        MemoryFormat::Contiguous => "[model]\n".to_string(),
        format => format!("[model]\nmemory_format = \"{format}\"\n"),
    };
    let edited = exp1
        .replace(
            "conditions = [\"baseline\", \"penalty\", \"conservation\"]",
            "conditions = [\"baseline\"]",
        )
        .replace(
            "[presets.smoke]\nepochs = 1\ntrain_per_class = 20\n",
            &format!("[presets.smoke]\nepochs = {SWEEP_EPOCHS}\n"),
        )
        .replacen("[model]\n", &model_table, 1);
    let intact = edited.contains("conditions = [\"baseline\"]")
        && edited.contains(&format!(
            "[presets.smoke]\nepochs = {SWEEP_EPOCHS}\ntest_per_class"
        ))
        && edited.contains(&model_table);
    if !intact {
        return Err(HarnessError::Bench {
            why: "exp1's conditions, smoke preset or [model] table changed: update the sweep bench"
                .into(),
        });
    }
    Ok(edited)
}

/// What the sweep measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    /// The machine's cores.
    pub cores: usize,
    /// The CPU model.
    pub cpu: String,
    /// The memory format the models computed in.
    pub format: MemoryFormat,
    /// One job of all the cores, then one job per core.
    pub rows: Vec<SweepRow>,
}

/// Exp 1's paper-preset model (baseline, two seeds, all 50,000 training images) run by `ecnp`
/// (the binary `exe`) with `--jobs 1 --threads <cores>` and with `--jobs <cores> --threads 1`,
/// each in a fresh folder for two epochs. The steady state, which a 30-epoch sweep spends almost
/// all its time in, is read from the models' own epoch records; the wall clock is kept beside it.
pub fn sweep(
    exe: &Path,
    format: MemoryFormat,
    data_dir: Option<&Path>,
) -> Result<Sweep, HarnessError> {
    let cores = ecnp_core::machine::cores();
    let tmp = std::env::temp_dir().join(format!("ecnp-bench-sweep-{}", std::process::id()));
    let experiments = tmp.join("experiments");
    std::fs::create_dir_all(&experiments).map_err(HarnessError::io(&experiments))?;
    let exp1 = ecnp_core::registry::find("exp1")?
        .builtin
        .ok_or_else(|| HarnessError::Bench {
            why: "no built-in exp1".into(),
        })?;
    let edited = sweep_experiment(exp1, format)?;
    let file = experiments.join("exp1.toml");
    std::fs::write(&file, edited).map_err(HarnessError::io(&file))?;
    let mut rows = vec![];
    for (jobs, threads) in [(1, cores), (cores, 1)] {
        let out = tmp.join(format!("jobs{jobs}"));
        let mut cmd = std::process::Command::new(exe);
        cmd.args([
            "reproduce",
            "exp1",
            "--preset",
            "smoke",
            "--device",
            "cpu",
            "--seeds",
        ])
        .arg(
            (1..=cores.max(2))
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(","),
        )
        .args([
            "--jobs",
            &jobs.to_string(),
            "--threads",
            &threads.to_string(),
            "--out",
        ])
        .arg(&out)
        .arg("--experiments-dir")
        .arg(&experiments);
        if let Some(d) = data_dir {
            cmd.arg("--data-dir").arg(d);
        }
        let t0 = Instant::now();
        let o = cmd.output().map_err(HarnessError::io(exe))?;
        let seconds = t0.elapsed().as_secs_f64();
        if !o.status.success() {
            return Err(HarnessError::Bench {
                why: format!(
                    "the sweep with --jobs {jobs} failed:\n{}",
                    String::from_utf8_lossy(&o.stderr)
                ),
            });
        }
        let run = ecnp_core::RunDir::new(&out);
        let (mut models, mut steady) = (0, vec![]);
        for entry in std::fs::read_dir(run.models()).map_err(HarnessError::io(run.models()))? {
            let name = entry
                .map_err(HarnessError::io(run.models()))?
                .file_name()
                .to_string_lossy()
                .into_owned();
            if name.starts_with('.') {
                continue;
            }
            let meta = ecnp_vision::checkpoint::load_meta(&run, &name)?;
            models += 1;
            steady.extend(meta.epochs.iter().skip(1).map(|e| e.seconds));
        }
        if steady.is_empty() {
            return Err(HarnessError::Bench {
                why: format!("the sweep with --jobs {jobs} recorded no steady-state epoch"),
            });
        }
        steady.sort_by(f64::total_cmp);
        let steady_epoch = steady[steady.len() / 2];
        rows.push(SweepRow {
            jobs,
            threads,
            models,
            seconds,
            steady_epoch,
        });
    }
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(Sweep {
        cores,
        cpu: ecnp_core::machine::cpu(),
        format,
        rows,
    })
}

impl Sweep {
    /// The steady-state speed-up of one job per core over one job of all the cores.
    pub fn speedup(&self) -> f64 {
        self.rows[1].steady_models_per_hour() / self.rows[0].steady_models_per_hour()
    }

    /// One JSON object.
    pub fn json(&self) -> String {
        let items: Vec<String> = self
            .rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"jobs\": {}, \"threads\": {}, \"models\": {}, \"seconds\": {:.1}, \"models_per_hour\": {:.1}, \"steady_epoch_seconds\": {:.2}, \"steady_models_per_hour\": {:.2}}}",
                    r.jobs,
                    r.threads,
                    r.models,
                    r.seconds,
                    r.wall_models_per_hour(),
                    r.steady_epoch,
                    r.steady_models_per_hour()
                )
            })
            .collect();
        format!(
            "{{\"cores\": {}, \"cpu\": {}, \"memory_format\": \"{}\", \"sweep\": [{}], \"steady_speedup\": {:.3}}}",
            self.cores,
            serde_json::Value::from(self.cpu.as_str()),
            self.format,
            items.join(", "),
            self.speedup()
        )
    }

    /// The lines a person reads.
    pub fn text(&self) -> String {
        let mut s = format!(
            "sweep: Exp 1's paper-preset model (baseline, 50,000 images, {}), {SWEEP_EPOCHS} epochs per model, from a fresh folder, {} cores of {}",
            self.format, self.cores, self.cpu
        );
        for r in &self.rows {
            s += &format!(
                "\n  --jobs {} --threads {}: steady epoch {:.1} s = {:.2} paper-preset models/h; wall {} models in {:.1} s = {:.1} models/h",
                r.jobs,
                r.threads,
                r.steady_epoch,
                r.steady_models_per_hour(),
                r.models,
                r.seconds,
                r.wall_models_per_hour()
            );
        }
        s + &format!(
            "\n  steady-state speed-up of one job per core: {:.2}x (wall clock {:.2}x)",
            self.speedup(),
            self.rows[1].wall_models_per_hour() / self.rows[0].wall_models_per_hour()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::{MemoryFormat, SweepRow, sweep_experiment};
    use ecnp_core::Preset;
    use ecnp_vision::experiment::ExperimentSpec;
    use ecnp_vision::model::{Arch, Condition};

    #[test]
    fn the_sweep_trains_exp1s_paper_data_baseline_in_the_asked_memory_format() {
        let exp1 = ecnp_core::registry::find("exp1").unwrap().builtin.unwrap();
        let paper = ExperimentSpec::from_toml(exp1, "exp1")
            .unwrap()
            .resolve(Preset::Paper, "fp")
            .unwrap()
            .models;
        let paper_baselines: Vec<_> = paper
            .iter()
            .filter(|j| j.config.condition == Condition::Baseline)
            .collect();
        for format in [MemoryFormat::Contiguous, MemoryFormat::ChannelsLast] {
            let text = sweep_experiment(exp1, format).unwrap();
            let models = ExperimentSpec::from_toml(&text, "sweep")
                .unwrap()
                .resolve(Preset::Smoke, "fp")
                .unwrap()
                .models;
            assert_eq!(
                models.len(),
                paper_baselines.len(),
                "{format}: the baseline models only"
            );
            for (m, p) in models
                .iter()
                .map(|j| &j.config)
                .zip(paper_baselines.iter().map(|j| &j.config))
            {
                assert_eq!(m.condition, Condition::Baseline);
                assert_eq!(m.epochs, super::SWEEP_EPOCHS);
                assert_eq!(
                    (m.train_per_class, m.batch_size, m.lr),
                    (p.train_per_class, p.batch_size, p.lr),
                    "{format}: the paper's data and step"
                );
                assert_eq!(m.train_per_class, None, "all 50,000 images");
                let Arch::Pipeline(arch) = m.arch else {
                    panic!("exp1 trains pipelines")
                };
                assert_eq!(arch.memory_format, format);
            }
        }
    }

    #[test]
    fn steady_models_per_hour_counts_the_jobs_side_by_side_and_30_epochs_a_model() {
        // The sweep's measurement in docs/timings.md ("The sweep in steady state") as the input.
        let one = SweepRow {
            jobs: 1,
            threads: 2,
            models: 2,
            seconds: 312.2,
            steady_epoch: 76.6,
        };
        let two = SweepRow {
            jobs: 2,
            threads: 1,
            models: 2,
            seconds: 296.6,
            steady_epoch: 152.7,
        };
        assert!((one.steady_models_per_hour() - 3600.0 / (30.0 * 76.6)).abs() < 1e-12);
        assert!((two.steady_models_per_hour() - 2.0 * 3600.0 / (30.0 * 152.7)).abs() < 1e-12);
        assert!(
            (two.steady_models_per_hour() / one.steady_models_per_hour() - 1.0033).abs() < 1e-4
        );
        // The wall clock counts every model the short sweep made, start-up included.
        assert!((two.wall_models_per_hour() - 2.0 * 3600.0 / 296.6).abs() < 1e-12);
    }
}
