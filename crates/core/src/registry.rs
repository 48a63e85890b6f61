//! The registry of experiments: one ordered list, the only place an experiment is named. The CLI,
//! `reproduce all`, the engines' loaders and the report all read it, so adding an experiment is one
//! TOML file under `experiments/` and one line here.
//!
//! The files are embedded (`include_str!`), so a binary runs anywhere; a file of the same name in an
//! experiments folder given at run time takes precedence.

use crate::error::CoreError;

/// What runs an experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// Trained and evaluated on libtorch (`ecnp-vision`).
    Vision,
    /// Simulated in MuJoCo by the `ecnp-robot` binary: once with the file's own grasp attempts when
    /// `max_attempts` is empty, else once per value (a sensitivity run of its own name each).
    Robot {
        /// Grasp attempts per trial, one run each; empty for the file's own.
        max_attempts: &'static [usize],
    },
    /// Separately trained modules composed at inference (`ecnp-vision`'s modular engine):
    /// Experiment 6.
    Modular,
    /// Not trained: Theorem 2.1 and Eq. 1 measured on the models of `sources`, after every vision
    /// experiment of the run.
    Theory {
        /// The experiments whose trained models are measured.
        sources: &'static [&'static str],
    },
}

/// One experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Experiment {
    /// Its id: the name on the command line and of its result files.
    pub id: &'static str,
    /// What runs it.
    pub engine: Engine,
    /// Its file under `experiments/` (None: it has no settings of its own).
    pub file: Option<&'static str>,
    /// The shipped copy of that file.
    pub builtin: Option<&'static str>,
    /// Its title where it has no file of its own (a file's is its `title`).
    pub title: Option<&'static str>,
}

impl Experiment {
    /// Its title: its file's `title` (the shipped copy's), with the grasp attempts of a
    /// sensitivity run, else the registry's own.
    pub fn title(&self) -> String {
        let from_file = self.builtin.and_then(|text| {
            let table: toml::Table = toml::from_str(text).ok()?;
            Some(table.get("title")?.as_str()?.to_string())
        });
        let title = from_file
            .or(self.title.map(str::to_string))
            .unwrap_or_default();
        match self.engine {
            Engine::Robot { max_attempts } if !max_attempts.is_empty() => {
                let n: Vec<String> = max_attempts.iter().map(usize::to_string).collect();
                format!("{title}, at {} grasp attempts per trial", n.join(" and "))
            }
            _ => title,
        }
    }

    /// What runs it, in a word: `vision`, `robot`, `modular`, `theory`.
    pub fn engine_name(&self) -> &'static str {
        match self.engine {
            Engine::Vision => "vision",
            Engine::Robot { .. } => "robot",
            Engine::Modular => "modular",
            Engine::Theory { .. } => "theory",
        }
    }
}

/// Every experiment as a Markdown table (id, what runs it, title), in registry order: what
/// `ecnp reproduce --list` prints and the guide's list of experiments is.
pub fn markdown_list() -> String {
    let mut out = String::from("| id | engine | title |\n|---|---|---|\n");
    for e in &REGISTRY {
        out.push_str(&format!(
            "| `{}` | {} | {} |\n",
            e.id,
            e.engine_name(),
            e.title()
        ));
    }
    out
}

macro_rules! experiment {
    ($id:literal, $engine:expr, $file:literal) => {
        Experiment {
            id: $id,
            engine: $engine,
            file: Some($file),
            builtin: Some(include_str!(concat!("../../../experiments/", $file))),
            title: None,
        }
    };
    ($id:literal, $engine:expr, title = $title:literal) => {
        Experiment {
            id: $id,
            engine: $engine,
            file: None,
            builtin: None,
            title: Some($title),
        }
    };
}

use Engine::{Modular, Robot, Theory, Vision};

