//! A table of a report, written as Markdown (for the report) and CSV (for other tools).

use std::fmt::Write;

/// One table: a file stem, a title, column names and rows of already formatted cells.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    /// File stem of its CSV (`<name>.csv`).
    pub name: String,
    /// Heading in the report.
    pub title: String,
    /// A paragraph under the heading: what was measured and how.
    pub note: String,
    /// Column names.
    pub columns: Vec<String>,
    /// Rows, each as long as `columns`.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(name: &str, title: &str, columns: &[&str]) -> Self {
        Self {
            name: name.into(),
            title: title.into(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            ..Default::default()
        }
    }

    /// Appends a row; short rows are padded with empty cells, long ones cut.
    pub fn push(&mut self, mut row: Vec<String>) {
        row.resize(self.columns.len(), String::new());
        self.rows.push(row);
    }

    /// The table in GitHub Markdown, with its heading and note.
    pub fn markdown(&self) -> String {
        let mut s = format!("## {}\n\n", self.title);
        if !self.note.is_empty() {
            let _ = write!(s, "{}\n\n", self.note);
        }
        let esc = |c: &str| c.replace('|', "\\|");
        let _ = writeln!(
            s,
            "| {} |",
            self.columns
                .iter()
                .map(|c| esc(c))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "|{}", "---|".repeat(self.columns.len()));
        for row in &self.rows {
            let _ = writeln!(
                s,
                "| {} |",
                row.iter().map(|c| esc(c)).collect::<Vec<_>>().join(" | ")
            );
        }
        s.push('\n');
        s
    }

    /// The table as CSV (RFC 4180 quoting where a cell needs it).
    pub fn csv(&self) -> String {
        let quote = |c: &str| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.to_string()
            }
        };
        let line = |cells: &[String]| cells.iter().map(|c| quote(c)).collect::<Vec<_>>().join(",");
        let mut s = line(&self.columns);
        s.push('\n');
        for row in &self.rows {
            s.push_str(&line(row));
            s.push('\n');
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_csv_quote_what_needs_it() {
        let mut t = Table::new("t", "Title", &["a", "b"]);
        t.push(vec!["1|2".into(), "x, \"y\"".into()]);
        t.push(vec!["short".into()]);
        let md = t.markdown();
        assert!(md.starts_with("## Title\n\n| a | b |\n|---|---|\n"));
        assert!(md.contains("| 1\\|2 | x, \"y\" |"));
        assert!(md.contains("| short |  |"));
        assert_eq!(t.csv(), "a,b\n1|2,\"x, \"\"y\"\"\"\nshort,\n");
    }
}
