//! The experiment files' tests: resolution at each preset, shared model keys, and every bad setting named (kept apart so that mod.rs reads top to bottom).

use super::*;
use crate::model::{InitScheme, MemoryFormat};

#[test]
fn shipped_grids_are_the_papers() {
    let e1 = load("exp1", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert_eq!(e1.models.len(), 15); // 3 conditions × 5 seeds at depth 2
    assert_eq!(e1.cells.len(), 6);
    assert!(e1.head.changes.is_empty());
    assert!(
        e1.models
            .iter()
            .all(|m| m.config.epochs == 30 && m.config.train_per_class.is_none())
    );
    let e2 = load("exp2", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert_eq!(e2.models.len(), 8); // 2 conditions × depths 2–5
    assert!(e2.cells.iter().all(|c| c.boundaries == Boundaries::Every));
    let e3 = load("exp3", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert_eq!(e3.models.len(), 2);
    assert_eq!(e3.cells.len(), 20); // 4 noise types × 5 σ
    // Exp 3's models are Exp 2's depth-3 models: same keys, trained once.
    for m in &e3.models {
        assert!(e2.models.iter().any(|n| n.config.key() == m.config.key()));
    }
}

#[test]
fn exp4_grid_and_per_norm_protocols() {
    let e4 = load("exp4", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert_eq!(e4.models.len(), 6); // 2 norms × 3 conditions
    assert_eq!(e4.cells.len(), 12, "six σ at raw and at SNR-matched σ");
    for m in &e4.models {
        let Arch::Resnet18(r) = m.config.arch else {
            panic!()
        };
        assert_eq!(r.width, 1.0);
        assert!(m.config.augment);
        match r.norm {
            Norm::Bn => assert!(
                m.config.epochs == 30 && m.config.lr == 1e-3 && m.config.grad_clip.is_none()
            ),
            Norm::None => assert!(
                m.config.epochs == 40 && m.config.lr == 3e-4 && m.config.grad_clip == Some(1.0)
            ),
            Norm::PreLn => unreachable!("a ResNet grid has no pre-LN"),
        }
    }
    let q = load("exp4", None)
        .unwrap()
        .resolve(Preset::Quick, "fp")
        .unwrap();
    assert_eq!(q.models.len(), 6);
    assert!(
        q.head
            .changes
            .iter()
            .any(|c| c.starts_with("ResNet width ×1 → ×")),
        "{:?}",
        q.head.changes
    );
}

#[test]
fn the_width_study_is_a_grid_of_widths_that_nothing_else_changes() {
    let spec = load("exp4_width", None).unwrap();
    let q = spec.resolve(Preset::Quick, "fp").unwrap();
    let widths: Vec<f64> = q
        .models
        .iter()
        .map(|m| match m.config.arch {
            Arch::Resnet18(r) => r.width,
            _ => unreachable!(),
        })
        .collect();
    assert_eq!(
        q.models.len(),
        2 * 3 * 2,
        "two norms × three widths × baseline and conservation"
    );
    assert_eq!(widths.iter().filter(|w| **w == 0.5).count(), 4);
    assert!(
        !q.head.changes.iter().any(|c| c.starts_with("ResNet width")),
        "its widths are its own, not a preset's change: {:?}",
        q.head.changes
    );
    let err = spec
        .resolve_with(Preset::Quick, "fp", Overrides { width: Some(0.25) })
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "--width: experiment exp4_width is a width study (model.widths sets its widths)"
    );
    let text = ecnp_core::registry::find("exp4_width")
        .unwrap()
        .builtin
        .unwrap()
        .replace("[presets.quick]", "[presets.quick]\nwidth = 0.5");
    let err = ExperimentSpec::from_toml(&text, "w.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("model.widths sets the widths: a preset may not set width too"),
        "{err}"
    );
    // --width on Exp 4 itself is a preset change, and keys the result apart from Exp 4's own.
    let e4 = load("exp4", None).unwrap();
    let (plain, wide) = (
        e4.resolve(Preset::Paper, "fp").unwrap(),
        e4.resolve_with(Preset::Paper, "fp", Overrides { width: Some(0.25) })
            .unwrap(),
    );
    assert!(
        wide.head
            .changes
            .iter()
            .any(|c| c.starts_with("ResNet width ×1 → ×0.25")),
        "{:?}",
        wide.head.changes
    );
    assert_ne!(plain.head.result_key, wide.head.result_key);
    assert_eq!(
        plain.head.result_key,
        super::spec_key(&e4),
        "without an override the key is the spec's, as before"
    );
}

#[test]
fn exp4_records_the_epochs_of_each_norm() {
    let models = |name: &str, preset| {
        load(name, None)
            .unwrap()
            .resolve(preset, "fp")
            .unwrap()
            .models
    };
    let by = |pairs: &[(&str, usize)]| {
        pairs
            .iter()
            .map(|(n, e)| (n.to_string(), *e))
            .collect::<std::collections::BTreeMap<_, _>>()
    };
    assert_eq!(
        epochs_by_norm(&models("exp4", Preset::Paper)),
        by(&[("bn", 30), ("none", 40)])
    );
    assert_eq!(
        epochs_by_norm(&models("exp4", Preset::Quick)),
        by(&[("bn", 10), ("none", 12)])
    );
    // One epoch count for every model (the smoke preset; the pipelines): nothing to say per norm.
    assert!(epochs_by_norm(&models("exp4", Preset::Smoke)).is_empty());
    assert!(epochs_by_norm(&models("exp1", Preset::Paper)).is_empty());
}

#[test]
fn fidelity_studies_share_their_reference_models() {
    // Each fidelity study adds only the models that differ from the experiment it varies.
    let keys = |name: &str| -> Vec<String> {
        load(name, None)
            .unwrap()
            .resolve(Preset::Quick, "fp")
            .unwrap()
            .models
            .iter()
            .map(|m| m.config.key())
            .collect()
    };
    let (e1, e4) = (keys("exp1"), keys("exp4"));
    let new = |study: &str, reference: &[String]| {
        keys(study)
            .iter()
            .filter(|k| !reference.contains(k))
            .count()
    };
    assert_eq!(new("penalty", &e1), 5, "five batch-sum penalty models");
    assert_eq!(
        new("penalty_resnet", &e4),
        2,
        "one batch-sum penalty per norm"
    );
    assert_eq!(new("schedule", &e1), 3, "three per-step models at seed 42");
    assert_eq!(
        new("init_tch", &e1),
        15,
        "every model again under tch's init"
    );
    assert_eq!(new("v2", &e1), 10, "V2 and BiggerBaseline × 5 seeds");
    assert_eq!(
        new("exp4_width", &e4),
        8,
        "the two pairs at widths 0.125 and 0.5; at 0.25 they are Exp 4's"
    );
    assert_eq!(
        new("exp4_seeds", &e4),
        2,
        "the no-BN pair at seed 123; at seed 42 it is Exp 4's"
    );
    let e8 = keys("exp8");
    assert_eq!(
        new("exp8_seeds", &e8),
        12,
        "the three no-LN transformers at seeds 789, 1024, 2048 and 4096; at 42, 123 and 456 they are Exp 8's"
    );
    // The studies cite the paper's values of the experiment they vary, for their conditions.
    let (penalty, exp1) = (load("penalty", None).unwrap(), load("exp1", None).unwrap());
    assert_eq!(
        penalty.paper.len(),
        2 * 6 + 2,
        "Table 2's baseline and penalty rows, Table 1's two counts"
    );
    assert!(
        penalty
            .paper
            .iter()
            .all(|p| exp1.paper.contains(p) && p.condition != "conservation")
    );
    assert_eq!(load("penalty_resnet", None).unwrap().paper.len(), 28);
    let v2 = load("v2", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    for m in &v2.models {
        let Arch::Pipeline(p) = m.config.arch else {
            panic!()
        };
        assert_eq!(
            p.gate_hidden.is_some(),
            m.config.condition.gated(),
            "{:?}",
            m.config.condition
        );
        if p.gate_hidden.is_some() {
            assert_eq!(m.config.arch.parameters(), 98_698);
        }
    }
    let tch = load("init_tch", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert!(tch.models.iter().all(|m| m.config.init == InitScheme::Tch));
    let e1 = load("exp1", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert!(
        e1.models
            .iter()
            .all(|m| m.config.init == InitScheme::Pytorch),
        "PyTorch's init is the default"
    );
}

#[test]
fn presets_keep_the_shape_and_say_what_changed() {
    let spec = load("exp1", None).unwrap();
    let paper = spec.resolve(Preset::Paper, "fp").unwrap();
    for preset in [Preset::Quick, Preset::Smoke] {
        let r = spec.resolve(preset, "fp").unwrap();
        assert_eq!(r.models.len(), paper.models.len());
        assert_eq!(r.cells, paper.cells);
        assert!(!r.head.changes.is_empty());
        assert!(
            r.head.changes.iter().any(|c| c.starts_with("epochs 30 → ")),
            "{:?}",
            r.head.changes
        );
    }
    let mut lacking = spec.clone();
    lacking.presets.remove(&Preset::Smoke);
    let err = lacking
        .resolve(Preset::Smoke, "fp")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("experiment exp1 defines no 'smoke' preset"),
        "{err}"
    );
    assert!(
        load("exp5", None)
            .unwrap_err()
            .to_string()
            .contains("not a vision experiment")
    );
    assert!(
        load("exp9", None)
            .unwrap_err()
            .to_string()
            .contains("unknown experiment 'exp9'")
    );
}

#[test]
fn experiment_7_attacks_experiment_1s_own_models_at_boundary_0_only() {
    let spec = |id: &str| load(id, None).unwrap();
    for preset in [Preset::Smoke, Preset::Quick, Preset::Paper] {
        let keys = |id: &str| {
            spec(id)
                .resolve(preset, "fp")
                .unwrap()
                .models
                .iter()
                .map(|m| m.config.key())
                .collect::<Vec<_>>()
        };
        assert_eq!(
            keys("exp7"),
            keys("exp1"),
            "exp7 trains nothing at {preset:?}: its models are exp1's"
        );
        // The controls' seed-42 models, in the controls' order (seed-major there, one seed here).
        let controls: Vec<_> = spec("controls")
            .resolve(preset, "fp")
            .unwrap()
            .models
            .iter()
            .filter(|m| m.config.seed == 42)
            .map(|m| m.config.key())
            .collect();
        assert_eq!(
            keys("exp7_controls"),
            controls,
            "exp7_controls trains nothing at {preset:?}: its models are the controls' seed-42 ones"
        );
    }
    let exp7 = ecnp_core::registry::find("exp7").unwrap().builtin.unwrap();
    for (what, text) in [
        (
            "every boundary",
            exp7.replace("boundaries = \"first\"", "boundaries = \"every\""),
        ),
        (
            "SNR matching",
            exp7.replace(
                "boundaries = \"first\"",
                "boundaries = \"first\"\nsnr_matched = [false, true]",
            ),
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("exp7.toml");
        std::fs::write(&path, text).unwrap();
        let err = load("exp7", Some(dir.path())).unwrap_err().to_string();
        let expected = format!(
            "{}: eval.noise pgd is an attack at boundary 0 at raw σ",
            path.display()
        );
        assert!(err.starts_with(&expected), "{what}: {err}");
    }
}

#[test]
fn bad_specs_are_named() {
    let builtin = ecnp_core::registry::find("exp1").unwrap().builtin.unwrap();
    let text = builtin.replace("sigmas = [0.0,", "sigmas = [0.3,");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("x.toml: eval.sigmas must start with 0"),
        "{err}"
    );
    let text = builtin.replace("\"penalty\"", "\"magic\"");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("x.toml: ")
            && err.contains("unknown variant `magic`, expected one of `baseline`"),
        "{err}"
    );
    let text = builtin.replace("[presets.quick]", "[presets.paper]");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("paper is the protocol itself"), "{err}");
    let text = builtin.replace("batch_size = 256", "batch_size = 256\nbogus = 1");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `bogus`"), "{err}");
    // Bias draws need a systematic-bias cell and at least two draws.
    let text = builtin.replace(
        "boundaries = \"first\"",
        "boundaries = \"first\"\nbias_draws = 30",
    );
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("eval.bias_draws is set, but eval.noise has no systematic_bias cell"),
        "{err}"
    );
    let exp3 = ecnp_core::registry::find("exp3").unwrap().builtin.unwrap();
    let err =
        ExperimentSpec::from_toml(&exp3.replace("bias_draws = 30", "bias_draws = 1"), "x.toml")
            .unwrap_err()
            .to_string();
    assert!(err.contains("eval.bias_draws must be at least 2"), "{err}");
}

#[test]
fn the_memory_format_is_an_experiment_setting_that_keys_every_model() {
    for id in ["exp1", "exp4"] {
        let builtin = ecnp_core::registry::find(id).unwrap().builtin.unwrap();
        let plain = ExperimentSpec::from_toml(builtin, id)
            .unwrap()
            .resolve(Preset::Paper, "fp")
            .unwrap();
        let text = builtin.replace("[model]\n", "[model]\nmemory_format = \"channels_last\"\n");
        let cl = ExperimentSpec::from_toml(&text, id)
            .unwrap()
            .resolve(Preset::Paper, "fp")
            .unwrap();
        assert_eq!(plain.models.len(), cl.models.len());
        for (a, b) in plain.models.iter().zip(&cl.models) {
            let format = match b.config.arch {
                Arch::Pipeline(p) => p.memory_format,
                Arch::Resnet18(r) => r.memory_format,
                Arch::Downstream(_) | Arch::Vit(_) => unreachable!(),
            };
            assert_eq!(format, MemoryFormat::ChannelsLast, "{id}");
            assert_ne!(
                a.config.key(),
                b.config.key(),
                "{id}: a channels-last model is another model"
            );
        }
        let bad = builtin.replace("[model]\n", "[model]\nmemory_format = \"nhwc\"\n");
        let err = ExperimentSpec::from_toml(&bad, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("x.toml: ")
                && err.contains("unknown variant `nhwc`, expected `contiguous` or `channels_last`"),
            "{err}"
        );
    }
}

#[test]
fn only_systematic_bias_cells_are_drawn_again() {
    let spec = ExperimentSpec::from_toml(
        ecnp_core::registry::find("exp3").unwrap().builtin.unwrap(),
        "exp3",
    )
    .unwrap();
    let cell = |noise, sigma| Cell {
        noise,
        sigma,
        boundaries: Boundaries::First,
        snr_matched: false,
        budget: ecnp_core::noise::BudgetRef::Signal,
    };
    assert_eq!(
        spec.eval.draws_of(&cell(NoiseKind::SystematicBias, 0.2)),
        30
    );
    assert_eq!(
        spec.eval.draws_of(&cell(NoiseKind::SystematicBias, 0.0)),
        1,
        "σ = 0 draws nothing"
    );
    assert_eq!(spec.eval.draws_of(&cell(NoiseKind::Gaussian, 0.2)), 1);
    // Draw 0 is the cell itself (its label and seed unchanged); the others are new labels.
    let c = cell(NoiseKind::SystematicBias, 0.2);
    assert_eq!(c.draw_label("k", 0), c.label("k"));
    assert_eq!(c.draw_label("k", 7), format!("{}/draw7", c.label("k")));
    assert_eq!(
        crate::eval::draw_seed(42, "k", &c, 0),
        crate::eval::cell_seed(42, "k", &c)
    );
    let seeds: std::collections::BTreeSet<u64> = (0..30)
        .map(|k| crate::eval::draw_seed(42, "k", &c, k))
        .collect();
    assert_eq!(seeds.len(), 30);
}

#[test]
fn the_paper_protocol_ladder_reuses_exp4s_quarter_width_models_and_computes_half_width_channels_last()
 {
    let ladder = load("exp4_ladder", None)
        .unwrap()
        .resolve(Preset::Paper, "fp")
        .unwrap();
    assert!(
        ladder.head.changes.is_empty(),
        "the paper's protocol, nothing changed: {:?}",
        ladder.head.changes
    );
    assert_eq!(
        ladder.models.len(),
        3 * 2,
        "three widths × baseline and conservation, no BN"
    );
    let quarter = load("exp4", None)
        .unwrap()
        .resolve_with(Preset::Paper, "fp", Overrides { width: Some(0.25) })
        .unwrap();
    for m in &ladder.models {
        let Arch::Resnet18(r) = m.config.arch else {
            panic!()
        };
        assert_eq!(r.norm, Norm::None);
        assert!(
            m.config.epochs == 40
                && m.config.lr == 3e-4
                && m.config.grad_clip == Some(1.0)
                && m.config.train_per_class.is_none()
        );
        let shared = quarter
            .models
            .iter()
            .any(|q| q.config.key() == m.config.key());
        // The ×0.25 pair exists (Exp 4 at --width 0.25): same keys, contiguous. The others are new.
        assert_eq!(shared, r.width == 0.25, "width {}", r.width);
        let expected = if r.width == 0.5 {
            MemoryFormat::ChannelsLast
        } else {
            MemoryFormat::Contiguous
        };
        assert_eq!(r.memory_format, expected, "width {}", r.width);
    }
    // The widest is claimed first (workers take models in grid order).
    let Arch::Resnet18(first) = ladder.models[0].config.arch else {
        panic!()
    };
    assert_eq!(first.width, 0.5);
    assert_eq!(ladder.cells.len(), 12, "six σ at raw and at matched SNR");
    // At the quick preset its small widths are exp4_width's own models; ×0.5 is new there.
    let (lq, wq) = (
        load("exp4_ladder", None)
            .unwrap()
            .resolve(Preset::Quick, "fp")
            .unwrap(),
        load("exp4_width", None)
            .unwrap()
            .resolve(Preset::Quick, "fp")
            .unwrap(),
    );
    let shared = lq
        .models
        .iter()
        .filter(|m| wq.models.iter().any(|w| w.config.key() == m.config.key()))
        .count();
    assert_eq!(shared, 4, "×0.125 and ×0.25 at the quick protocol");
    // A by_width key must be one of the widths, written as a number.
    let text = ecnp_core::registry::find("exp4_ladder")
        .unwrap()
        .builtin
        .unwrap();
    for bad in ["\"0.75\"", "\"half\""] {
        let err = ExperimentSpec::from_toml(&text.replace("\"0.5\"", bad), "l.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("model.by_width.{bad}: a width of model.widths")),
            "{err}"
        );
    }
    // A spec without by_width keys as before (the field is left out of its serialisation).
    let e4 = load("exp4_width", None).unwrap();
    assert!(!serde_json::to_string(&e4).unwrap().contains("by_width"));
}

#[test]
fn a_non_finite_number_anywhere_in_an_experiment_file_is_named() {
    let exp4 = ecnp_core::registry::find("exp4").unwrap().builtin.unwrap();
    let text = exp4.replace("grad_clip = 1.0", "grad_clip = nan");
    assert_ne!(text, exp4, "the test must change the file");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "x.toml: train.by_norm.none.grad_clip = NaN: every number of an experiment file must be finite"
    );
    let text = exp4.replace("lr = 3e-4", "lr = inf");
    let err = ExperimentSpec::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "x.toml: train.by_norm.none.lr = inf: every number of an experiment file must be finite"
    );
    // Every shipped file converts for the check (a type it cannot walk would pass unchecked).
    for e in ecnp_core::registry::REGISTRY
        .iter()
        .filter(|e| matches!(e.engine, ecnp_core::registry::Engine::Vision))
    {
        let spec = load(e.id, None).unwrap();
        assert!(toml::Value::try_from(&spec).is_ok(), "{}", e.id);
    }
    let exp6 = crate::modular::load("exp6", None).unwrap();
    assert!(toml::Value::try_from(&exp6).is_ok());
}

