//! `ecnp report`: one self-contained HTML page (figures inline as PNG data) with every table, every
//! figure and the claims table, plus the figures as PNG and SVG files beside it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use base64::Engine;
use ecnp_core::results::{ExperimentResult, RobotResult};

use crate::catalogue::tables_of;
use crate::claims;
use crate::figures;
use crate::plot::Figure;
use crate::table::Table;
use ecnp_core::results::AnyResult;

use crate::error::{ReportError, Result as R};

/// Escape text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A table as HTML.
pub fn table_html(t: &Table) -> String {
    let mut s = format!("<h3>{}</h3>\n", esc(&t.title));
    if !t.notes.is_empty() {
        s.push_str("<ul class=\"notes\">");
        for n in &t.notes {
            s.push_str(&format!("<li>{}</li>", esc(n)));
        }
        s.push_str("</ul>\n");
    }
    s.push_str("<table><thead><tr>");
    for h in &t.header {
        s.push_str(&format!("<th>{}</th>", esc(h)));
    }
    s.push_str("</tr></thead><tbody>\n");
    for r in &t.rows {
        s.push_str("<tr>");
        for c in r {
            s.push_str(&format!("<td>{}</td>", esc(c)));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody></table>\n");
    s
}

fn figure_html(f: &Figure, caption: &str) -> R<String> {
    let png = std::fs::read(&f.png).map_err(ReportError::io(&f.png))?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(png);
    let svg = f.svg.file_name().unwrap_or_default().to_string_lossy();
    Ok(format!(
        "<figure><img alt=\"{}\" src=\"data:image/png;base64,{b64}\"><figcaption>{} (<a href=\"{svg}\">SVG</a>)</figcaption></figure>\n",
        esc(caption),
        esc(caption)
    ))
}

fn vision<'a>(m: &'a BTreeMap<String, AnyResult>, id: &str) -> Option<&'a ExperimentResult> {
    m.get(id).and_then(AnyResult::as_vision)
}

fn robot<'a>(m: &'a BTreeMap<String, AnyResult>, id: &str) -> Option<&'a RobotResult> {
    m.get(id).and_then(AnyResult::as_robot)
}

const STYLE: &str = "body{font-family:'DejaVu Sans',sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}\
.notes{font-size:12px;color:#555}.holds{background:#d5f5e3}.partly{background:#fdebd0}.does-not-hold{background:#f5b7b1}.not-run{background:#eee}\
h2{border-bottom:2px solid #27ae60;padding-bottom:.2em;margin-top:2em}dl.summary dt{font-weight:bold;margin-top:.6em}dl.summary dd{margin-left:1.5em}table.claims td,table.claims th{text-align:left}nav a{margin-right:1em}";

/// The claims of each preset (preset name, its claims).
type ByPreset = Vec<(String, Vec<claims::Claim>)>;

/// The claims of each preset that `keep` keeps.
fn part(by: &ByPreset, keep: impl Fn(&claims::Claim) -> bool) -> ByPreset {
    by.iter()
        .map(|(p, c)| (p.clone(), c.iter().filter(|x| keep(x)).cloned().collect()))
        .collect()
}

/// What a section draws from: the results, the claims, where the figures go.
struct Page<'a> {
    runs: &'a crate::runs::Runs,
    res: &'a BTreeMap<String, AnyResult>,
    file: &'a claims::ClaimsFile,
    claims: ByPreset,
    out: &'a Path,
}

