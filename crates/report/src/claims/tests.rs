//! The claims' tests: the rule on inputs whose answer is known, the shipped file, the proxies (kept apart so that mod.rs reads top to bottom).

use super::*;
use crate::fixtures::{result, row};
use ecnp_core::results::{ResultRow, RobotCell, RobotPaperPoint, RowCondition};
use ecnp_core::stats::{Component, Interval, sample_std};

fn rule() -> Rule {
    ClaimsFile::builtin().rule
}

fn find<'a>(claims: &'a [Claim], text: &str) -> &'a Claim {
    claims
        .iter()
        .find(|c| c.text.starts_with(text))
        .unwrap_or_else(|| panic!("no claim {text}"))
}

fn exp(id: &str, rows: Vec<ResultRow>) -> (String, AnyResult) {
    let mut r = result(rows);
    r.experiment = id.into();
    r.paper = registry_points(id).0;
    (id.into(), AnyResult::Vision(r))
}

/// A 95% interval `[lo, hi]` and its 90% twin about the same centre (normal quantiles: the rule
/// takes the intervals as given, their df does not enter it).
fn iv(lo: f64, hi: f64) -> (Interval, Interval) {
    let (c, h) = ((lo + hi) / 2.0, (hi - lo) / 2.0 * 1.644854 / 1.959964);
    (
        Interval {
            lo,
            hi,
            df: f64::INFINITY,
        },
        Interval {
            lo: c - h,
            hi: c + h,
            df: f64::INFINITY,
        },
    )
}

fn judged(
    says: PaperSays,
    ours: f64,
    o: (f64, f64),
    paper: Option<f64>,
    d: Option<(f64, f64)>,
    margin: f64,
) -> Verdict {
    let ((ours95, ours90), d) = (iv(o.0, o.1), d.map(|d| iv(d.0, d.1)));
    judge(&Judgement {
        says,
        ours,
        ours95,
        ours90,
        paper,
        d95: d.map(|x| x.0),
        d90: d.map(|x| x.1),
        margin,
        significance: None,
    })
}

#[test]
fn the_rule_on_constructed_intervals() {
    use PaperSays::*;
    // A level, margin 4: shown equivalent (the difference's 90% interval within ±4), shown
    // different (its 95% interval wholly below or above zero), else underpowered.
    assert_eq!(
        judged(
            Level,
            76.5,
            (76.1, 76.8),
            Some(77.4),
            Some((-2.16, 0.28)),
            4.0
        ),
        Verdict::Reproduced
    );
    // A true 2 pp offset, resolved: within the margin it exists to absorb (v2: weaker).
    assert_eq!(
        judged(
            Level,
            91.0,
            (90.5, 91.5),
            Some(93.3),
            Some((-3.0, -1.6)),
            4.0
        ),
        Verdict::Reproduced
    );
    assert_eq!(
        judged(
            Level,
            60.0,
            (58.0, 62.0),
            Some(77.4),
            Some((-19.6, -15.2)),
            4.0
        ),
        Verdict::Weaker
    );
    assert_eq!(
        judged(
            Level,
            91.4,
            (90.2, 92.6),
            Some(77.4),
            Some((12.5, 15.5)),
            4.0
        ),
        Verdict::Stronger
    );
    // Beyond the margin but not shown different: a smoke model's one seed (75.0 % [44.4, 105.6]
    // against 93.3 %) is underpowered, never "reproduced".
    assert_eq!(
        judged(
            Level,
            75.0,
            (44.4, 105.6),
            Some(93.3),
            Some((-49.0, 12.4)),
            4.0
        ),
        Verdict::Underpowered
    );
    assert_eq!(
        judged(Level, 15.6, (14.6, 16.5), Some(11.0), Some((3.6, 5.5)), 4.0),
        Verdict::Stronger
    );
    // An effect: significant with the paper's sign and shown equivalent; short of, beyond.
    assert_eq!(
        judged(
            Effect,
            41.9,
            (41.2, 42.7),
            Some(42.3),
            Some((-2.0, 1.2)),
            10.6
        ),
        Verdict::Reproduced
    );
    assert_eq!(
        judged(
            Effect,
            20.0,
            (15.0, 25.0),
            Some(42.3),
            Some((-28.0, -16.6)),
            10.6
        ),
        Verdict::Weaker
    );
    assert_eq!(
        judged(
            Effect,
            60.0,
            (55.0, 65.0),
            Some(42.3),
            Some((11.0, 24.4)),
            10.6
        ),
        Verdict::Stronger
    );
    // Exp 5 without the clamp: +8.5 pp [1.6, 15.4] against +18.9, ours − paper at 90 % [−19.3,
    // −1.5]: significant and not shown different, but not shown equivalent either (v2 said
    // reproduced): underpowered.
    assert_eq!(
        judged(
            Effect,
            8.5,
            (1.6, 15.4),
            Some(18.9),
            Some((-21.0, 0.2)),
            5.0
        ),
        Verdict::Underpowered
    );
    // A negative effect: "weaker" is nearer zero, i.e. ours − paper above zero.
    assert_eq!(
        judged(
            Effect,
            -1.5,
            (-2.5, -0.5),
            Some(-4.2),
            Some((1.0, 4.4)),
            4.0
        ),
        Verdict::Weaker
    );
    assert_eq!(
        judged(
            Effect,
            -4.1,
            (-4.9, -3.3),
            Some(-4.2),
            Some((-1.7, 1.9)),
            4.0
        ),
        Verdict::Reproduced
    );
    // The answer no: significant with the opposite sign; not significant and shown short.
    assert_eq!(
        judged(
            Effect,
            -9.0,
            (-12.0, -6.0),
            Some(4.8),
            Some((-17.0, -10.6)),
            4.0
        ),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(Effect, -0.4, (-2.4, 1.6), Some(-4.2), Some((1.2, 6.4)), 4.0),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(Effect, 0.5, (-1.0, 2.0), Some(4.8), Some((-9.0, -0.4)), 4.0),
        Verdict::NotReproduced
    );
    // Too few seeds: holds zero and the paper's value (v2 called the second inconclusive).
    assert_eq!(
        judged(Effect, 2.0, (-3.0, 7.0), Some(4.8), Some((-8.0, 2.4)), 4.0),
        Verdict::Underpowered
    );
    assert_eq!(
        judged(Effect, 0.5, (-1.0, 2.0), Some(4.8), Some((-9.0, 1.0)), 4.0),
        Verdict::Underpowered
    );
    // A named significance must hold as well: equivalent at p = 0.01 against the paper's p < 0.001.
    let ((o95, o90), (d95, d90)) = (iv(41.2, 42.7), iv(-2.0, 1.2));
    let j = |p: f64| Judgement {
        says: Significant,
        ours: 41.9,
        ours95: o95,
        ours90: o90,
        paper: Some(42.3),
        d95: Some(d95),
        d90: Some(d90),
        margin: 10.6,
        significance: Some((p, 0.001)),
    };
    assert_eq!(
        (judge(&j(1e-6)), judge(&j(0.01))),
        (Verdict::Reproduced, Verdict::Underpowered)
    );
    // No effect, margin 2.4: equivalent to zero (its own 90 % interval within ±2.4); shown
    // different from zero; neither.
    assert_eq!(
        judged(NoEffect, 0.5, (-1.0, 2.0), None, None, 2.4),
        Verdict::Reproduced
    );
    assert_eq!(
        judged(NoEffect, 9.0, (6.0, 12.0), None, None, 2.4),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(NoEffect, 1.5, (0.2, 2.8), None, None, 2.4),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(NoEffect, 0.0, (-3.0, 3.0), None, None, 2.4),
        Verdict::Underpowered
    );
    // The margin is the claim's own: the same interval within a 5 pp margin is reproduced.
    assert_eq!(
        judged(NoEffect, 0.0, (-3.0, 3.0), None, None, 5.0),
        Verdict::Reproduced
    );
    // A positive difference in words, margin 2: above zero; below it, or shown too small to
    // matter; neither.
    assert_eq!(
        judged(Positive, 12.0, (4.0, 20.0), None, None, 2.0),
        Verdict::Reproduced
    );
    assert_eq!(
        judged(Positive, -6.0, (-9.0, -3.0), None, None, 2.0),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(Positive, 0.5, (-1.0, 1.5), None, None, 2.0),
        Verdict::NotReproduced
    );
    assert_eq!(
        judged(Positive, 4.0, (-3.0, 11.0), None, None, 2.0),
        Verdict::Underpowered
    );
    assert_eq!(
        judged(Positive, 1.0, (-0.5, 2.5), None, None, 2.0),
        Verdict::Underpowered
    );
}