#[test]
fn exp7_on_the_controls_borrows_their_models_and_keeps_its_result_key() {
    let controls = load("controls", None).unwrap();
    let borrower = load("exp7_controls", None).unwrap();
    assert_eq!(borrower.model, controls.model);
    assert_eq!(borrower.presets, controls.presets);
    // The controls' training, at the one seed this file sets.
    assert_eq!(borrower.train.seeds, [42]);
    let at_their_seeds = TrainGrid {
        seeds: controls.train.seeds.clone(),
        ..borrower.train.clone()
    };
    assert_eq!(at_their_seeds, controls.train);
    // The key of the result measured/ keeps at both presets (it hashes the spec as resolved, so a
    // borrowed section that differed in anything would change it).
    assert_eq!(spec_key(&borrower), "caf28ae61c7b67c0");
    // And Exp 7 itself, which borrows Exp 1's.
    let exp1 = load("exp1", None).unwrap();
    let exp7 = load("exp7", None).unwrap();
    assert_eq!(
        (&exp7.model, &exp7.train, &exp7.presets),
        (&exp1.model, &exp1.train, &exp1.presets)
    );
    assert_eq!(spec_key(&exp7), "17f995a744a57024");
    // Its models are the controls' seed-42 ones at every preset:
    // experiment_7_attacks_experiment_1s_own_models_at_boundary_0_only.
}