impl Page<'_> {
    /// The section's figure, when the results it needs are there.
    fn figure(&self, s: &crate::page::Section) -> R<Option<Figure>> {
        use crate::page::FigureKind as F;
        let (res, out) = (self.res, self.out);
        let first = s.ids.first().map(String::as_str).unwrap_or_default();
        Ok(match s.figure {
            None => None,
            Some(F::Pipelines) => {
                let id = |i: usize| s.ids.get(i).and_then(|id| vision(res, id));
                figures::figure1(out, id(0), id(1), id(2))?
            }
            Some(F::Front) => figures::figure1(
                out,
                vision(res, "exp1"),
                vision(res, "exp2"),
                vision(res, "exp3"),
            )?,
            Some(F::Resnet) => vision(res, first)
                .map(|r| figures::figure2(out, r))
                .transpose()?,
            Some(F::Robot) => robot(res, first)
                .map(|r| figures::figure3(out, r))
                .transpose()?,
            Some(F::Camera) => robot(res, first)
                .map(|r| figures::camera_figure(out, r))
                .transpose()?,
            Some(F::Coverage) => match s
                .ids
                .iter()
                .filter_map(|id| robot(res, id))
                .find(|r| r.workspace.as_ref().is_some_and(|w| w.coverage.is_some()))
            {
                Some(r) => figures::coverage_figure(out, r)?,
                None => None,
            },
            Some(F::Ladder) => match vision(res, first) {
                Some(r) => crate::ladder::ladder_figure(out, r)?,
                None => None,
            },
            Some(F::Conditions) => vision(res, first)
                .map(|r| figures::condition_figure(out, first, &s.heading, r))
                .transpose()?,
            Some(F::Theory) => match res.get(first) {
                Some(AnyResult::Theory(t)) => Some(crate::theory::figure(out, t)?),
                _ => None,
            },
            Some(F::Transformer) => vision(res, first)
                .map(|r| figures::transformer_figure(out, r))
                .transpose()?,
            Some(F::Seam) => vision(res, first)
                .map(|r| figures::seam_figure(out, r))
                .transpose()?,
            Some(F::Attacks) => vision(res, first)
                .map(|r| {
                    figures::attack_figure(out, r, s.ids.get(1).and_then(|id| vision(res, id)))
                })
                .transpose()?,
        })
    }

    /// One section: heading, prose, then its pieces in order; "Not run." after the results
    /// pieces when none of them had anything to show.
    fn section(&self, s: &crate::page::Section, figure_number: Option<usize>) -> R<String> {
        use crate::page::Piece;
        let mut body = format!("<h2 id=\"{}\">{}</h2>\n", s.anchor, esc(&s.heading));
        if let Some(intro) = &s.intro {
            body.push_str(&format!("<p>{intro}</p>\n"));
        }
        let mut shown = false;
        for piece in &s.shows {
            match piece {
                Piece::Headline => body.push_str(&headline_html(&self.claims)),
                Piece::Summary => body.push_str(&crate::summary::html(self.file, self.runs, esc)),
                Piece::ClaimsPaper => {
                    body.push_str(&claims_section(&part(&self.claims, |c| !c.beyond)))
                }
                Piece::ClaimsBeyond => body.push_str(&claims_section(&part(&self.claims, |c| {
                    c.beyond && s.has(&c.experiment)
                }))),
                Piece::Figure => {
                    if let Some(f) = self.figure(s)? {
                        let caption = s.caption.as_deref().unwrap_or(&s.heading);
                        let caption = match figure_number {
                            Some(n) => format!("Figure {n}: {caption}"),
                            None => caption.to_string(),
                        };
                        body.push_str(&figure_html(&f, &caption)?);
                        shown = true;
                    }
                }
                Piece::Comparisons => {
                    for t in crate::tables::comparison_tables(self.runs) {
                        body.push_str(&table_html(&t));
                        shown = true;
                    }
                }
                Piece::Tables => {
                    for r in s.ids.iter().filter_map(|id| self.res.get(id)) {
                        for t in tables_of(r) {
                            body.push_str(&table_html(&t));
                        }
                        shown = true;
                    }
                    if !shown {
                        body.push_str("<p>Not run.</p>\n");
                    }
                }
                Piece::Advice => {
                    for r in s.ids.iter().filter_map(|id| robot(self.res, id)) {
                        if let Some(a) = crate::tables::workspace_advice(r) {
                            body.push_str(&format!("<p>{}</p>\n", esc(&a)));
                        }
                    }
                }
                Piece::Tolerance => {
                    if let Some(AnyResult::Tolerance(t)) =
                        self.res.get(ecnp_core::tolerance::EXPERIMENT)
                    {
                        body.push_str(&format!("<p>{}</p>\n", esc(&crate::tolerance::finding(t))));
                        for table in crate::tolerance::tables(t) {
                            body.push_str(&table_html(&table));
                        }
                    }
                }
            }
        }
        Ok(body)
    }
}