#[test]
fn an_underpowered_claim_says_how_many_seeds_would_decide_it() {
    // A level over one seed with a per-seed sd of 3 pp, exactly the paper's (taken as exact):
    // equivalence within ±4 needs t₀.₉₅(n − 1)·3/√n ≤ 4, first at n = 4 (2.353·1.5 = 3.53; at 3,
    // 2.920·1.732 = 5.06).
    let exact = Side {
        value: 77.0,
        components: vec![],
        how: String::new(),
        reported_sd: None,
    };
    let reps = Replicates {
        per_one: 9.0,
        now: 1,
        df_per: DfRule::Level,
        unit: "seeds",
    };
    assert_eq!(
        verdict::replicates_to_decide(PaperSays::Level, 77.0, reps, Some(&exact), 4.0, None, 200),
        Some(4)
    );
    // The paper's own spread alone (sd 3 over 4 df: t₀.₉₅ · 3 = 6.4 > 4) keeps it open whatever we add.
    let wide = Side {
        components: vec![Component {
            variance: 9.0,
            df: 4.0,
        }],
        ..exact.clone()
    };
    assert_eq!(
        verdict::replicates_to_decide(PaperSays::Level, 77.0, reps, Some(&wide), 4.0, None, 200),
        None
    );
    // An effect 3 pp short of the paper's with a 1 pp margin cannot be shown equivalent; more
    // seeds decide it the other way, weaker.
    let paper = Side {
        value: 20.0,
        ..exact
    };
    let n = verdict::replicates_to_decide(
        PaperSays::Effect,
        17.0,
        Replicates {
            per_one: 50.0,
            now: 2,
            df_per: DfRule::Difference,
            unit: "seeds",
        },
        Some(&paper),
        1.0,
        None,
        200,
    )
    .unwrap();
    let own = Side {
        value: 17.0,
        components: vec![Component {
            variance: 50.0 / n as f64,
            df: DfRule::Difference.at_for_tests(n),
        }],
        how: String::new(),
        reported_sd: None,
    };
    assert_eq!(
        judge(&verdict::judgement(PaperSays::Effect, &own, Some(&paper), 1.0, None, None).unwrap()),
        Verdict::Weaker
    );
}

/// Exp 1 rows at σ = 0.2 (and clean): `values` per seed for `condition`.
fn exp1_rows(condition: &str, values: &[f64]) -> Vec<ResultRow> {
    values
        .iter()
        .enumerate()
        .flat_map(|(i, v)| {
            [
                row(condition, i as u64 + 1, 0.0, 100.0),
                row(condition, i as u64 + 1, 0.2, *v),
            ]
        })
        .collect()
}

#[test]
fn a_level_is_judged_against_the_papers_spread_too() {
    // Five seeds of mean 76.46, sd 0.28 (ours at the paper preset) against the paper's
    // 77.4 ± 1.0 over 5 seeds: the old rule (the paper's value as an exact number) called it
    // weaker; with both spreads, Welch gives −0.94 [−2.16, +0.28] (tests/golden in core):
    // reproduced.
    // [−2, −1, 0, 1, 2]·step has sample sd step·√2.5.
    let step = 0.28 / 2.5f64.sqrt();
    let values: Vec<f64> = [-2.0, -1.0, 0.0, 1.0, 2.0]
        .iter()
        .map(|k| 76.46 + k * step)
        .collect();
    assert!((sample_std(&values).unwrap() - 0.28).abs() < 1e-9);
    let results: BTreeMap<_, _> = [exp("exp1", exp1_rows("conservation", &values))].into();
    let c = find(
        &claims(&ClaimsFile::builtin(), &results),
        "Exp 1: conservation retains",
    )
    .clone();
    assert_eq!(
        (c.verdict, c.versus.as_str()),
        (
            Verdict::Reproduced,
            "-0.9 pp, 90% [-1.9, 0.0], 95% [-2.2, 0.3]"
        )
    );
    assert_eq!(c.margin, "±4.0 pp");
    assert!(
        c.method
            .contains("ours: t over n = 5 seeds; paper: ±1.0 over 5 seeds (sample SD)"),
        "{}",
        c.method
    );
    assert_eq!(c.power, "±0.3 pp");
    // The same mean 3 pp lower is weaker: the rule can still say no.
    let low: Vec<f64> = values.iter().map(|v| v - 3.0).collect();
    let results: BTreeMap<_, _> = [exp("exp1", exp1_rows("conservation", &low))].into();
    assert_eq!(
        find(
            &claims(&ClaimsFile::builtin(), &results),
            "Exp 1: conservation retains"
        )
        .verdict,
        Verdict::Weaker
    );
}