/// Every experiment, in the order `reproduce all` runs them: the paper's five, the controls and the
/// E0 sweep, then the fidelity studies (the init before/after, the penalty's reduction, Exp 4 by
/// width, at a second seed and by width at the paper's protocol, the schedule, §5.2's V2, Exp 5's grasp attempts and Exp 5 without its grasp-height clamp), Exp 5 through a depth camera
/// and with the cube anywhere in a region of the table (with the oracle, and through the camera),
/// Experiments 6, 7 and 8 (beyond the paper; Exp 8 without LayerNorm also at more seeds), then
/// the theory on the trained models.
pub const REGISTRY: [Experiment; 27] = [
    experiment!("exp1", Vision, "exp1.toml"),
    experiment!("exp2", Vision, "exp2.toml"),
    experiment!("exp3", Vision, "exp3.toml"),
    experiment!("exp4", Vision, "exp4.toml"),
    experiment!("exp5", Robot { max_attempts: &[] }, "exp5.toml"),
    experiment!("controls", Vision, "controls.toml"),
    experiment!("e0", Vision, "e0.toml"),
    experiment!("init_tch", Vision, "init_tch.toml"),
    experiment!("penalty", Vision, "penalty.toml"),
    experiment!("penalty_resnet", Vision, "penalty_resnet.toml"),
    experiment!("exp4_width", Vision, "exp4_width.toml"),
    experiment!("exp4_seeds", Vision, "exp4_seeds.toml"),
    experiment!("exp4_ladder", Vision, "exp4_ladder.toml"),
    experiment!("schedule", Vision, "schedule.toml"),
    experiment!("v2", Vision, "v2.toml"),
    experiment!(
        "exp5_attempts",
        Robot {
            max_attempts: &[1, 3]
        },
        "exp5.toml"
    ),
    experiment!(
        "exp5_noclamp",
        Robot { max_attempts: &[] },
        "exp5_noclamp.toml"
    ),
    experiment!(
        "exp5_camera",
        Robot { max_attempts: &[] },
        "exp5_camera.toml"
    ),
    experiment!(
        "exp5_workspace",
        Robot { max_attempts: &[] },
        "exp5_workspace.toml"
    ),
    experiment!(
        "exp5_workspace_camera",
        Robot { max_attempts: &[] },
        "exp5_workspace_camera.toml"
    ),
    experiment!("exp6", Modular, "exp6.toml"),
    experiment!("exp7", Vision, "exp7.toml"),
    experiment!("exp7_controls", Vision, "exp7_controls.toml"),
    experiment!("exp8", Vision, "exp8.toml"),
    experiment!("exp8_seeds", Vision, "exp8_seeds.toml"),
    experiment!("exp8_modular", Modular, "exp8_modular.toml"),
    experiment!(
        "theory",
        Theory {
            sources: &["exp1", "e0", "exp2"]
        },
        title = "Theory on the trained pipelines: Theorem 2.1's attenuation under conservation, Eq. 1's bound on the baselines"
    ),
];

/// The experiment `id`, or an error listing the known ids.
pub fn find(id: &str) -> Result<&'static Experiment, CoreError> {
    REGISTRY
        .iter()
        .find(|e| e.id == id)
        .ok_or_else(|| CoreError::UnknownExperiment {
            id: id.into(),
            known: ids().collect::<Vec<_>>().join(", "),
        })
}

/// An experiment's file as text: `<dir>/<file>` (default `./experiments`) when it exists there,
/// else the shipped copy; with the origin its errors name (the path, or `built-in <file>`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecText {
    /// The TOML.
    pub text: std::borrow::Cow<'static, str>,
    /// What errors in it name.
    pub origin: String,
}

/// The file of experiment `id` for the engine `engine` (named in the error as `what`), read by
/// the one rule every engine follows ([`SpecText`]). `hint` follows the error of an experiment of
/// another engine.
pub fn spec_text(
    id: &str,
    dir: Option<&std::path::Path>,
    engine: fn(&Engine) -> bool,
    what: &'static str,
    hint: &'static str,
) -> Result<SpecText, CoreError> {
    let entry = find(id)?;
    let (Some(file), Some(builtin), true) = (entry.file, entry.builtin, engine(&entry.engine))
    else {
        return Err(CoreError::WrongEngine {
            id: id.into(),
            engine: what,
            hint,
        });
    };
    let path = dir
        .unwrap_or(std::path::Path::new("experiments"))
        .join(file);
    if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(|e| CoreError::SpecUnreadable {
            path: path.display().to_string(),
            why: e.to_string(),
        })?;
        Ok(SpecText {
            text: text.into(),
            origin: path.display().to_string(),
        })
    } else {
        Ok(SpecText {
            text: builtin.into(),
            origin: format!("built-in {file}"),
        })
    }
}

/// An engine's experiment file, as the registry reads it: which engine's it is, how it parses
/// and checks, and the name it gives itself. [`load_spec`] is the one loader of every engine.
pub trait SpecFile: Sized {
    /// The engine's name in errors (`vision`, `modular`, `robot`).
    const ENGINE: &'static str;
    /// What follows the error for an experiment of another engine.
    const HINT: &'static str = "";
    /// The error of a file that does not parse or check.
    type Error: From<CoreError>;
    /// Whether an experiment of `engine` is read as this kind of file.
    fn is_mine(engine: &Engine) -> bool;
    /// Parse and check the file's `text`; errors name `origin`.
    fn from_toml(text: &str, origin: &str) -> Result<Self, Self::Error>;
    /// The `name` the file gives itself.
    fn name(&self) -> &str;
}