#[test]
fn a_borrowing_file_that_borrows_in_a_circle_or_by_a_non_id_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let write = |file: &str, text: &str| std::fs::write(dir.path().join(file), text).unwrap();
    let builtin = |id: &str| ecnp_core::registry::find(id).unwrap().builtin.unwrap();
    let borrowing = |from: &str| {
        builtin("exp7_controls").replace(
            "models_from = \"controls\"",
            &format!("models_from = {from}"),
        )
    };
    write("exp7_controls.toml", &borrowing("\"exp7_controls\""));
    let err = load("exp7_controls", Some(dir.path()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("borrows in a circle: exp7_controls → exp7_controls"),
        "{err}"
    );

    write("exp7_controls.toml", &borrowing("\"controls\""));
    write(
        "controls.toml",
        &format!("models_from = \"exp7_controls\"\n{}", builtin("controls")),
    );
    let err = load("exp7_controls", Some(dir.path()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("borrows in a circle: exp7_controls → controls → exp7_controls"),
        "{err}"
    );

    write("exp7_controls.toml", &borrowing("7"));
    let err = load("exp7_controls", Some(dir.path()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("models_from must be an experiment's id"),
        "{err}"
    );
    // The robot's experiment is not a vision grid to borrow models from.
    write("exp7_controls.toml", &borrowing("\"exp5\""));
    assert!(load("exp7_controls", Some(dir.path())).is_err());
}

#[test]
fn a_transformer_grid_names_its_shape_and_norms_and_is_refused_without_them() {
    let exp1 = ecnp_core::registry::find("exp1").unwrap().builtin.unwrap();
    let vit = exp1.replace(
        "[model]\narch = \"pipeline\"\ndepths = [2]\nd = 64",
        "[model]\narch = \"vit\"\nnorms = [\"pre_ln\", \"none\"]\n\n[model.vit]\npatch = 4\nwidth = 32\ndepth = 2\nheads = 2\nmlp_ratio = 2",
    );
    let r = ExperimentSpec::from_toml(&vit, "v.toml")
        .unwrap()
        .resolve(Preset::Smoke, "fp")
        .unwrap();
    // Two norms × three conditions × five seeds, each the transformer of that norm.
    assert_eq!(r.models.len(), 30);
    let norms: Vec<Norm> = r
        .models
        .iter()
        .map(|m| match m.config.arch {
            Arch::Vit(v) => {
                assert_eq!((v.width, v.depth, v.heads), (32, 2, 2));
                v.norm
            }
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(norms.iter().filter(|n| **n == Norm::PreLn).count(), 15);
    let err = |text: &str| {
        ExperimentSpec::from_toml(text, "v.toml")
            .unwrap_err()
            .to_string()
    };
    let no_shape = vit.replace(
        "[model.vit]\npatch = 4\nwidth = 32\ndepth = 2\nheads = 2\nmlp_ratio = 2",
        "",
    );
    assert!(
        err(&no_shape).contains("needs its shape in [model.vit]"),
        "{}",
        err(&no_shape)
    );
    let bn = vit.replace("norms = [\"pre_ln\", \"none\"]", "norms = [\"bn\"]");
    assert!(err(&bn).contains("norm is pre_ln or none"), "{}", err(&bn));
    let heads = vit.replace("heads = 2", "heads = 3");
    assert!(
        err(&heads).contains("width 32 must divide into 3 heads"),
        "{}",
        err(&heads)
    );
    // And a ResNet grid has no pre-LN.
    let exp4 = ecnp_core::registry::find("exp4").unwrap().builtin.unwrap();
    let resnet = exp4.replacen("norms = [\"bn\", \"none\"]", "norms = [\"pre_ln\"]", 1);
    assert_ne!(resnet, exp4);
    assert!(err(&resnet).contains("model.norms must list bn and/or none"));
}
