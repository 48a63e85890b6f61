//! A plain table (title, notes, header, rows) rendered as terminal text or Markdown via `tabled`.

use tabled::builder::Builder;
use tabled::settings::Style;

/// A table ready to print.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    /// Title line.
    pub title: String,
    /// Lines printed under the title: preset, seeds, data sizes, what the preset changed.
    pub notes: Vec<String>,
    /// Column names.
    pub header: Vec<String>,
    /// Cells, row by row.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    fn grid(&self) -> Builder {
        let mut b = Builder::default();
        b.push_record(self.header.clone());
        for r in &self.rows {
            b.push_record(r.clone());
        }
        b
    }

    /// Whether it has columns (a table of notes only, such as a summary, has none).
    fn has_grid(&self) -> bool {
        !self.header.is_empty() || !self.rows.is_empty()
    }

    /// Terminal text.
    pub fn to_text(&self) -> String {
        let mut s = format!("{}\n", self.title);
        for n in &self.notes {
            s.push_str(&format!("  {n}\n"));
        }
        if self.has_grid() {
            s.push_str(&self.grid().build().with(Style::sharp()).to_string());
            s.push('\n');
        }
        s
    }

    /// Markdown (a `###` heading, the notes as a list, a pipe table).
    pub fn to_markdown(&self) -> String {
        let mut s = format!("### {}\n\n", self.title);
        for n in &self.notes {
            s.push_str(&format!("- {n}\n"));
        }
        if !self.notes.is_empty() {
            s.push('\n');
        }
        if self.has_grid() {
            s.push_str(&self.grid().build().with(Style::markdown()).to_string());
            s.push_str("\n\n");
        }
        s
    }
}

/// `x` to `digits` significant figures, in plain notation where that takes fewer than 16 digits
/// before the point, else in scientific notation (`significant(0.4264, 6)` = `0.426400`).
pub fn significant(x: f64, digits: usize) -> String {
    let digits = digits.max(1);
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let exponent = x.abs().log10().floor() as i32;
    if !(-6..16).contains(&exponent) {
        return format!("{:.*e}", digits - 1, x);
    }
    let decimals = digits as i32 - 1 - exponent;
    if decimals >= 0 {
        format!("{:.*}", decimals as usize, x)
    } else {
        let scale = 10f64.powi(-decimals);
        format!("{:.0}", (x / scale).round() * scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_figures() {
        for (x, want) in [
            (0.4264, "0.426400"),
            (64.0, "64.0000"),
            (1234567.0, "1234570"),
            (-0.000123456789, "-0.000123457"),
            (1.5e20, "1.50000e20"),
            (0.0, "0"),
        ] {
            assert_eq!(significant(x, 6), want, "{x}");
        }
        assert_eq!(significant(2.0f64.sqrt(), 3), "1.41");
    }

    #[test]
    fn renders_both_ways() {
        let t = Table {
            title: "T".into(),
            notes: vec!["n".into()],
            header: vec!["a".into(), "b".into()],
            rows: vec![vec!["1".into(), "2".into()]],
        };
        let md = t.to_markdown();
        assert!(md.starts_with("### T\n\n- n\n\n| a | b |"), "{md}");
        assert!(t.to_text().contains("│ 1 │ 2 │"), "{}", t.to_text());
    }
}