/// Load experiment `id`'s file of kind `S`: from `dir` (default `./experiments`) if it is there,
/// else the shipped copy ([`spec_text`]), parsed, checked and refused when it names another
/// experiment ([`check_spec_name`]). Also returns the origin its errors name.
pub fn load_spec<S: SpecFile>(
    id: &str,
    dir: Option<&std::path::Path>,
) -> Result<(S, String), S::Error> {
    let file = spec_text(id, dir, S::is_mine, S::ENGINE, S::HINT)?;
    let spec = S::from_toml(&file.text, &file.origin)?;
    check_spec_name(id, spec.name(), &file.origin)?;
    Ok((spec, file.origin))
}

/// Refuse a file of experiment `id` whose `name` is `name` (its results would be written under
/// another experiment's name).
pub fn check_spec_name(id: &str, name: &str, origin: &str) -> Result<(), CoreError> {
    if name == id {
        Ok(())
    } else {
        Err(CoreError::SpecMisnamed {
            path: origin.into(),
            name: name.into(),
            id: id.into(),
        })
    }
}

/// The name of a robot experiment's sensitivity run with `max_attempts` grasp attempts per trial:
/// its trials and result files carry it, so they never mix with the main run's.
pub fn attempts_run_name(experiment: &str, max_attempts: usize) -> String {
    format!("{experiment}_attempts{max_attempts}")
}

/// Every id, in registry order.
pub fn ids() -> impl Iterator<Item = &'static str> {
    REGISTRY.iter().map(|e| e.id)
}

/// The experiments a selection names: `all` (the whole registry), or comma-separated ids, each
/// checked, in the order given, without repeats.
pub fn select(selection: &str) -> Result<Vec<&'static Experiment>, CoreError> {
    Ok(selection.parse::<Selection>()?.experiments())
}

/// Which experiments a run is asked for, parsed once where the request is made: the whole
/// registry (which also builds the report), or some of its ids, each checked, in the order
/// given, without repeats. Written and read back as its text (`all`, or `exp1,exp2`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Selection {
    /// `all`: every experiment, in registry order, then the report.
    All,
    /// These experiments of the registry.
    Ids(Vec<&'static Experiment>),
}

impl Selection {
    /// The experiments, in order.
    pub fn experiments(&self) -> Vec<&'static Experiment> {
        match self {
            Selection::All => REGISTRY.iter().collect(),
            Selection::Ids(experiments) => experiments.clone(),
        }
    }
}

impl std::str::FromStr for Selection {
    type Err = CoreError;

    fn from_str(s: &str) -> Result<Selection, CoreError> {
        if s.trim() == "all" {
            return Ok(Selection::All);
        }
        let mut experiments: Vec<&'static Experiment> = vec![];
        for id in s.split(',').map(str::trim) {
            let e = find(id)?;
            if !experiments.contains(&e) {
                experiments.push(e);
            }
        }
        Ok(Selection::Ids(experiments))
    }
}

impl std::fmt::Display for Selection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Selection::All => f.write_str("all"),
            Selection::Ids(experiments) => f.write_str(
                &experiments
                    .iter()
                    .map(|e| e.id)
                    .collect::<Vec<_>>()
                    .join(","),
            ),
        }
    }
}

impl TryFrom<String> for Selection {
    type Error = CoreError;

    fn try_from(s: String) -> Result<Selection, CoreError> {
        s.parse()
    }
}

