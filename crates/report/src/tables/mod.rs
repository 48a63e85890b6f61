//! The paper's tables from result files, ours beside the paper's.
//!
//! * `seeds` (Table 2): retained % per σ and condition, mean ± std over seeds, Welch's p for
//!   conservation vs baseline;
//! * `depth` (Table 3): retained % by depth at σ = 0.1 and 0.2, plus the whole depth × σ grid;
//! * `noise` (Table 4): retained % by noise type at σ = 0.2 with the advantage, plus the whole grid.
//!
//! One file per family: [`cells`] (rows grouped into cells, shared helpers), [`vision`] (the grid
//! experiments), [`feature_scale`] (a ResNet's raw-σ retention from its clean RMS), [`like_for_like`] (the budget on
//! three references), [`attack`] (Experiment 7's sanity checks), [`seam`] (Experiment 6, `ecnp seam
//! eval`), [`robot`] (Experiment 5), [`compare`] (tables across results). This module picks the
//! tables of one result.

pub mod attack;
pub mod cells;
pub mod compare;
pub mod feature_scale;
pub mod like_for_like;
pub mod robot;
pub mod seam;
pub mod vision;

use ecnp_core::results::{ExperimentResult, TableKind};

pub use cells::{CellKey, by_cell, notes, paper_for, sigma_key};
pub(crate) use cells::{distinct, distinct_sorted, distinct_values};
pub use compare::{compare_table, comparison_tables, parameters_table};
pub use robot::{
    coverage_table, perception_table, robot_attempts_table, robot_runs_table, robot_table,
    robot_workspace_table, workspace_advice,
};
pub use seam::{seam_eval_tables, seam_tables};
pub use vision::*;

use crate::table::Table;

/// The tables of a result, by its layout: the paper's table first, then the full grid (and, for
/// SNR-matched cells, the σ multipliers they used).
pub fn tables_for(result: &ExperimentResult) -> Vec<Table> {
    match result.table {
        TableKind::Seam => return seam_tables(result),
        TableKind::SeamEval => return seam_eval_tables(result),
        _ => {}
    }
    let main = match result.table {
        TableKind::Seeds | TableKind::E0 => {
            // One table per σ mode (raw, SNR-matched).
            let mut v = vec![];
            for snr in distinct(&result.rows, |r| r.snr_matched) {
                let mut part = result.clone();
                part.rows.retain(|r| r.snr_matched == snr);
                v.push(seeds_table(&part));
            }
            v
        }
        TableKind::Depth => vec![depth_table(result, &[0.1, 0.2])],
        TableKind::Noise => vec![noise_table(result, 0.2)],
        TableKind::Resnet => resnet_tables(result),
        TableKind::Width => width_tables(result, &[0.2, 0.5]),
        TableKind::Seam | TableKind::SeamEval => unreachable!("returned above"),
    };
    let mut v: Vec<Table> = snr_focus_tables(result, 0.2);
    v.extend(main);
    v.push(grid_table(result));
    v.extend(attack::attack_checks_table(result));
    v.extend(draws_table(result));
    v.extend(snr_scale_table(result));
    v.extend(like_for_like::like_for_like_table(result));
    v.extend(like_for_like::mean_share_table(result));
    if matches!(result.table, TableKind::Resnet | TableKind::Width) {
        v.extend(feature_scale::feature_scale_table(result));
        v.extend(feature_scale::full_width_table(result));
    }
    v
}