#[test]
fn a_one_seed_paper_value_carries_table_2s_spread_and_a_drawn_cell_the_draws() {
    // Exp 3, one seed each side, systematic bias at σ = 0.2, measured over 30 draws: ours the
    // mean over draws; the paper's one draw carries our draws' sd, and its one seed Table 2's
    // sd for each condition at σ = 0.2 (conservation 1.0, baseline 1.1).
    let sel = |c: &str, v: f64, draws: Option<(f64, f64)>| ResultRow {
        noise: crate::fixtures::noise("systematic_bias"),
        depth: Some(3),
        draws: draws.map(|(mean, sd)| ecnp_core::results::Draws {
            count: 30,
            mean,
            sd,
        }),
        ..row(c, 42, 0.2, v)
    };
    let e3 = exp(
        "exp3",
        vec![
            sel("conservation", 70.0, Some((75.0, 4.0))),
            sel("baseline", 40.0, Some((38.0, 8.0))),
        ],
    );
    let e1 = exp(
        "exp1",
        [
            exp1_rows("baseline", &[34.0, 35.0, 36.0, 34.5, 35.5]),
            exp1_rows("conservation", &[76.0, 77.0, 78.0, 76.5, 77.5]),
        ]
        .concat(),
    );
    let results: BTreeMap<_, _> = [e3, e1].into();
    let c = find(
        &claims(&ClaimsFile::builtin(), &results),
        "Exp 3: conservation − baseline on systematic",
    )
    .clone();
    // Ours: the draws' means, 75 − 38 = +37.0 (draw 0 alone would say +30.0).
    assert!(c.ours.starts_with("+37.0 pp ["), "{}", c.ours);
    assert!(
        c.method.contains("the mean over 30 bias draws"),
        "{}",
        c.method
    );
    assert!(
        c.method
            .contains("Table 2's sd at σ = 0.2 for conservation (1.0) as proxy")
            && c.method.contains("one bias draw: our 30 draws' sd"),
        "{}",
        c.method
    );
    // ours − paper = 37.0 − 45.1 = −8.1, within the spread of one seed and one draw of each cell
    // on the paper's side (conservation's sd 4, the baseline's 8: each its own): not weaker, as one
    // exact paper number would have made it; nor shown within the margin (max(4, ¼·45.1) = 11.3):
    // underpowered, with the seeds that would decide it.
    assert!(c.versus.starts_with("-8.1 pp, 90% ["), "{}", c.versus);
    assert!(
        c.method.contains("our 30 draws' sd (4.0)") && c.method.contains("our 30 draws' sd (8.0)"),
        "{}",
        c.method
    );
    assert_eq!(
        (c.verdict, c.margin.as_str()),
        (Verdict::Underpowered, "±11.3 pp"),
        "{c:?}"
    );
    assert!(
        c.decide.ends_with("seeds (now 1)") || c.decide.starts_with("not by more seeds"),
        "{}",
        c.decide
    );
}

#[test]
fn every_level_and_claim_in_words_has_its_own_margin_and_reason() {
    let file = ClaimsFile::builtin();
    for c in &file.claim {
        let needs = matches!(
            c.paper_says,
            PaperSays::NoEffect | PaperSays::Positive | PaperSays::Level
        );
        assert_eq!(c.margin.is_some(), needs, "{}", c.text);
        assert!(
            c.margin_reason.as_ref().is_none_or(|r| r.len() > 20),
            "{}",
            c.text
        );
    }
    // The no-effect margins are below the smallest effect the paper calls real (+4.8 pp).
    assert!(
        file.claim
            .iter()
            .filter(|c| c.paper_says == PaperSays::NoEffect && !c.text.starts_with("Exp 5"))
            .all(|c| c.margin.unwrap() < 4.8)
    );
    // A margin without its reason, a level without a margin, or a margin on an effect, is refused
    // by the file's check.
    let level_without = BUILTIN.replacen("margin = 4.0\n", "", 1);
    assert!(
        ClaimsFile::from_toml(&level_without, "c.toml")
            .unwrap_err()
            .contains("a level, a claim of no effect")
    );
    // An effect takes the rule's margin, max(4, ¼·|paper|), unless it states its own.
    let on_effect = BUILTIN.replacen(
        "paper_says = \"significant\"\n",
        "paper_says = \"significant\"\nmargin = 1.0\nmargin_reason = \"an effect's own margin, stated with its reason\"\n",
        1,
    );
    let own = ClaimsFile::from_toml(&on_effect, "c.toml").unwrap();
    let c = own
        .claim
        .iter()
        .find(|c| c.paper_says == PaperSays::Significant)
        .unwrap();
    assert_eq!(own.rule.margin_of(c, Some(42.3)).unwrap().0, 1.0);
    let shipped = file
        .claim
        .iter()
        .find(|c| c.paper_says == PaperSays::Significant)
        .unwrap();
    assert_eq!(
        file.rule.margin_of(shipped, Some(42.3)).unwrap().0,
        0.25 * 42.3
    );
    assert_eq!(
        file.rule.margin_of(shipped, Some(4.8)).unwrap().0,
        4.0,
        "never below the floor"
    );
    let without = on_effect.replacen(
        "margin_reason = \"an effect's own margin, stated with its reason\"\n",
        "",
        1,
    );
    assert!(
        ClaimsFile::from_toml(&without, "c.toml")
            .unwrap_err()
            .contains("an effect may state both")
    );
    let no_reason = BUILTIN.replacen(
        "margin_reason = \"half the smallest",
        "# margin_reason = \"half the smallest",
        1,
    );
    assert!(
        ClaimsFile::from_toml(&no_reason, "c.toml")
            .unwrap_err()
            .contains("needs `margin` (pp, > 0) and a one-line")
    );
}