impl From<Selection> for String {
    fn from(s: Selection) -> String {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every experiment has a title to list, and the list is one row per experiment in order.
    #[test]
    fn every_experiment_has_a_title_and_a_row() {
        for e in &REGISTRY {
            assert!(!e.title().is_empty(), "{} has no title", e.id);
        }
        assert_eq!(
            find("exp5_attempts").unwrap().title(),
            format!(
                "{}, at 1 and 3 grasp attempts per trial",
                find("exp5").unwrap().title()
            )
        );
        let list = markdown_list();
        let rows: Vec<&str> = list.lines().skip(2).collect();
        assert_eq!(rows.len(), REGISTRY.len());
        assert!(rows[0].starts_with("| `exp1` | vision | Experiment 1: accuracy retained"));
        assert!(
            rows.last()
                .unwrap()
                .starts_with("| `theory` | theory | Theory on the trained")
        );
    }

    #[test]
    fn every_engine_reads_its_file_by_one_rule() {
        let vision = |e: &Engine| matches!(e, Engine::Vision);
        // No folder: the shipped copy, named as such.
        let t = spec_text(
            "exp1",
            Some(std::path::Path::new("/nonexistent")),
            vision,
            "vision",
            "",
        )
        .unwrap();
        assert_eq!(
            (t.origin.as_str(), t.text.as_ref()),
            ("built-in exp1.toml", find("exp1").unwrap().builtin.unwrap())
        );
        // A file in the folder wins, and errors name its path.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("exp1.toml"), "name = \"exp1\"").unwrap();
        let t = spec_text("exp1", Some(dir.path()), vision, "vision", "").unwrap();
        assert_eq!(
            (t.origin, t.text.as_ref()),
            (
                dir.path().join("exp1.toml").display().to_string(),
                "name = \"exp1\""
            )
        );
        // Another engine's experiment, and a file named for another experiment.
        let err = spec_text("exp5", None, vision, "vision", " (try ecnp robot)").unwrap_err();
        assert_eq!(
            err.to_string(),
            "experiment exp5 is not a vision experiment (try ecnp robot)"
        );
        assert!(check_spec_name("exp1", "exp1", "f").is_ok());
        let err = check_spec_name("exp1", "exp2", "f.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "f.toml: name = \"exp2\", but the file is experiment exp1's; its results would be written as exp2's (set name = \"exp1\")"
        );
    }

    /// A file kind that is its own name, for the loader's rules alone.
    struct NameOnly(String);

    impl SpecFile for NameOnly {
        const ENGINE: &'static str = "vision";
        type Error = CoreError;

        fn is_mine(engine: &Engine) -> bool {
            matches!(engine, Engine::Vision)
        }

        fn from_toml(text: &str, _origin: &str) -> Result<NameOnly, CoreError> {
            Ok(NameOnly(text.trim().to_string()))
        }

        fn name(&self) -> &str {
            &self.0
        }
    }

    #[test]
    fn the_one_loader_reads_checks_and_names_each_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("exp1.toml"), "exp1\n").unwrap();
        let (spec, origin) = load_spec::<NameOnly>("exp1", Some(dir.path())).unwrap();
        assert_eq!(
            (spec.0.as_str(), origin),
            ("exp1", dir.path().join("exp1.toml").display().to_string())
        );
        std::fs::write(dir.path().join("exp1.toml"), "exp2").unwrap();
        assert!(matches!(
            load_spec::<NameOnly>("exp1", Some(dir.path())),
            Err(CoreError::SpecMisnamed { .. })
        ));
        assert!(matches!(
            load_spec::<NameOnly>("exp5", None),
            Err(CoreError::WrongEngine {
                engine: "vision",
                ..
            })
        ));
    }

    #[test]
    fn ids_are_unique_and_files_embedded() {
        let mut ids: Vec<_> = ids().collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), REGISTRY.len());
        for e in &REGISTRY {
            assert_eq!(e.file.is_some(), e.builtin.is_some(), "{}", e.id);
            if let Some(text) = e.builtin {
                assert!(text.contains("name = "), "{}: {:?}", e.id, e.file);
            }
            if let Engine::Theory { sources } = e.engine {
                for s in sources {
                    assert_eq!(
                        find(s).unwrap().engine,
                        Engine::Vision,
                        "{} measures {s}",
                        e.id
                    );
                }
            }
        }
    }

    #[test]
    fn selections_are_checked() {
        assert_eq!(select("all").unwrap().len(), REGISTRY.len());
        let v: Vec<_> = select("exp2, exp1,exp2")
            .unwrap()
            .iter()
            .map(|e| e.id)
            .collect();
        assert_eq!(v, ["exp2", "exp1"]);
        // Parsed once, written and read back as its text.
        let s: Selection = "exp2, exp1,exp2".parse().unwrap();
        assert_eq!(
            (s.to_string(), serde_json::to_string(&s).unwrap()),
            ("exp2,exp1".to_string(), "\"exp2,exp1\"".to_string())
        );
        assert_eq!(
            serde_json::from_str::<Selection>("\" all \"").unwrap(),
            Selection::All
        );
        assert!(serde_json::from_str::<Selection>("\"exp9\"").is_err());
        let err = select("exp1,exp9").unwrap_err().to_string();
        assert!(
            err.starts_with("unknown experiment 'exp9' (expected one of: exp1, exp2,"),
            "{err}"
        );
    }
}
