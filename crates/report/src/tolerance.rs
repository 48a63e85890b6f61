//! The controller's tolerance map and its predictions of Experiment 5 (`ecnp robot tolerance`) as
//! tables: the map (one mark per fixed perception offset), and each Exp 5 cell predicted beside
//! what was measured and what the paper reports.

use ecnp_core::position::{PositionNoiseKind, SeamMode};
use ecnp_core::tolerance::{Axis, ToleranceResult};

use crate::table::Table;

/// The measured offsets, ascending (every axis has the same).
fn offsets(r: &ToleranceResult) -> Vec<f64> {
    let first = r.points.first().map(|p| (p.axis, p.seam, p.max_attempts));
    let mut v: Vec<f64> = r
        .points
        .iter()
        .filter(|p| Some((p.axis, p.seam, p.max_attempts)) == first)
        .map(|p| p.offset)
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

/// The map: per axis, seam and attempt setting, `#` for a verified grasp at the offset, `.` for
/// none.
pub fn map_table(r: &ToleranceResult) -> Table {
    let offs = offsets(r);
    let mut header = vec!["axis".to_string(), "seam".into(), "attempts".into()];
    header.extend(offs.iter().map(|o| format!("{:+.1}", o * 100.0)));
    let mut settings: Vec<usize> = r.points.iter().map(|p| p.max_attempts).collect();
    settings.sort_unstable();
    settings.dedup();
    let mut rows = vec![];
    for &a in &settings {
        for seam in SeamMode::ALL {
            for axis in Axis::ALL {
                let mut line = vec![
                    axis.name().to_string(),
                    seam.name().to_string(),
                    a.to_string(),
                ];
                line.extend(offs.iter().map(|o| {
                    let p = r.points.iter().find(|p| {
                        p.axis == axis && p.seam == seam && p.max_attempts == a && p.offset == *o
                    });
                    p.map_or("?", |p| if p.success { "#" } else { "." })
                        .to_string()
                }));
                rows.push(line);
            }
        }
    }
    Table {
        title: "Experiment 5: the controller's tolerance — verified grasp (#) or not (.) for a fixed perception offset (cm)".into(),
        notes: vec![
            format!(
                "offsets along x, y, z and the clean position's radial direction, from p_clean = ({:.3}, {:.3}, {:.3}) m; conservation's E0 = {}",
                r.p_clean[0],
                r.p_clean[1],
                r.p_clean[2],
                crate::table::significant(r.e0, 6)
            ),
            "one trial per point: a trial with a fixed offset is deterministic (the offset is reported again at every re-perception); bit-identical on every machine".into(),
        ],
        header,
        rows,
    }
}

/// Each Exp 5 cell as the separable model of the map predicts it, beside the measured successes,
/// the paper's, and the first attempts alone (predicted and from the trial log).
pub fn prediction_table(r: &ToleranceResult) -> Table {
    let header = [
        "noise",
        "σ (m)",
        "seam",
        "predicted",
        "measured",
        "paper",
        "first attempt, predicted",
        "first attempt, measured",
    ]
    .map(String::from)
    .to_vec();
    let count = |c: Option<(u64, u64)>| c.map_or("–".to_string(), |(a, b)| format!("{a}/{b}"));
    let rows = r
        .predictions
        .iter()
        .map(|p| {
            let n = p.measured.map_or(90, |m| m.1);
            vec![
                p.noise.name().to_string(),
                format!("{}", p.sigma),
                p.seam.name().to_string(),
                format!("{:.1}/{n}", p.predicted * n as f64),
                count(p.measured),
                count(p.paper),
                format!("{:.1}/{n}", p.predicted_first * n as f64),
                count(p.measured_first),
            ]
        })
        .collect();
    Table {
        title: "Experiment 5 predicted from the tolerance map, beside the measured and the paper's successes".into(),
        notes: vec![format!(
            "separable model S(d) = S_x(d_x)·S_y(d_y)·S_z(d_z) of the off seam's maps at the target the controller receives; {} Monte Carlo draws a cell; {} grasp attempts a trial (Gaussian noise is drawn afresh at each)",
            r.draws, r.max_attempts
        )],
        header,
        rows,
    }
}

/// The contiguous range of offsets around zero that `seam` turns into a verified grasp along
/// `axis` with one attempt, m, and whether each end reaches the map's edge.
pub fn tolerated(
    r: &ToleranceResult,
    axis: Axis,
    seam: SeamMode,
) -> Option<((f64, bool), (f64, bool))> {
    let offs = offsets(r);
    let ok = |o: f64| {
        r.points.iter().any(|p| {
            p.axis == axis && p.seam == seam && p.max_attempts == 1 && p.offset == o && p.success
        })
    };
    let zero = offs.iter().position(|o| *o == 0.0)?;
    if !ok(0.0) {
        return None;
    }
    let lo = (0..=zero).rev().take_while(|&i| ok(offs[i])).last()?;
    let hi = (zero..offs.len()).take_while(|&i| ok(offs[i])).last()?;
    Some(((offs[lo], lo == 0), (offs[hi], hi == offs.len() - 1)))
}

/// The finding in one paragraph, computed from the map: how far the controller tolerates an error
/// along each axis, and where conservation moves an error.
pub fn finding(r: &ToleranceResult) -> String {
    let range = |axis, seam| match tolerated(r, axis, seam) {
        Some(((lo, lo_edge), (hi, hi_edge))) => {
            format!(
                "{}{:+.1} to {}{:+.1} cm",
                if lo_edge { "beyond " } else { "" },
                lo * 100.0,
                if hi_edge { "beyond " } else { "" },
                hi * 100.0
            )
        }
        None => "not even at zero".into(),
    };
    // How much of a pure z error is radial at the clean position (cosine of the angle between them).
    let radial_z = r.p_clean[2] / r.p_clean.iter().map(|v| v * v).sum::<f64>().sqrt();
    let off_total = |noise: PositionNoiseKind, paper: bool| -> Option<(u64, u64)> {
        let cells: Vec<(u64, u64)> = r
            .predictions
            .iter()
            .filter(|p| p.noise == noise && p.seam == SeamMode::Off)
            .filter_map(|p| if paper { p.paper } else { p.measured })
            .collect();
        (!cells.is_empty()).then(|| cells.iter().fold((0, 0), |a, c| (a.0 + c.0, a.1 + c.1)))
    };
    let compare = match (
        off_total(PositionNoiseKind::Gaussian, false),
        off_total(PositionNoiseKind::Gaussian, true),
        off_total(PositionNoiseKind::DepthDrift, false),
        off_total(PositionNoiseKind::DepthDrift, true),
    ) {
        (Some(g), Some(gp), Some(d), Some(dp)) => format!(
            " Without the seam, the paper's controller succeeds in {}/{} Gaussian trials against our {}/{}, and in {}/{} depth-drift trials against our {}/{}: \
             consistent with a controller more tolerant sideways and less tolerant downward than ours, which is where a depth-drift advantage of conservation \
             comes from.",
            gp.0, gp.1, g.0, g.1, dp.0, dp.1, d.0, d.1
        ),
        _ => String::new(),
    };
    format!(
        "Conservation helps at a 3-D seam only where the downstream module is intolerant of what the seam removes. Measured with fixed perception offsets, this controller \
         turns an error into a verified grasp along x from {}, along y only from {}, along z from {} (a target too low is clamped to \
         the table and still catches the cube; one too high is not), and along the clean position's radial direction from {}; with the conservation seam the radial \
         range is {}: the seam undoes a radial error exactly. A pure depth error is {:.0} % radial at this clean position, so conservation turns most of it into a \
         smaller error that this controller tolerates, but only the upward half of depth errors fails without it; the y part of a Gaussian or bias error, which \
         conservation leaves almost as it is, decides those cells.{compare}",
        range(Axis::X, SeamMode::Off),
        range(Axis::Y, SeamMode::Off),
        range(Axis::Z, SeamMode::Off),
        range(Axis::Radial, SeamMode::Off),
        range(Axis::Radial, SeamMode::Conservation),
        100.0 * radial_z,
    )
}

/// Both tables.
pub fn tables(r: &ToleranceResult) -> Vec<Table> {
    vec![map_table(r), prediction_table(r)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::tolerance::{MapPoint, Prediction};

    #[test]
    fn the_map_and_the_predictions_as_tables() {
        let point = |axis, offset: f64, seam, success| MapPoint {
            axis,
            offset,
            seam,
            max_attempts: 1,
            success,
            attempts: 1,
            target_offset: [0.0; 3],
        };
        let mut points = vec![];
        for axis in Axis::ALL {
            for seam in SeamMode::ALL {
                points.extend([
                    point(axis, -0.01, seam, true),
                    point(axis, 0.0, seam, true),
                    point(axis, 0.01, seam, axis != Axis::Y),
                ]);
            }
        }
        let r = ToleranceResult {
            points,
            draws: 100,
            predictions: vec![Prediction {
                noise: PositionNoiseKind::DepthDrift,
                sigma: 0.02,
                seam: SeamMode::Off,
                predicted: 0.5,
                predicted_first: 0.4,
                measured: Some((44, 90)),
                measured_first: Some((40, 90)),
                paper: Some((66, 90)),
            }],
            ..ToleranceResult::new("quick", [0.5, 0.0, 0.42], 0.4264, 1)
        };
        assert_eq!(
            tolerated(&r, Axis::Y, SeamMode::Off),
            Some(((-0.01, true), (0.0, false)))
        );
        assert!(
            finding(&r).contains("along y only from beyond -1.0 to +0.0 cm"),
            "{}",
            finding(&r)
        );
        let m = map_table(&r);
        assert_eq!(
            m.header,
            ["axis", "seam", "attempts", "-1.0", "+0.0", "+1.0"]
        );
        assert_eq!(m.rows[1], ["y", "off", "1", "#", "#", "."]);
        assert_eq!(m.rows.len(), 8);
        let p = prediction_table(&r);
        assert_eq!(
            p.rows[0],
            [
                "depth_drift",
                "0.02",
                "off",
                "45.0/90",
                "44/90",
                "66/90",
                "36.0/90",
                "40/90"
            ]
        );
    }
}