#[test]
fn experiment_6_claims_are_judged_by_direction_and_can_fail() {
    // The shipped beyond-the-paper claims, on constructed Exp 6 results: a clear advantage of
    // the training-free seam (reproduced), none at all (not reproduced: within the margin).
    let file = ClaimsFile::builtin();
    assert!(file.claim.iter().filter(|c| c.beyond).all(|c| {
        [
            "exp6",
            "exp5_camera",
            "exp5_workspace",
            "exp5_workspace_camera",
            "controls",
        ]
        .contains(&c.experiment.as_str())
            || c.experiment.starts_with("exp7")
            || c.experiment.starts_with("exp8")
    }));
    let beyond: Vec<ClaimSpec> = file
        .claim
        .iter()
        .filter(|c| c.beyond && c.experiment == "exp6")
        .cloned()
        .collect();
    assert!(beyond.len() >= 8);
    let exp6 = |gap: f64| {
        let mut rows = vec![];
        for (i, seed) in [1u64, 2, 3].into_iter().enumerate() {
            for (cond, base) in [("conservation_inference", 60.0 + gap), ("none", 60.0)] {
                // Seed-to-seed spread 0.1 pp: narrow enough to rule in or out a 2 pp margin.
                let mut x = row("baseline", seed, 4.0, base + 0.1 * i as f64);
                x.arch = Some(ecnp_core::arch::ArchKind::Downstream);
                x.condition = RowCondition::Seam(cond.parse().unwrap());
                x.boundaries = None;
                x.noise = crate::fixtures::noise("gain");
                x.clean_accuracy = 70.0;
                rows.push(x);
            }
        }
        let (id, mut r) = exp("exp6", rows);
        if let AnyResult::Vision(v) = &mut r {
            v.table = ecnp_core::results::TableKind::Seam;
        }
        BTreeMap::from([(id, r)])
    };
    let file = ClaimsFile {
        rule: rule(),
        claim: beyond,
    };
    let text = "Exp 6: U's output drifts ×4: the training-free conservation seam − no seam";
    let clear = claims(&file, &exp6(30.0));
    assert_eq!(find(&clear, text).verdict, Verdict::Reproduced);
    assert_eq!(find(&clear, text).paper, "> 0 (in words)");
    assert!(clear.iter().all(|c| c.beyond));
    assert_eq!(
        find(&claims(&file, &exp6(0.0)), text).verdict,
        Verdict::NotReproduced
    );
    // Claims whose cells the result lacks are not judged on nothing.
    assert_eq!(
        find(&clear, "Exp 6: contrast shift, severity 5 (U's").verdict,
        Verdict::Inconclusive
    );
    // A direction claim cannot carry a paper value.
    let bad = BUILTIN.replacen(
        "paper_says = \"positive\"\n",
        "paper_says = \"positive\"\npaper = 3.0\n",
        1,
    );
    assert_ne!(bad, BUILTIN);
    assert!(ClaimsFile::from_toml(&bad, "c.toml").is_err());
}

#[test]
fn each_preset_is_judged_on_its_own_results_side_by_side() {
    // Exp 1's baseline at σ = 0.2: twice the paper's 35.1 at the quick preset (stronger),
    // the paper's own level at the paper preset (reproduced); Exp 4 at quick only.
    let e1 = |preset: &str, level: f64| {
        let rows: Vec<ResultRow> = (1..=5u64)
            .flat_map(|s| {
                [
                    row("baseline", s, 0.0, 100.0),
                    row("baseline", s, 0.2, level + 0.2 * s as f64),
                ]
            })
            .collect();
        let (_, mut r) = exp("exp1", rows);
        if let AnyResult::Vision(v) = &mut r {
            v.preset = preset.into();
        }
        r
    };
    let (_, mut e4) = exp("exp4", vec![row("baseline", 42, 0.0, 100.0)]);
    if let AnyResult::Vision(v) = &mut e4 {
        v.preset = "quick".into();
    }
    let runs = crate::runs::Runs::from_results(
        std::path::Path::new("r"),
        vec![e1("quick", 67.0), e4, e1("paper", 34.5)],
    );
    let file = ClaimsFile::builtin();
    let by = claims_by_preset(&file, &runs);
    assert_eq!(
        by.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>(),
        ["paper", "quick"]
    );
    let text = "Exp 1: the baseline retains this much at σ = 0.2";
    assert_eq!(
        (find(&by[0].1, text).verdict, find(&by[1].1, text).verdict),
        (Verdict::Reproduced, Verdict::Stronger)
    );
    assert_eq!(find(&by[0].1, text).preset, "paper");
    let resnet = "Exp 4: ResNet-18 with BN";
    assert_eq!(
        find(&by[0].1, resnet).verdict,
        Verdict::NotRun,
        "no Exp 4 at the paper preset: nothing borrowed from quick"
    );
    assert_ne!(find(&by[1].1, resnet).verdict, Verdict::NotRun);
    let t = side_by_side_table(&by);
    assert_eq!(
        t.header[3..],
        [
            "ours, paper [95% interval]",
            "verdict, paper",
            "ours, quick [95% interval]",
            "verdict, quick"
        ]
    );
    let line = t.rows.iter().find(|r| r[1] == text).unwrap();
    assert_eq!(
        (line[4].as_str(), line[6].as_str()),
        ("reproduced", "stronger")
    );
    assert!(
        line[3].starts_with("35.1% [") && line[5].starts_with("67.6% ["),
        "{line:?}"
    );
    assert_eq!(
        claims_tables(&file, &runs).len(),
        3,
        "side by side, then each preset's own"
    );
    assert_eq!(
        claims_tables(
            &file,
            &crate::runs::Runs::from_results(std::path::Path::new("r"), vec![e1("quick", 67.0)])
        )
        .len(),
        1
    );
}

