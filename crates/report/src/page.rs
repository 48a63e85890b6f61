//! The report page's sections as data (`page.toml`): their order, anchors, navigation, headings,
//! prose and what each shows. [`crate::html`] draws them; an experiment no section names still
//! gets its tables at the end.

use serde::Deserialize;

/// The shipped page.
const PAGE: &str = include_str!("page.toml");

/// What a section shows, in the order it lists them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Piece {
    /// The paper's headline claims (one per experiment of its abstract), each at the most
    /// faithful preset that judges it.
    Headline,
    /// The reproduction summary.
    Summary,
    /// The paper's claims.
    ClaimsPaper,
    /// The claims beyond the paper that the section's own experiments judge ([`Section::has`]).
    ClaimsBeyond,
    /// The section's figure.
    Figure,
    /// The tables of each of the section's experiments that has a result.
    Tables,
    /// The tables across results (the fidelity studies).
    Comparisons,
    /// Experiment 5's tolerance map: its finding and tables.
    Tolerance,
    /// What a user should do at a 3-D seam, read off each of the section's workspace grids.
    Advice,
}

/// The figure a section draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FigureKind {
    /// Experiments 1–3, from the section's three experiments in order.
    Pipelines,
    /// Experiment 4.
    Resnet,
    /// Experiment 5.
    Robot,
    /// Retained vs σ per condition, raw and SNR-matched (the controls, the E0 sweep).
    Conditions,
    /// The theory.
    Theory,
    /// Experiment 6 (and its modular transformer).
    Seam,
    /// Experiment 7 beside the controls'.
    Attacks,
    /// Experiment 5 through a depth camera.
    Camera,
    /// Experiment 4 without BN by width: the gap by width, the paper and our prediction at full width.
    Ladder,
    /// The README's figure (Figure 1): Experiments 1, 2 and 3 with the paper's values, whichever
    /// section it heads.
    Front,
    /// A workspace camera's coverage map, a panel per cube yaw (the first of the section's
    /// results that keeps one).
    Coverage,
    /// Experiment 8: retained vs σ per condition, a panel per normalisation and σ mode.
    Transformer,
}

/// One section of the page.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// The heading's id (`#anchor`).
    pub anchor: String,
    /// Its link in the navigation bar, if any.
    pub nav: Option<String>,
    /// The heading.
    pub heading: String,
    /// A paragraph under the heading (HTML).
    pub intro: Option<String>,
    /// The experiments whose results it shows.
    #[serde(default)]
    pub ids: Vec<String>,
    /// Experiments it shows another way (a comparison, a finding); `x*` covers every id starting
    /// with `x`. Named here so that they are not shown again at the end.
    #[serde(default)]
    pub covers: Vec<String>,
    /// Its figure.
    pub figure: Option<FigureKind>,
    /// The figure's caption (the heading when not given), without its number: the page numbers
    /// its figures ([`figure_numbers`]).
    pub caption: Option<String>,
    /// What it shows, in order.
    pub shows: Vec<Piece>,
}

impl Section {
    /// Whether it shows the result of experiment `id`.
    pub fn has(&self, id: &str) -> bool {
        self.ids.iter().any(|x| x == id)
            || self
                .covers
                .iter()
                .any(|c| c.strip_suffix('*').map_or(c == id, |p| id.starts_with(p)))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PageFile {
    more: Vec<String>,
    section: Vec<Section>,
}

/// The shipped page's sections, in order (their consistency is checked by a test).
pub fn sections() -> Vec<Section> {
    let file: PageFile = toml::from_str(PAGE).expect("page.toml parses (a test checks it)");
    file.section
}

/// The experiments the page shows under "More experiments" by choice (`page.toml`'s `more`).
pub fn more() -> Vec<String> {
    let file: PageFile = toml::from_str(PAGE).expect("page.toml parses (a test checks it)");
    file.more
}

/// Each section's figure number: the page's figures counted from 1 in page order, drawn or not,
/// so that a number cited in prose ("Figure 12 of the report") does not move with the results a
/// folder holds, and no two figures share one (captions are written without numbers).
pub fn figure_numbers(sections: &[Section]) -> Vec<Option<usize>> {
    let mut n = 0;
    sections
        .iter()
        .map(|s| {
            s.figure.map(|_| {
                n += 1;
                n
            })
        })
        .collect()
}

/// Whether one of `sections` shows the result of experiment `id`.
pub fn places(sections: &[Section], id: &str) -> bool {
    sections.iter().any(|s| s.has(id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_consistent_and_places_the_registrys_experiments() {
        let s = sections();
        let mut anchors: Vec<&str> = s.iter().map(|x| x.anchor.as_str()).collect();
        anchors.sort();
        anchors.dedup();
        assert_eq!(anchors.len(), s.len(), "unique anchors");
        // The page numbers its figures; a caption that numbers itself could repeat a number.
        assert!(
            s.iter()
                .filter_map(|x| x.caption.as_deref())
                .all(|c| !c.starts_with("Figure ")),
            "captions are written without their number"
        );
        let numbers = figure_numbers(&s);
        assert_eq!(
            numbers[0],
            Some(1),
            "the headline's figure is Figure 1, as in the README"
        );
        assert_eq!(
            numbers.iter().flatten().copied().collect::<Vec<_>>(),
            (1..=s.iter().filter(|x| x.figure.is_some()).count()).collect::<Vec<_>>()
        );
        for x in &s {
            assert_eq!(
                x.figure.is_some(),
                x.shows.contains(&Piece::Figure),
                "{}: a figure exactly where one is shown",
                x.anchor
            );
            assert_eq!(
                !x.ids.is_empty(),
                x.shows.contains(&Piece::Tables),
                "{}: tables exactly where there are ids",
                x.anchor
            );
        }
        // Every experiment of the registry has a place on the page but those page.toml leaves to
        // "More experiments" (registry order), and those are in the registry.
        let missing: Vec<&str> = ecnp_core::registry::ids()
            .filter(|id| !places(&s, id))
            .collect();
        assert_eq!(
            missing,
            more(),
            "page.toml's `more` is every experiment without a section"
        );
        assert!(
            places(&s, "exp5_attempts3")
                && places(&s, ecnp_core::tolerance::EXPERIMENT)
                && !places(&s, "exp9")
        );
        // Every claim beyond the paper is shown by a section that shows such claims of its
        // experiment: none is judged and then left off the page.
        let beyond = s
            .iter()
            .filter(|x| x.shows.contains(&Piece::ClaimsBeyond))
            .collect::<Vec<_>>();
        for c in crate::claims::ClaimsFile::builtin()
            .claim
            .iter()
            .filter(|c| c.beyond)
        {
            assert_eq!(
                beyond.iter().filter(|x| x.has(&c.experiment)).count(),
                1,
                "{}: shown once",
                c.text
            );
        }
    }
}
