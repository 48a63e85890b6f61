//! Every result file kept in `measured/` reads under this build's schema and writes back byte for
//! byte: the typed rows ([`ResultRow`]'s enums) spell each name as the file did, so a result
//! rewritten by this build, and its CSV, are the file that was committed.

use std::path::{Path, PathBuf};

use ecnp_core::results::{AnyResult, ExperimentResult};

fn measured_results() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../measured");
    let mut files = vec![];
    for preset in std::fs::read_dir(&root).expect("measured/ is in the tree") {
        let results = preset.unwrap().path().join("results");
        let Ok(entries) = std::fs::read_dir(&results) else {
            continue;
        };
        files.extend(
            entries
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|x| x == "json")),
        );
    }
    files.sort();
    files
}

#[test]
fn every_vision_result_in_measured_round_trips_byte_for_byte() {
    let files = measured_results();
    let mut vision = 0;
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        let any =
            AnyResult::from_json(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let AnyResult::Vision(r) = any else { continue };
        vision += 1;
        // The writer is `serde_json::to_vec_pretty` (`ecnp_core::results::slot::ResultSlot::write`).
        let again = serde_json::to_vec_pretty(&r).unwrap();
        assert!(
            again == bytes,
            "{} does not write back as it was read",
            path.display()
        );
        let csv = path.with_extension("csv");
        if csv.exists() {
            assert_eq!(
                r.to_csv(),
                std::fs::read_to_string(&csv).unwrap(),
                "{}",
                csv.display()
            );
        }
    }
    // measured/quick and measured/paper hold 18 vision results between them today; fewer means
    // the walk lost its way, not that the files round-trip.
    assert!(
        vision >= 18,
        "only {vision} vision results found under measured/"
    );
}

#[test]
fn a_row_whose_names_disagree_is_refused_on_reading() {
    let file = |row: &str| {
        format!(
            r#"{{"experiment":"e","title":"t","table":"seeds","preset":"smoke","preset_changes":[],"seeds":[1],"epochs":1,"train_images":1,"test_images":1,"normalization":[[0,0,0],[1,1,1]],"device":"Cpu","threads":1,"rows":[{row}],"paper":[]}}"#
        )
    };
    let row = |arch: &str, condition: &str, reduction: &str, noise: &str, boundaries: &str| {
        format!(
            r#"{{"model_key":"k","arch":"{arch}","condition":"{condition}"{reduction},"seed":1,"noise":"{noise}","sigma":0.1,"boundaries":"{boundaries}","accuracy":1,"clean_accuracy":1,"retained":100}}"#
        )
    };
    let read = |r: String| {
        serde_json::from_str::<ExperimentResult>(&file(&r))
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    // Each family reads its own names.
    assert!(
        read(row(
            "pipeline",
            "penalty_sum",
            r#","penalty_reduction":"batch_sum""#,
            "gaussian",
            "first"
        ))
        .is_ok()
    );
    assert!(read(row("downstream", "seam_batchnorm", "", "gain", "seam")).is_ok());
    assert!(read(row("torchscript", "off", "", "pgd", "seam")).is_ok());
    // A name from another family, or spellings that disagree, are not rows this build wrote.
    for (bad, why) in [
        (
            row("pipeline", "seam_batchnorm", "", "gaussian", "first"),
            "unknown condition",
        ),
        (
            row("downstream", "baseline", "", "gain", "seam"),
            "unknown seam condition",
        ),
        (
            row("pipeline", "baseline", "", "gain", "first"),
            "unknown noise kind",
        ),
        (
            row("pipeline", "baseline", "", "gaussian", "seam"),
            "unknown boundaries 'seam' (expected one of: first, every)",
        ),
        (
            row("downstream", "none", "", "gain", "first"),
            "for a row at a seam",
        ),
        (
            row(
                "pipeline",
                "penalty",
                r#","penalty_reduction":"batch_sum""#,
                "gaussian",
                "first",
            ),
            "is not one condition",
        ),
        (
            row(
                "pipeline",
                "baseline",
                r#","penalty_reduction":"batch_mean""#,
                "gaussian",
                "first",
            ),
            "is not one condition",
        ),
        (
            row("mlp", "baseline", "", "gaussian", "first"),
            "unknown architecture 'mlp'",
        ),
    ] {
        let err = read(bad.clone()).expect_err(&bad);
        assert!(
            err.contains(why) && err.contains("row of model k"),
            "{bad}: {err}"
        );
    }
}