#[test]
fn the_shipped_claims_have_paper_values_from_the_experiment_files() {
    let file = ClaimsFile::builtin();
    let none = claims(&file, &BTreeMap::new());
    assert_eq!(none.len(), file.claim.len());
    assert!(
        none.iter()
            .all(|c| c.verdict == Verdict::NotRun && c.paper != "–"),
        "{none:#?}"
    );
    assert_eq!(
        find(&none, "Exp 1: conservation retains").paper,
        "77.4% ± 1.0"
    );
    assert_eq!(
        find(&none, "Exp 1: conservation − baseline").paper,
        "+42.3 pp ± 1.5"
    );
    assert_eq!(
        find(&none, "Exp 1: the energy penalty retains less").paper,
        "−4.2 pp ± 1.4".replace('−', "-")
    );
    // Table 4 prints +45.1 beside its rounded 77.0 − 32.0: the stated value wins.
    assert_eq!(
        find(&none, "Exp 3: conservation − baseline on systematic").paper,
        "+45.1 pp"
    );
    assert_eq!(
        find(&none, "Exp 3: conservation − baseline on Gaussian").paper,
        "+40.4 pp"
    );
    assert_eq!(
        find(&none, "Exp 3: no conservation advantage on dropout").paper,
        "-0.3 pp"
    );
    assert_eq!(find(&none, "Exp 4: ResNet-18 with BN").paper, "+0.3 pp");
    assert_eq!(
        find(
            &none,
            "Exp 4: ResNet-18 without BN, conservation − baseline at σ = 0.2"
        )
        .paper,
        "+26.2 pp"
    );
    assert_eq!(
        find(
            &none,
            "Exp 4: ResNet-18 without BN, conservation − baseline at σ = 0.5"
        )
        .paper,
        "+58.0 pp"
    );
    // exp4_seeds takes Exp 4's points (its `paper_from`).
    assert_eq!(
        find(
            &none,
            "Exp 4 at seeds 42 and 123: ResNet-18 without BN, conservation − baseline at σ = 0.5"
        )
        .paper,
        "+58.0 pp"
    );
    assert_eq!(
        find(&none, "Exp 5: conservation is neutral").paper,
        "+1.9 pp"
    );
    assert_eq!(
        find(&none, "Exp 2: conservation is depth-invariant").paper,
        "+0.0 pp"
    );
    assert_eq!(
        find(&none, "Exp 5: conservation − off on depth drift").paper,
        "+18.9 pp"
    );
    assert_eq!(
        find(&none, "Exp 4: with BN, the penalty collapses").paper,
        "11.0%"
    );
    let bad = BUILTIN.replacen("measure = \"difference\"", "measure = \"level\"", 1);
    assert!(
        ClaimsFile::from_toml(&bad, "c.toml")
            .unwrap_err()
            .starts_with("c.toml: claim 4 ")
    );
}

#[test]
fn one_seed_is_inconclusive_without_a_proxy_and_judged_with_one() {
    // Exp 3 at n = 1: +2.6 pp on adversarial noise against the paper's +4.8.
    let sel = |c: &str, v: f64| ResultRow {
        noise: crate::fixtures::noise("adversarial"),
        depth: Some(3),
        ..row(c, 42, 0.2, v)
    };
    let e3 = exp(
        "exp3",
        vec![sel("conservation", 97.8), sel("baseline", 95.2)],
    );
    let file = ClaimsFile::builtin();
    let alone: BTreeMap<_, _> = [e3.clone()].into();
    let c = find(
        &claims(&file, &alone),
        "Exp 3: conservation − baseline on adversarial",
    )
    .clone();
    assert_eq!(
        (c.verdict, c.ours.as_str()),
        (Verdict::Inconclusive, "+2.6 pp")
    );
    assert!(c.method.contains("no proxy"), "{}", c.method);
    // With Exp 1 (5 seeds, sd ≈ 1.6 at σ = 0.2) as the stated proxy the interval is about ±6 pp:
    // it holds both +4.8 and 0, so still too wide to tell.
    let mut rows = vec![];
    for (seed, b, p, k) in [
        (1, 33.0, 30.0, 77.0),
        (2, 35.0, 31.0, 76.0),
        (3, 36.0, 32.0, 79.0),
        (4, 34.0, 30.0, 78.0),
        (5, 37.0, 31.5, 77.5),
    ] {
        rows.extend([
            row("baseline", seed, 0.2, b),
            row("penalty", seed, 0.2, p),
            row("conservation", seed, 0.2, k),
        ]);
    }
    let both: BTreeMap<_, _> = [e3, exp("exp1", rows)].into();
    let all = claims(&file, &both);
    let c = find(&all, "Exp 3: conservation − baseline on adversarial");
    assert_eq!(
        c.verdict,
        Verdict::Underpowered,
        "the interval holds zero and the paper's +4.8: {c:?}"
    );
    assert!(
        c.method
            .starts_with("ours: n = 1 seed; Exp 1's seed sd at σ = 0.2 (")
            && c.method.contains("12 df"),
        "{}",
        c.method
    );
    // Exp 1 itself: 5 seeds each, a t interval and Welch's.
    assert_eq!(
        find(&all, "Exp 1: conservation retains").verdict,
        Verdict::Reproduced
    );
    assert_eq!(
        find(&all, "Exp 1: conservation − baseline").verdict,
        Verdict::Reproduced
    );
    assert_eq!(
        find(&all, "Exp 1: the energy penalty retains less").verdict,
        Verdict::Reproduced
    );
    assert!(
        find(&all, "Exp 1: the baseline retains")
            .method
            .starts_with("ours: t over n = 5 seeds")
    );
}

