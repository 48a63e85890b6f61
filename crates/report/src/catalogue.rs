//! What `ecnp tables` and the report show, above the table builders, the claims and the theory:
//! each experiment's own tables, the comparisons across results, the reproduction summary and the
//! claims.

use crate::table::Table;
use crate::tables::{
    comparison_tables, coverage_table, perception_table, robot_runs_table, robot_table,
    robot_workspace_table, tables_for,
};
use ecnp_core::results::AnyResult;

/// The name `ecnp tables --only` takes for the tables built across results.
pub const COMPARISONS: &str = "comparisons";

/// The tables of `runs` that `only` selects (every one when None): each selected experiment's own
/// at its most faithful preset, then, when `only` is None or names them, the comparisons across
/// results ([`COMPARISONS`]) and the claims ([`CLAIMS`]: one table when the runs hold one preset;
/// with several, the claims side by side, then each preset's own table).
pub fn selected_tables(runs: &crate::runs::Runs, only: Option<&[String]>) -> Vec<Table> {
    let wants = |id: &str| only.is_none_or(|o| o.iter().any(|x| x == id));
    let mut v: Vec<_> = runs
        .best()
        .values()
        .filter(|r| wants(r.id()))
        .flat_map(tables_of)
        .collect();
    if wants(COMPARISONS) {
        v.extend(comparison_tables(runs));
    }
    if wants(CLAIMS) {
        let file = crate::claims::ClaimsFile::builtin();
        // The reproduction summary heads the claims.
        v.push(crate::summary::table(&file, runs));
        v.extend(crate::claims::claims_tables(&file, runs));
    }
    v
}

/// The name `ecnp tables --only` takes for the claims table (judged on every result).
pub const CLAIMS: &str = "claims";

/// The tables of a result of any kind.
pub fn tables_of(r: &AnyResult) -> Vec<Table> {
    match r {
        AnyResult::Vision(v) => tables_for(v),
        // A workspace grid has several conservation cells a noise: one table with them all.
        AnyResult::Robot(r) if r.workspace.is_some() => {
            let coverage = r
                .workspace
                .as_ref()
                .and_then(|w| w.coverage.as_ref())
                .map(coverage_table);
            std::iter::once(robot_workspace_table(r))
                .chain((!r.perception.is_empty()).then(|| perception_table(r)))
                .chain(coverage)
                .collect()
        }
        AnyResult::Robot(r) if !r.perception.is_empty() => {
            vec![robot_table(r), robot_runs_table(r), perception_table(r)]
        }
        AnyResult::Robot(r) => vec![robot_table(r), robot_runs_table(r)],
        AnyResult::Theory(t) => crate::theory::tables(t),
        AnyResult::Tolerance(t) => crate::tolerance::tables(t),
    }
}