/// Build the report from the run folders of `runs` into `out`; returns the page's path. Each
/// section shows its experiment at the most faithful preset the folders hold; the claims are
/// judged at every preset, side by side when there are several. The sections are `page.toml`'s.
pub fn build(runs: &crate::runs::Runs, out: &Path) -> R<PathBuf> {
    let res: BTreeMap<String, AnyResult> = runs.best();
    std::fs::create_dir_all(out).map_err(ReportError::io(out))?;
    let sections = crate::page::sections();
    let mut body = String::new();
    body.push_str("<h1>Energy-Conserved Neural Pipelines — our reproduction</h1>\n");
    body.push_str(&format!(
        "<p>Generated by <code>ecnp report</code> from the result files in <code>{}</code>. Every number on this page was measured by this project; the paper's values stand beside ours. Each table names its preset and what the preset changed relative to the paper's protocol{}.</p>\n",
        esc(&runs.describe()),
        if runs.presets().len() > 1 { "; each experiment is shown at the most faithful preset measured (paper before quick before smoke), and the claims are judged at each preset side by side" } else { "" }
    ));
    let nav: String = sections
        .iter()
        .filter_map(|s| {
            Some(format!(
                "<a href=\"#{}\">{}</a>",
                s.anchor,
                esc(s.nav.as_ref()?)
            ))
        })
        .collect();
    body.push_str(&format!("<nav>{nav}</nav>\n"));
    // Claims first: the page's summary, judged at each preset on that preset's results alone.
    let file = claims::ClaimsFile::builtin();
    let page = Page {
        runs,
        res: &res,
        file: &file,
        claims: claims::claims_by_preset(&file, runs),
        out,
    };
    for (s, number) in sections.iter().zip(crate::page::figure_numbers(&sections)) {
        body.push_str(&page.section(s, number)?);
    }
    // Every other result (an experiment added to the registry, §5.2's V2) gets its own tables here,
    // so that a new experiment is on the page without a section written for it.
    let others: Vec<&AnyResult> = res
        .values()
        .filter(|r| !crate::page::places(&sections, r.id()))
        .collect();
    if !others.is_empty() {
        body.push_str("<h2 id=\"more\">More experiments</h2>\n");
        for r in others {
            for t in tables_of(r) {
                body.push_str(&table_html(&t));
            }
        }
    }
    let page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>ecnp report</title><style>{STYLE}</style></head><body>\n{body}</body></html>\n"
    );
    let path = out.join("index.html");
    // The page's and the figures' temporaries (all in `out`) that a killed report left behind.
    ecnp_core::io::remove_stale_temporaries(out);
    ecnp_core::io::write_atomic(&path, page.as_bytes()).map_err(ReportError::io(&path))?;
    Ok(path)
}

/// The headline claims, each at the first preset of `by` (the most faithful first) that judged
/// it: claim, the paper's value, ours with its interval and preset, the verdict.
fn headline_html(by: &[(String, Vec<claims::Claim>)]) -> String {
    let mut rows = String::new();
    let texts: Vec<&str> = by
        .first()
        .map(|(_, c)| {
            c.iter()
                .filter(|c| c.headline)
                .map(|c| c.text.as_str())
                .collect()
        })
        .unwrap_or_default();
    for text in texts {
        let judged = by
            .iter()
            .filter_map(|(p, c)| c.iter().find(|c| c.text == text).map(|c| (p, c)));
        let Some((p, c)) = judged
            .clone()
            .find(|(_, c)| c.verdict != claims::Verdict::NotRun)
            .or_else(|| judged.clone().next())
        else {
            continue;
        };
        rows.push_str(&format!(
            "<tr><td>{}</td><td>{}</td><td>{} ({})</td><td class=\"{}\">{}</td></tr>\n",
            esc(&c.text),
            esc(&c.paper),
            esc(&c.ours),
            esc(p),
            c.verdict.class(),
            c.verdict.label()
        ));
    }
    if rows.is_empty() {
        return "<p>Not run.</p>\n".into();
    }
    format!(
        "<table class=\"claims\"><thead><tr><th>claim</th><th>paper</th><th>ours [95%] (preset)</th><th>verdict</th></tr></thead><tbody>\n{rows}</tbody></table>\n"
    )
}