#[test]
fn a_one_seed_attack_claim_takes_the_five_seed_attacks_spread_as_its_proxy() {
    // exp7_controls at seed 42: conservation 10.0 vs LayerNorm 14.0 under PGD at σ = 0.05.
    let pgd = |c: &str, seed: u64, v: f64| ResultRow {
        noise: crate::fixtures::noise("pgd"),
        ..row(c, seed, 0.05, v)
    };
    let gauss = |c: &str, seed: u64, v: f64| ResultRow {
        noise: crate::fixtures::noise("gaussian"),
        ..row(c, seed, 0.05, v)
    };
    let controls = exp(
        "exp7_controls",
        vec![pgd("conservation", 42, 10.0), pgd("layernorm", 42, 14.0)],
    );
    // exp7: PGD's seed sd is 1.00 for each condition (offsets ±1.2649, ±0.6325, 0: squares sum
    // to 4 over 4 df); the Gaussian cells' spread (sd 10) must not enter.
    let mut rows = vec![];
    for (seed, d) in [
        (1, -1.2649),
        (2, -0.6325),
        (3, 0.0),
        (4, 0.6325),
        (5, 1.2649),
    ] {
        for c in ["baseline", "conservation"] {
            rows.extend([pgd(c, seed, 10.0 + d), gauss(c, seed, 80.0 + 10.0 * d)]);
        }
    }
    let results: BTreeMap<_, _> = [controls, exp("exp7", rows)].into();
    let c = find(
        &claims(&ClaimsFile::builtin(), &results),
        "Exp 7 on the controls: L2 PGD at the seam, ε = 0.05‖x‖",
    )
    .clone();
    assert!(
        c.method.starts_with(
            "ours: n = 1 seed; exp7's seed sd at σ = 0.05 for pgd (1.00, 8 df) as proxy"
        ),
        "{}",
        c.method
    );
    // −4.0 ± t(0.975, 8)·√2·1.00 = −4.0 ± 3.26: below zero, so the positive claim is not reproduced.
    assert_eq!(
        (c.ours.as_str(), c.verdict),
        ("-4.0 pp [-7.3, -0.7]", Verdict::NotReproduced),
        "{c:?}"
    );
}

#[test]
fn a_like_for_like_claim_reads_its_budgets_cells_and_its_proxys_spread_at_that_budget() {
    // exp7_controls at seed 42: at the signal's budget LayerNorm leads by 50 pp; with the budget on
    // the upstream output the two tie (10.0 vs 10.2). Its proxy is exp7's spread at the same
    // budget (sd 1.00, as in the test above), not the signal budget's (sd 10).
    let pgd = |c: &str, seed: u64, v: f64, b: &str| ResultRow {
        noise: crate::fixtures::noise("pgd"),
        budget: b.parse().unwrap(),
        ..row(c, seed, 0.05, v)
    };
    let mut controls = result(vec![
        pgd("conservation", 42, 10.0, "signal"),
        pgd("layernorm", 42, 60.0, "signal"),
    ]);
    controls.experiment = "exp7_controls".into();
    controls.like_for_like = vec![
        pgd("conservation", 42, 10.0, "upstream"),
        pgd("layernorm", 42, 10.2, "upstream"),
    ];
    let mut e7 = result(vec![]);
    e7.experiment = "exp7".into();
    for (seed, d) in [
        (1, -1.2649),
        (2, -0.6325),
        (3, 0.0),
        (4, 0.6325),
        (5, 1.2649),
    ] {
        for c in ["baseline", "conservation"] {
            e7.rows.push(pgd(c, seed, 10.0 + 10.0 * d, "signal"));
            e7.like_for_like.push(pgd(c, seed, 10.0 + d, "upstream"));
        }
    }
    let results: BTreeMap<_, _> = [
        ("exp7_controls".to_string(), AnyResult::Vision(controls)),
        ("exp7".to_string(), AnyResult::Vision(e7)),
    ]
    .into();
    let all = claims(&ClaimsFile::builtin(), &results);
    let like = find(
        &all,
        "Exp 7 on the controls, like for like (the budget on the upstream output)",
    );
    assert!(
        like.method.starts_with(
            "ours: n = 1 seed; exp7's seed sd at σ = 0.05 for pgd (1.00, 8 df) as proxy"
        ),
        "{}",
        like.method
    );
    // −0.2 ± 3.26 at 95 % and ± 2.63 at 90 %: not within ±2 pp, not clear of zero: underpowered.
    assert_eq!(
        (like.ours.as_str(), like.verdict),
        ("-0.2 pp [-3.5, 3.1]", Verdict::Underpowered),
        "{like:?}"
    );
    // The signal's budget: −50 pp, far below zero (its proxy the signal budget's sd 10).
    let signal = find(
        &all,
        "Exp 7 on the controls: L2 PGD at the seam, ε = 0.05‖x‖",
    );
    assert_eq!(signal.verdict, Verdict::NotReproduced, "{signal:?}");
}

#[test]
fn a_proxy_measured_at_a_floor_is_no_spread_and_its_claim_is_saturated() {
    // Exp 7's five seeds all within 0.1 % of 0 under PGD at σ = 0.2 (a floor compresses the
    // spread to 0.03 pp): the one-seed controls claim is not judged on it.
    let pgd = |c: &str, seed: u64, v: f64| ResultRow {
        noise: crate::fixtures::noise("pgd"),
        ..row(c, seed, 0.2, v)
    };
    let controls = exp(
        "exp7_controls",
        vec![pgd("conservation", 42, 0.05), pgd("layernorm", 42, 12.4)],
    );
    let rows = [(1, 0.0), (2, 0.015), (3, 0.031), (4, 0.047), (5, 0.0)]
        .iter()
        .flat_map(|&(seed, v)| [pgd("baseline", seed, v), pgd("conservation", seed, v)])
        .collect();
    let results: BTreeMap<_, _> = [controls, exp("exp7", rows)].into();
    let c = find(
        &claims(&ClaimsFile::builtin(), &results),
        "Exp 7 on the controls: L2 PGD at the seam, ε = 0.2‖x‖",
    )
    .clone();
    assert_eq!(c.verdict, Verdict::Saturated, "{c:?}");
}

