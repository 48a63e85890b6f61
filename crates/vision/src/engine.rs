//! The vision engines behind one shape: a registry experiment's file is loaded and checked
//! ([`VisionSpec::load`], before any data is read), resolved once against the data
//! ([`VisionSpec::resolve`]), then planned ([`VisionExperiment::models`]), worked on by parallel
//! workers ([`VisionExperiment::work`]) and run ([`VisionExperiment::run`]), whichever engine it
//! is: the grid ([`crate::grid`]) or the modular one ([`crate::modular`]).
//!
//! The theory is not one of them: it trains nothing of its own and reads the grids it cites
//! ([`crate::grid::run_theory`]).

use ecnp_core::Preset;
use ecnp_core::registry::{Engine, Experiment};
use ecnp_core::results::ExperimentResult;
use std::path::Path;

use crate::error::VisionError;
use crate::experiment::{self, ExperimentSpec, ModelJob, Overrides, Resolved, ResolvedHead};
use crate::grid;
use crate::modular::{self, ModularResolved, ModularSpec};
use crate::run::{Context, WorkDone};

/// What a request asks of every vision spec on top of its file: the preset, the seeds (`--seeds`)
/// and the overrides (`--width`).
#[derive(Clone, Debug, PartialEq)]
pub struct SpecRequest {
    /// The preset.
    pub preset: Preset,
    /// The seeds instead of the file's, if given.
    pub seeds: Option<Vec<u64>>,
    /// The settings changed on top of the preset.
    pub overrides: Overrides,
}

/// A vision experiment's file, loaded and checked, with the request's seeds in place.
// One value per experiment of a run, moved rarely: boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum VisionSpec {
    /// A grid of models and cells (Experiments 1–4, the controls, the studies).
    Grid(ExperimentSpec),
    /// Modules trained apart and composed at a seam (Experiment 6).
    Modular(ModularSpec),
}

/// A vision experiment resolved under a request against the data: exactly what will run.
// One value per run, moved rarely: boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum VisionExperiment {
    /// A grid.
    Grid(Resolved),
    /// A modular experiment.
    Modular(ModularResolved),
}

impl VisionSpec {
    /// Load registry experiment `e` (its file under `dir`, else the built-in copy) and check it
    /// under `req`: its preset is defined and the overrides fit it. No data is needed, so a bad
    /// file or flag fails before CIFAR-10 is read or fetched. `None` for the other engines.
    pub fn load(
        e: &Experiment,
        dir: Option<&Path>,
        req: &SpecRequest,
    ) -> Result<Option<VisionSpec>, VisionError> {
        let spec = match e.engine {
            Engine::Vision => {
                let mut spec = experiment::load(e.id, dir)?;
                if let Some(seeds) = &req.seeds {
                    spec.train.seeds = seeds.clone();
                }
                spec.check_request(req.preset, req.overrides)?;
                VisionSpec::Grid(spec)
            }
            Engine::Modular => {
                let mut spec = modular::load(e.id, dir)?;
                if let Some(seeds) = &req.seeds {
                    spec.upstream.seeds = seeds.clone();
                }
                req.preset.pick(&spec.presets, &spec.name)?;
                VisionSpec::Modular(spec)
            }
            Engine::Robot { .. } | Engine::Theory { .. } => return Ok(None),
        };
        Ok(Some(spec))
    }

    /// Its experiment's name.
    pub fn name(&self) -> &str {
        match self {
            VisionSpec::Grid(s) => &s.name,
            VisionSpec::Modular(s) => &s.name,
        }
    }

    /// Resolve it under `req` for the data with `data_fingerprint` (part of every model key): the
    /// one resolution of a run. Seeds set by the request are among the stated changes.
    pub fn resolve(
        &self,
        req: &SpecRequest,
        data_fingerprint: &str,
    ) -> Result<VisionExperiment, VisionError> {
        let mut r = match self {
            VisionSpec::Grid(s) => VisionExperiment::Grid(s.resolve_with(
                req.preset,
                data_fingerprint,
                req.overrides,
            )?),
            VisionSpec::Modular(s) => {
                VisionExperiment::Modular(s.resolve(req.preset, data_fingerprint)?)
            }
        };
        if let Some(seeds) = &req.seeds {
            r.head_mut()
                .changes
                .push(format!("seeds set by --seeds to {seeds:?}"));
        }
        Ok(r)
    }
}

impl VisionExperiment {
    /// Its experiment's name.
    pub fn name(&self) -> &str {
        match self {
            VisionExperiment::Grid(r) => &r.spec.name,
            VisionExperiment::Modular(r) => &r.spec.name,
        }
    }

    /// Its preset, what that and the request changed, its test images and the key of its result
    /// slot (`results/<name>.json` takes only this spec's result).
    pub fn head(&self) -> &ResolvedHead {
        match self {
            VisionExperiment::Grid(r) => &r.head,
            VisionExperiment::Modular(r) => &r.head,
        }
    }

    fn head_mut(&mut self) -> &mut ResolvedHead {
        match self {
            VisionExperiment::Grid(r) => &mut r.head,
            VisionExperiment::Modular(r) => &mut r.head,
        }
    }

    /// The models it trains on CIFAR-10 images, for the plan ([`crate::run::plan`]); a modular
    /// experiment's downstream modules train on its upstream module's outputs and are timed with
    /// it.
    pub fn models(&self) -> Box<dyn Iterator<Item = &ModelJob> + '_> {
        match self {
            VisionExperiment::Grid(r) => Box::new(r.models.iter()),
            VisionExperiment::Modular(r) => Box::new(r.image_models()),
        }
    }

    /// A worker's pass ([`grid::work`], [`modular::work`]): make what no other process
    /// holds. With `only` (a Slurm array task's one grid model), a modular experiment is left to
    /// the finishing job: its seeds are split whole, not by model.
    pub fn work(&self, ctx: &mut Context<'_>, only: Option<&str>) -> Result<WorkDone, VisionError> {
        match self {
            VisionExperiment::Grid(r) => grid::work(ctx, r, only),
            VisionExperiment::Modular(_) if only.is_some() => Ok(WorkDone::default()),
            VisionExperiment::Modular(r) => modular::work(ctx, r),
        }
    }

    /// Make whatever is missing, then write its result into its slot; returns the result.
    pub fn run(&self, ctx: &mut Context<'_>) -> Result<ExperimentResult, VisionError> {
        match self {
            VisionExperiment::Grid(r) => grid::run(ctx, r),
            VisionExperiment::Modular(r) => modular::run(ctx, r),
        }
    }

    /// The grid, if it is one (the theory cites grids).
    pub fn grid(&self) -> Option<&Resolved> {
        match self {
            VisionExperiment::Grid(r) => Some(r),
            VisionExperiment::Modular(_) => None,
        }
    }

    /// The grid, if it is one, by value.
    pub fn into_grid(self) -> Option<Resolved> {
        match self {
            VisionExperiment::Grid(r) => Some(r),
            VisionExperiment::Modular(_) => None,
        }
    }
}