/// A verdict summary as coloured spans.
fn summary_html(claims: &[claims::Claim]) -> String {
    claims::counts(claims)
        .iter()
        .map(|(v, n)| format!("<span class=\"{}\">{n} {}</span>", v.class(), v.label()))
        .collect::<Vec<_>>()
        .join(" · ")
}

/// The claims judged at each preset: with one preset, its verdicts and table; with several, the
/// verdicts of each, the side-by-side table, and each preset's full table (n and interval method)
/// folded beneath.
fn claims_section(by: &[(String, Vec<claims::Claim>)]) -> String {
    let mut s = String::new();
    match by {
        [] => s.push_str("<p>Not run.</p>\n"),
        [(_, one)] => {
            s.push_str(&format!(
                "<p><b>Verdicts of the {} claims below:</b> {}</p>\n<p class=\"notes\">{}</p>\n",
                one.len(),
                summary_html(one),
                esc(claims::RULE_TEXT)
            ));
            s.push_str(&claims_html(one));
        }
        _ => {
            for (p, c) in by {
                s.push_str(&format!(
                    "<p><b>Verdicts at the {} preset, of the {} claims below:</b> {}</p>\n",
                    esc(p),
                    c.len(),
                    summary_html(c)
                ));
            }
            s.push_str(&format!(
                "<p class=\"notes\">{}</p>\n",
                esc(claims::RULE_TEXT)
            ));
            let t = claims::side_by_side_table(by);
            s.push_str("<table class=\"claims\"><thead><tr>");
            for h in &t.header {
                s.push_str(&format!("<th>{}</th>", esc(h)));
            }
            s.push_str("</tr></thead><tbody>\n");
            for i in 0..by[0].1.len() {
                let first = &by[0].1[i];
                s.push_str(&format!(
                    "<tr><td>{}</td><td>{}</td><td>{}</td>",
                    esc(&first.source),
                    esc(&first.text),
                    esc(&first.paper)
                ));
                for (_, c) in by {
                    s.push_str(&format!(
                        "<td>{}</td><td class=\"{}\">{}</td>",
                        esc(&c[i].ours),
                        c[i].verdict.class(),
                        c[i].verdict.label()
                    ));
                }
                s.push_str("</tr>\n");
            }
            s.push_str("</tbody></table>\n");
            for (p, c) in by {
                s.push_str(&format!(
                    "<details><summary>Every claim at the {} preset, with n and the interval's method</summary>\n{}</details>\n",
                    esc(p),
                    claims_html(c)
                ));
            }
        }
    }
    s
}