#[test]
fn a_robot_gap_with_90_trials_per_cell() {
    // +8.9 pp (85 vs 77 of 90) against the paper's −4.4 (73 vs 77 of 90) on Gaussian noise.
    let cell = |seam: &str, s: u64| RobotCell {
        noise: "gaussian".into(),
        sigma: 0.02,
        seam: seam.into(),
        successes: s,
        trials: 90,
        per_run: vec![],
        placed: s,
        mean_attempts: 1.0,
        wilson_lo: 0.0,
        wilson_hi: 1.0,
    };
    let paper = |seam: &str, s: u64| RobotPaperPoint {
        noise: "gaussian".into(),
        sigma: 0.02,
        seam: seam.into(),
        successes: s,
        trials: 90,
    };
    let r = crate::fixtures::robot_result(
        "paper",
        30,
        vec![cell("off", 77), cell("conservation", 85)],
        vec![paper("off", 77), paper("conservation", 73)],
    );
    let spec = |says: PaperSays| ClaimSpec {
        source: "t".into(),
        text: "gap".into(),
        experiment: "exp5".into(),
        measure: Measure::Robot,
        quantity: Quantity::Retained,
        paper_says: says,
        paper: None,
        a: None,
        b: None,
        noise: Some("gaussian".into()),
        seam: None,
        beyond: false,
        headline: false,
        variant: false,
        margin: (says == PaperSays::NoEffect).then_some(5.0),
        margin_reason: (says == PaperSays::NoEffect).then(|| "test".into()),
        p_below: None,
        proxy: None,
    };
    let results: BTreeMap<_, _> = [("exp5".to_string(), AnyResult::Robot(r))].into();
    let judged = |says| {
        claims(
            &ClaimsFile {
                rule: rule(),
                claim: vec![spec(says)],
            },
            &results,
        )
        .remove(0)
    };
    let effect = judged(PaperSays::Effect);
    // Newcombe's interval is [−0.1, +18.2] pp: it holds zero and rules out the paper's −4.4
    // taken as exact; but the paper's −4.4 is itself 73 vs 77 successes of 90, and with that
    // spread counted ours − paper = +13.3 pp [−0.6, 27.2] (normal, both binomial) holds zero: the
    // paper's effect can be neither ruled in nor out, and more trials would decide it (v2 called
    // it inconclusive; the rule before v2 "not reproduced"). Without pairs in the result (one
    // written before they were kept) the interval is the unpaired one.
    assert_eq!(effect.ours, "+8.9 pp [-0.1, 18.2]");
    assert_eq!(effect.versus, "+13.3 pp, 90% [1.7, 25.0], 95% [-0.6, 27.2]");
    assert_eq!(
        (effect.paper.as_str(), effect.verdict),
        ("-4.4 pp", Verdict::Underpowered)
    );
    assert!(
        effect.decide.ends_with("trials a seam (now 90)"),
        "{}",
        effect.decide
    );
    // Read as the paper's claim of neutrality (±5 pp), the same interval, 18 pp wide, cannot
    // fit within the margin whatever its centre: underpowered.
    assert_eq!(judged(PaperSays::NoEffect).verdict, Verdict::Underpowered);
}

#[test]
fn the_camera_claims_hold_only_where_the_gap_clears_zero_and_can_fail() {
    // The shipped camera claims on constructed results, 300 trials a side per source (pooled over
    // its levels): translation +10 pp clears zero (reproduced); rotation −10 pp lies below it (not
    // reproduced: the claim can fail); dropout exactly even, but 300 trials give ±7.6 pp, too wide
    // for the ±5 margin (underpowered, not "neutral"); depth noise even over 3,000 trials a side
    // fits the margin (reproduced).
    let cell = |noise: &str, seam: &str, s: u64| RobotCell {
        noise: noise.into(),
        sigma: 1.0,
        seam: seam.into(),
        successes: s,
        trials: 300,
        per_run: vec![],
        placed: s,
        mean_attempts: 1.0,
        wilson_lo: 0.0,
        wilson_hi: 1.0,
    };
    let mut cells = vec![];
    for (noise, off, con) in [
        ("extrinsic_translation", 150, 180),
        ("extrinsic_rotation", 180, 150),
        ("dropout", 150, 150),
        ("depth_noise", 2950, 2950),
        ("occlusion", 300, 300),
    ] {
        cells.push(cell(noise, "off", off));
        cells.push(cell(noise, "conservation", con));
    }
    // Depth noise with ten times the trials: an even gap then fits the margin.
    cells
        .iter_mut()
        .filter(|c| c.noise == "depth_noise")
        .for_each(|c| c.trials = 3000);
    let mut r = crate::fixtures::robot_result("quick", 30, cells, vec![]);
    r.experiment = "exp5_camera".into();
    let results: BTreeMap<_, _> = [("exp5_camera".to_string(), AnyResult::Robot(r))].into();
    let file = ClaimsFile::builtin();
    let camera = ClaimsFile {
        rule: rule(),
        claim: file
            .claim
            .iter()
            .filter(|c| c.experiment == "exp5_camera")
            .cloned()
            .collect(),
    };
    assert_eq!(camera.claim.len(), 5);
    let verdicts: Vec<(String, Verdict)> = claims(&camera, &results)
        .into_iter()
        .map(|c| (c.text, c.verdict))
        .collect();
    let of = |word: &str| verdicts.iter().find(|(t, _)| t.contains(word)).unwrap().1;
    assert_eq!(of("translation"), Verdict::Reproduced);
    assert_eq!(of("rotation"), Verdict::NotReproduced);
    assert_eq!(of("dropout"), Verdict::Underpowered);
    assert_eq!(of("depth noise"), Verdict::Reproduced);
    // Every trial alike on both sides (as a deterministic occlusion cell): no advantage, judged so.
    assert_eq!(of("arm hides"), Verdict::NotReproduced);
}

#[test]
fn models_that_did_not_learn_give_no_verdict() {
    // The smoke preset's models sit near chance (clean accuracy 12%): retained % is noise.
    let mut rows = vec![];
    for seed in 1..=5 {
        for (c, v) in [
            ("baseline", 35.0),
            ("penalty", 31.0),
            ("conservation", 77.4),
        ] {
            rows.push(ResultRow {
                clean_accuracy: 12.0,
                accuracy: 0.12 * v,
                ..row(c, seed, 0.2, v + seed as f64 * 0.1)
            });
        }
    }
    let results: BTreeMap<_, _> = [exp("exp1", rows)].into();
    let all = claims(&ClaimsFile::builtin(), &results);
    let judged: Vec<&Claim> = all
        .iter()
        .filter(|c| c.verdict != Verdict::NotRun)
        .collect();
    assert_eq!(judged.len(), 5);
    for c in judged {
        assert_eq!(c.verdict, Verdict::Inconclusive, "{c:?}");
        assert!(
            c.method
                .ends_with("models at 12.0% clean accuracy, below 20%"),
            "{}",
            c.method
        );
    }
    let t = claims_table(&all);
    assert_eq!(
        t.notes[0],
        format!(
            "Verdicts of {} claims: 5 inconclusive, {} not run.",
            all.len(),
            all.len() - 5
        )
    );
}

#[test]
fn the_robots_paired_trials_are_judged_paired() {
    // Depth drift at three σ, 90 pairs each: 40 both verified, 5 off only, 20 conservation only,
    // 25 neither (conservation 60 of 90, off 45). Paired, the gap's interval is narrower than the
    // same margins judged as independent samples.
    let counts = ecnp_core::stats::PairCounts {
        both: 40,
        first_only: 5,
        second_only: 20,
        neither: 25,
    };
    let mut cells = vec![];
    let mut pairs = vec![];
    for sigma in [0.02, 0.04, 0.06] {
        for (seam, s) in [("off", 45), ("conservation", 60)] {
            cells.push(crate::fixtures::robot_cell("depth_drift", sigma, seam, s));
        }
        pairs.push(ecnp_core::results::RobotPairs {
            noise: "depth_drift".into(),
            sigma,
            first: "off".into(),
            second: "conservation".into(),
            counts,
        });
    }
    let mut r = crate::fixtures::robot_result("paper", 30, cells, vec![]);
    let unpaired = r.clone();
    r.pairs = pairs;
    let file = ClaimsFile::builtin();
    let judge_on = |r: &ecnp_core::results::RobotResult| {
        let results: BTreeMap<_, _> = [("exp5".to_string(), AnyResult::Robot(r.clone()))].into();
        find(
            &claims(&file, &results),
            "Exp 5: conservation − off on depth drift",
        )
        .clone()
    };
    let (p, u) = (judge_on(&r), judge_on(&unpaired));
    assert!(
        p.method.starts_with("ours: paired Newcombe, 270 pairs over the σ levels (120 both verified, 15 off only, 60 conservation only, 75 neither)"),
        "{}",
        p.method
    );
    assert!(
        u.method.starts_with("ours: Newcombe, 180/270 vs 135/270"),
        "{}",
        u.method
    );
    // +16.7 pp either way; the paired interval from method 10 for paired data (its golden in
    // core), the unpaired one wider.
    let width = |c: &Claim| {
        let inner = &c.ours[c.ours.find('[').unwrap() + 1..c.ours.find(']').unwrap()];
        let (lo, hi) = inner.split_once(", ").unwrap();
        hi.parse::<f64>().unwrap() - lo.parse::<f64>().unwrap()
    };
    assert!(p.ours.starts_with("+16.7 pp [") && u.ours.starts_with("+16.7 pp ["));
    assert!(
        width(&p) < 0.8 * width(&u),
        "paired {} against unpaired {}",
        p.ours,
        u.ours
    );
    // The paper's side read as one run replicated thrice: its verdict beside.
    assert!(
        p.method.contains(
            "; if the paper's three runs are one run replicated (a third of its trials): "
        ),
        "{}",
        p.method
    );
}

#[test]
fn a_workspace_claim_judges_its_own_calibration_against_off() {
    // One grid, off (60 of 90 a σ) and three strategies on the same trials: the oracle's E0 helps
    // on depth drift (off only 5, oracle only 30), the workspace's hurts (off only 30, workspace
    // only 5), the plane's does nothing (no discordant pair). Each claim reads its own strategy's
    // pairs and cells, none another's.
    let cell =
        |sigma: f64, seam: &str, s: u64| crate::fixtures::robot_cell("depth_drift", sigma, seam, s);
    let strategies = [
        (
            "conservation_oracle",
            ecnp_core::stats::PairCounts {
                both: 55,
                first_only: 5,
                second_only: 30,
                neither: 0,
            },
        ),
        (
            "conservation_workspace",
            ecnp_core::stats::PairCounts {
                both: 30,
                first_only: 30,
                second_only: 5,
                neither: 25,
            },
        ),
        (
            "conservation_table_plane",
            ecnp_core::stats::PairCounts {
                both: 60,
                first_only: 0,
                second_only: 0,
                neither: 30,
            },
        ),
    ];
    let (mut cells, mut pairs) = (vec![], vec![]);
    for sigma in [0.02, 0.04, 0.06] {
        cells.push(cell(sigma, "off", 60));
        for (seam, c) in strategies {
            cells.push(cell(sigma, seam, c.both + c.second_only));
            pairs.push(ecnp_core::results::RobotPairs {
                noise: "depth_drift".into(),
                sigma,
                first: "off".into(),
                second: seam.into(),
                counts: c,
            });
        }
    }
    let mut r = crate::fixtures::robot_result("quick", 30, cells, vec![]);
    (r.experiment, r.pairs) = ("exp5_workspace".into(), pairs);
    let unpaired = ecnp_core::results::RobotResult {
        pairs: vec![],
        ..r.clone()
    };
    let file = ClaimsFile::builtin();
    let mine = ClaimsFile {
        rule: rule(),
        claim: file
            .claim
            .iter()
            .filter(|c| c.experiment == "exp5_workspace")
            .cloned()
            .collect(),
    };
    assert_eq!(mine.claim.len(), 6);
    for (r, paired) in [(r, true), (unpaired, false)] {
        let results: BTreeMap<_, _> = [("exp5_workspace".to_string(), AnyResult::Robot(r))].into();
        let judged = claims(&mine, &results);
        let of = |words: &str| {
            judged
                .iter()
                .find(|c| c.text.contains(words) && c.text.contains("depth drift"))
                .unwrap()
        };
        let (oracle, workspace, plane) = (
            of("oracle"),
            of("one E0 for the workspace"),
            of("table plane"),
        );
        // Paired, the plane's 270 concordant pairs rule out a 5 pp advantage; unpaired, 180 of
        // 270 a side leave ±8 pp, which cannot tell 0 from 5.
        let plane_verdict = if paired {
            Verdict::NotReproduced
        } else {
            Verdict::Underpowered
        };
        assert_eq!(
            (oracle.verdict, workspace.verdict, plane.verdict),
            (Verdict::Reproduced, Verdict::NotReproduced, plane_verdict),
            "paired: {paired}"
        );
        assert!(
            oracle.ours.starts_with("+27.8 pp [")
                && workspace.ours.starts_with("-27.8 pp [")
                && plane.ours.starts_with("+0.0 pp ["),
            "{}",
            oracle.ours
        );
        assert_eq!(
            oracle.method.contains("paired Newcombe"),
            paired,
            "{}",
            oracle.method
        );
        // No Gaussian cell in this grid: its claims have nothing to judge.
        let gaussian: Vec<_> = judged
            .iter()
            .filter(|c| c.text.contains("Gaussian"))
            .map(|c| c.verdict)
            .collect();
        assert_eq!(gaussian, [Verdict::Inconclusive; 3]);
    }
}