/// A claims table: the columns of [`claims::claims_table`] (one place for them), the verdict cell
/// coloured by its class.
fn claims_html(claims: &[claims::Claim]) -> String {
    let t = claims::claims_table(claims);
    let verdict = t.header.iter().position(|h| h == "verdict");
    let mut html = String::from("<table class=\"claims\"><thead><tr>");
    for h in &t.header {
        html.push_str(&format!("<th>{}</th>", esc(h)));
    }
    html.push_str("</tr></thead><tbody>\n");
    for (c, row) in claims.iter().zip(&t.rows) {
        html.push_str("<tr>");
        for (k, cell) in row.iter().enumerate() {
            if Some(k) == verdict {
                html.push_str(&format!(
                    "<td class=\"{}\">{}</td>",
                    c.verdict.class(),
                    esc(cell)
                ));
            } else {
                html.push_str(&format!("<td>{}</td>", esc(cell)));
            }
        }
        html.push_str("</tr>\n");
    }
    html.push_str("</tbody></table>\n");
    html
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    #[test]
    fn an_experiment_without_a_section_still_gets_its_tables() {
        let tmp = tempfile::tempdir().unwrap();
        let write = |r: &ExperimentResult| {
            let p = tmp
                .path()
                .join("results")
                .join(format!("{}.json", r.experiment));
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, serde_json::to_vec(r).unwrap()).unwrap();
        };
        let rows = vec![
            row("baseline", 1, 0.0, 100.0),
            row("baseline", 1, 0.2, 50.0),
            row("conservation", 1, 0.0, 100.0),
            row("conservation", 1, 0.2, 90.0),
        ];
        write(&result(rows.clone()));
        let page = |dir: &Path| {
            std::fs::read_to_string(
                build(&crate::runs::Runs::one(dir).unwrap(), &dir.join("report")).unwrap(),
            )
            .unwrap()
        };
        assert!(
            !page(tmp.path()).contains("More experiments"),
            "every result so far has a section"
        );
        let mut new = result(rows);
        new.experiment = "exp9".into();
        new.title = "A new experiment".into();
        write(&new);
        let html = page(tmp.path());
        let more = &html[html
            .find("<h2 id=\"more\">More experiments</h2>")
            .expect("the section")..];
        assert!(more.contains("A new experiment"), "its tables follow");
        let sections = crate::page::sections();
        assert!(
            crate::page::places(&sections, "exp5_attempts3")
                && !crate::page::places(&sections, "v2")
        );
    }

    #[test]
    fn two_folders_give_one_page_each_experiment_at_its_most_faithful_preset() {
        let (quick, paper) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let write = |dir: &Path, preset: &str, title: &str| {
            let rows = vec![
                row("baseline", 1, 0.0, 100.0),
                row("baseline", 1, 0.2, 50.0),
                row("conservation", 1, 0.0, 100.0),
                row("conservation", 1, 0.2, 90.0),
            ];
            let mut r = result(rows);
            r.preset = preset.into();
            r.title = title.into();
            let p = dir.join("results/exp1.json");
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, serde_json::to_vec(&r).unwrap()).unwrap();
        };
        write(quick.path(), "quick", "Exp 1 at three epochs");
        write(paper.path(), "paper", "Exp 1 at thirty epochs");
        let runs =
            crate::runs::Runs::read(&[quick.path().to_path_buf(), paper.path().to_path_buf()])
                .unwrap();
        let html =
            std::fs::read_to_string(build(&runs, &quick.path().join("report")).unwrap()).unwrap();
        assert!(
            html.contains("Exp 1 at thirty epochs") && !html.contains("Exp 1 at three epochs"),
            "the section shows the paper preset's tables"
        );
        let claims = &html
            [html.find("<h2 id=\"claims\">").unwrap()..html.find("<h2 id=\"exp1-3\">").unwrap()];
        assert!(
            claims.find("Verdicts at the paper preset").unwrap()
                < claims.find("Verdicts at the quick preset").unwrap()
        );
        assert!(
            claims.contains("<th>verdict, paper</th><th>ours, quick [95% interval]</th>"),
            "one column pair per preset"
        );
        assert_eq!(
            claims.matches("<details>").count(),
            2,
            "each preset's full table beneath"
        );
        // One folder: one claims table, no preset columns.
        let one = std::fs::read_to_string(
            build(
                &crate::runs::Runs::one(quick.path()).unwrap(),
                &quick.path().join("r1"),
            )
            .unwrap(),
        )
        .unwrap();
        assert!(
            one.contains("Exp 1 at three epochs")
                && !one.contains("verdict, quick")
                && !one.contains("<details>")
        );
        // The page opens with the headline claims and Figure 1, before the summary: each headline
        // claim once, at the most faithful preset that judged it (Exp 1's at paper; the others
        // have no result in either folder and show as not run).
        let first = &html[html.find("<h2").unwrap()..html.find("<h2 id=\"summary\">").unwrap()];
        assert!(first.starts_with("<h2 id=\"headline\">"), "{first}");
        assert_eq!(first.matches("<tr><td>").count(), 5, "{first}");
        let exp1 = first
            .lines()
            .find(|l| l.contains("Exp 1: conservation − baseline at σ = 0.2, significant"))
            .expect("Exp 1's headline row");
        assert!(
            exp1.contains("(paper)</td>") && !exp1.contains("(quick)"),
            "{exp1}"
        );
        assert!(
            first.contains("Figure 1: retained vs σ for Experiments 1–3") && first.contains("<img"),
            "{first}"
        );
    }
}
