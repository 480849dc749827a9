//! Query results as text: aligned tables, CSV (RFC 4180), JSON; the contract views; the demo's
//! summary.

use store::{Cell, QueryResult, Store, StoreError, Value};

fn text(v: &Value) -> String {
    let mut s = String::new();
    push_text(&mut s, v.cell());
    s
}

/// How a query's result is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Aligned columns under a header, then the row count.
    Table,
    /// RFC 4180 with a header; NULL is an empty field, blobs are hex.
    Csv,
    /// An array of objects, one per row, keys in the columns' order.
    Json,
}

/// Rows a table holds back to set its column widths; later rows keep those widths (a wider
/// cell only pushes the rest of its line): the table streams like the other formats.
pub const TABLE_SAMPLE: usize = 1000;

/// Why a streamed result could not be written whole.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("stopped by {0}")]
    Stopped(&'static str),
}

/// Whether to stop between rows, and why (a signal's name).
pub type Stop<'a> = &'a dyn Fn() -> Option<&'static str>;

/// Writes a result as its rows come ([`store::RowSink`]): memory stays flat whatever its size
/// (the table holds back its first [`TABLE_SAMPLE`] rows).
pub struct RowWriter<'a, W: std::io::Write> {
    out: W,
    format: Format,
    columns: Vec<String>,
    rows: u64,
    line: String,
    held: Vec<Vec<String>>,
    width: Option<Vec<usize>>,
    stop: Option<Stop<'a>>,
}

impl<'a, W: std::io::Write> RowWriter<'a, W> {
    pub fn new(out: W, format: Format) -> Self {
        RowWriter {
            out,
            format,
            columns: Vec::new(),
            rows: 0,
            line: String::new(),
            held: Vec::new(),
            width: None,
            stop: None,
        }
    }

    /// Asks `stop` before every row; a reason ends the writing with [`WriteError::Stopped`].
    pub fn stopping(mut self, stop: Stop<'a>) -> Self {
        self.stop = Some(stop);
        self
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Writes what the format puts after the last row and flushes; returns the output.
    pub fn finish(mut self) -> Result<W, WriteError> {
        match self.format {
            Format::Table => {
                if self.width.is_none() {
                    self.release()?;
                }
                let n = self.rows;
                writeln!(self.out, "({n} row{})", if n == 1 { "" } else { "s" })?;
            }
            Format::Csv => {}
            Format::Json if self.rows == 0 => self.out.write_all(b"[]\n")?,
            Format::Json => self.out.write_all(b"\n]\n")?,
        }
        self.out.flush()?;
        Ok(self.out)
    }

    /// The table's widths from the rows held back; writes the header and them.
    fn release(&mut self) -> std::io::Result<()> {
        let held = std::mem::take(&mut self.held);
        let width = widths(&self.columns, &held, 60);
        let right = vec![false; width.len()];
        self.out
            .write_all(line(&self.columns, &width, &right).as_bytes())?;
        for r in &held {
            self.out.write_all(line(r, &width, &right).as_bytes())?;
        }
        self.width = Some(width);
        Ok(())
    }
}

impl<W: std::io::Write> store::RowSink for RowWriter<'_, W> {
    type Error = WriteError;

    fn columns(&mut self, names: &[String]) -> Result<(), WriteError> {
        self.columns = names.to_vec();
        if self.format == Format::Csv {
            self.line.clear();
            for (i, c) in names.iter().enumerate() {
                if i > 0 {
                    self.line.push(',');
                }
                push_csv(&mut self.line, c);
            }
            self.line.push('\n');
            self.out.write_all(self.line.as_bytes())?;
        }
        Ok(())
    }

    fn csv_line(&mut self, line: &str) -> Result<(), WriteError> {
        if let Some(why) = self.stop.and_then(|stop| stop()) {
            return Err(WriteError::Stopped(why));
        }
        if self.format != Format::Csv {
            return self.row(&[Cell::Text(line)]);
        }
        self.out.write_all(line.as_bytes())?;
        self.out.write_all(b"\n")?;
        self.rows += 1;
        Ok(())
    }

    fn row(&mut self, cells: &[Cell<'_>]) -> Result<(), WriteError> {
        if let Some(why) = self.stop.and_then(|stop| stop()) {
            return Err(WriteError::Stopped(why));
        }
        self.line.clear();
        match self.format {
            Format::Csv => {
                for (i, c) in cells.iter().enumerate() {
                    if i > 0 {
                        self.line.push(',');
                    }
                    match c {
                        Cell::Text(t) => push_csv(&mut self.line, t),
                        c => push_text(&mut self.line, *c),
                    }
                }
                self.line.push('\n');
                self.out.write_all(self.line.as_bytes())?;
            }
            Format::Json => {
                let obj: serde_json::Map<String, serde_json::Value> = self
                    .columns
                    .iter()
                    .zip(cells)
                    .map(|(c, v)| (c.clone(), json_value(*v)))
                    .collect();
                let pretty = serde_json::to_string_pretty(&obj).map_err(std::io::Error::other)?;
                self.line
                    .push_str(if self.rows == 0 { "[\n" } else { ",\n" });
                for (i, l) in pretty.lines().enumerate() {
                    if i > 0 {
                        self.line.push('\n');
                    }
                    self.line.push_str("  ");
                    self.line.push_str(l);
                }
                self.out.write_all(self.line.as_bytes())?;
            }
            Format::Table => match &self.width {
                // Past the sample: straight into the line, laid out as `line` does (left
                // aligned, two spaces apart, no trailing blanks), with no String per cell.
                Some(width) => {
                    for (i, (c, w)) in cells.iter().zip(width).enumerate() {
                        if i > 0 {
                            self.line.push_str("  ");
                        }
                        let start = self.line.len();
                        table_cell(&mut self.line, *c);
                        let n = self.line[start..].chars().count();
                        self.line
                            .extend(std::iter::repeat_n(' ', w.saturating_sub(n)));
                    }
                    self.line.truncate(self.line.trim_end().len());
                    self.line.push('\n');
                    self.out.write_all(self.line.as_bytes())?;
                }
                None => {
                    let r: Vec<String> = cells
                        .iter()
                        .map(|c| {
                            let mut s = String::new();
                            table_cell(&mut s, *c);
                            s
                        })
                        .collect();
                    self.held.push(r);
                    if self.held.len() == TABLE_SAMPLE {
                        self.release()?;
                    }
                }
            },
        }
        self.rows += 1;
        Ok(())
    }
}

/// A table's cell: NULL spelled out (an empty cell would read as an empty text).
fn table_cell(buf: &mut String, c: Cell<'_>) {
    match c {
        Cell::Null => buf.push_str("NULL"),
        c => push_text(buf, c),
    }
}

fn push_text(buf: &mut String, c: Cell<'_>) {
    use std::fmt::Write as _;
    match c {
        Cell::Null => {}
        Cell::Integer(i) => {
            let _ = write!(buf, "{i}");
        }
        // Shortest text that reads back as the same double.
        Cell::Real(f) => {
            let _ = write!(buf, "{f:?}");
        }
        Cell::Text(s) => buf.push_str(s),
        Cell::Blob(b) => {
            for x in b {
                let _ = write!(buf, "{x:02x}");
            }
        }
    }
}

fn push_csv(buf: &mut String, s: &str) {
    if s.contains([',', '"', '\n', '\r']) {
        buf.push('"');
        buf.push_str(&s.replace('"', "\"\""));
        buf.push('"');
    } else {
        buf.push_str(s);
    }
}

fn json_value(c: Cell<'_>) -> serde_json::Value {
    match c {
        Cell::Null => serde_json::Value::Null,
        Cell::Integer(i) => i.into(),
        Cell::Real(f) => serde_json::Number::from_f64(f)
            .map_or(serde_json::Value::Null, serde_json::Value::Number),
        Cell::Text(s) => s.into(),
        Cell::Blob(_) => {
            let mut s = String::new();
            push_text(&mut s, c);
            s.into()
        }
    }
}

/// A collected result in `format`.
pub fn render(q: &QueryResult, format: Format) -> String {
    use store::RowSink as _;
    let mut w = RowWriter::new(Vec::new(), format);
    let written = w.columns(&q.columns).and_then(|()| {
        q.rows.iter().try_for_each(|r| {
            let cells: Vec<Cell<'_>> = r.iter().map(Value::cell).collect();
            w.row(&cells)
        })
    });
    // Writing into memory cannot fail, nor can a writer with no stop.
    let out = written.and_then(|()| w.finish()).unwrap_or_default();
    String::from_utf8_lossy(&out).into_owned()
}

/// An aligned table with a header.
pub fn table(q: &QueryResult) -> String {
    render(q, Format::Table)
}

/// CSV with a header; NULL is an empty field, blobs are hex.
pub fn csv(q: &QueryResult) -> String {
    render(q, Format::Csv)
}

/// A JSON array of objects, one per row.
pub fn json(q: &QueryResult) -> String {
    render(q, Format::Json)
}

fn widths(columns: &[String], cells: &[Vec<String>], cap: usize) -> Vec<usize> {
    let mut width: Vec<usize> = columns.iter().map(|c| c.chars().count()).collect();
    for r in cells {
        for (w, c) in width.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count().min(cap));
        }
    }
    width
}

fn line(r: &[String], width: &[usize], right: &[bool]) -> String {
    let mut s = r
        .iter()
        .zip(width.iter().zip(right))
        .map(|(c, (w, right))| {
            if *right {
                format!("{c:>w$}")
            } else {
                format!("{c:<w$}")
            }
        })
        .collect::<Vec<_>>()
        .join("  ");
    s.truncate(s.trim_end().len());
    s.push('\n');
    s
}

/// A header and rows as aligned columns, two spaces apart: left-aligned, or right-aligned
/// where `right` says; a cell wider than `cap` widens its column only to `cap`.
pub fn aligned(columns: &[String], cells: &[Vec<String>], right: &[bool], cap: usize) -> String {
    let width = widths(columns, cells, cap);
    let mut out = line(columns, &width, right);
    for r in cells {
        out.push_str(&line(r, &width, right));
    }
    out
}

/// A value for a reader (Markdown, the report's text): NULL is `null`, reals with four
/// decimals (very small ones in scientific notation, so that a p of 3e-7 does not read as 0).
pub fn readable(v: &Value, null: &str) -> String {
    match v {
        Value::Null => null.to_string(),
        Value::Real(f) if *f != 0.0 && f.abs() < 1e-3 => format!("{f:.2e}"),
        Value::Real(f) => format!("{f:.4}"),
        v => text(v),
    }
}

/// A Markdown (GFM) pipe table; NULL is "–", numbers [`readable`].
pub fn markdown(q: &QueryResult) -> String {
    let cell = |v: &Value| readable(v, "–").replace('|', "\\|").replace('\n', " ");
    let line = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
    let mut out = line(q.columns.clone());
    out.push_str(&line(q.columns.iter().map(|_| "---".to_string()).collect()));
    for r in &q.rows {
        out.push_str(&line(r.iter().map(cell).collect()));
    }
    out
}

fn geometric_mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x.ln()).sum::<f64>() / v.len() as f64).exp())
}

/// The demo's summary: success and geometric mean completion time of successful trials per
/// controller and task, mean Likert answer (negative items reversed), mean rank per criterion.
pub fn summary(store: &Store) -> Result<String, StoreError> {
    let q = store.analysed_trials()?;
    let mut cells: std::collections::BTreeMap<(String, String), (u32, u32, Vec<f64>)> =
        Default::default();
    for r in &q.rows {
        let (Value::Text(c), Value::Text(t)) = (&r[0], &r[1]) else {
            continue;
        };
        let success = r[2] == Value::Integer(1);
        for key in [(c.clone(), t.clone()), (c.clone(), "all".into())] {
            let e = cells.entry(key).or_default();
            e.0 += 1;
            if success {
                e.1 += 1;
                if let Value::Real(s) = r[3] {
                    e.2.push(s);
                }
            }
        }
    }
    let mut out =
        String::from("controller task       trials  success   geo. mean time (successes)\n");
    for ((c, t), (n, s, times)) in &cells {
        out.push_str(&format!(
            "{c:<10} {t:<9} {n:>7} {:>7.0} %   {}\n",
            100.0 * f64::from(*s) / f64::from((*n).max(1)),
            geometric_mean(times).map_or("-".into(), |g| format!("{g:.1} s"))
        ));
    }
    let points = study::session::frozen_protocol(store).map_or(7, |p| p.questionnaire.points);
    let likert = store.likert_means(points)?;
    out.push_str(&format!("\nLikert (1-{points}, negative items reversed): "));
    out.push_str(
        &likert
            .rows
            .iter()
            .map(|r| {
                format!(
                    "{} {:.2} (n={})",
                    text(&r[0]),
                    match r[1] {
                        Value::Real(f) => f,
                        _ => 0.0,
                    },
                    text(&r[2])
                )
            })
            .collect::<Vec<_>>()
            .join(", "),
    );
    let ranks = store.mean_ranks()?;
    if !ranks.rows.is_empty() {
        out.push_str("\nmean bystander rank (1 best):");
        let mut last = String::new();
        for r in &ranks.rows {
            let c = text(&r[0]);
            if c != last {
                out.push_str(&format!("\n  {c:<16}"));
                last = c;
            }
            out.push_str(&format!(
                " {} {:.2}",
                text(&r[1]),
                match r[2] {
                    Value::Real(f) => f,
                    _ => 0.0,
                }
            ));
        }
    }
    out.push('\n');
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_what_needs_it_and_keeps_doubles_exact() {
        let q = QueryResult {
            columns: vec!["a".into(), "b,c".into()],
            rows: vec![vec![Value::Real(0.1), Value::Text("say \"hi\"".into())]],
        };
        assert_eq!(csv(&q), "a,\"b,c\"\n0.1,\"say \"\"hi\"\"\"\n");
        assert!(table(&q).contains("(1 row)\n"));
        assert!(json(&q).contains("\"b,c\": \"say \\\"hi\\\"\""));
    }

    #[test]
    fn markdown_escapes_pipes_and_keeps_small_numbers_readable() {
        let q = QueryResult {
            columns: vec!["what".into(), "p".into(), "n".into()],
            rows: vec![
                vec![
                    Value::Text("a|b".into()),
                    Value::Real(3e-7),
                    Value::Integer(4),
                ],
                vec![Value::Null, Value::Real(0.25), Value::Null],
            ],
        };
        assert_eq!(
            markdown(&q),
            "| what | p | n |\n| --- | --- | --- |\n| a\\|b | 3.00e-7 | 4 |\n| – | 0.2500 | – |\n"
        );
    }

    #[test]
    fn json_streams_as_one_pretty_array() {
        let q = QueryResult {
            columns: vec!["n".into(), "s".into(), "x".into()],
            rows: (0..3)
                .map(|i| vec![Value::Integer(i), Value::Text(format!("r{i}")), Value::Null])
                .collect(),
        };
        let whole: Vec<serde_json::Value> = (0..3)
            .map(|i| serde_json::json!({"n": i, "s": format!("r{i}"), "x": null}))
            .collect();
        let mut want = serde_json::to_string_pretty(&whole).unwrap();
        want.push('\n');
        assert_eq!(json(&q), want);
        let empty = QueryResult {
            columns: vec!["n".into()],
            rows: vec![],
        };
        assert_eq!(json(&empty), "[]\n");
    }

    #[test]
    fn a_table_sets_its_widths_from_its_first_rows_then_streams() {
        use store::RowSink as _;
        let mut w = RowWriter::new(Vec::new(), Format::Table);
        w.columns(&["v".into()]).unwrap();
        for i in 0..TABLE_SAMPLE {
            w.row(&[Cell::Integer(i as i64 % 10)]).unwrap();
        }
        // Held back until the sample is full, then written: nothing waits for the end.
        assert!(!w.out.is_empty());
        w.row(&[Cell::Text("wider than the rest")]).unwrap();
        let out = String::from_utf8(w.finish().unwrap()).unwrap();
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines[0], "v");
        assert_eq!(lines[TABLE_SAMPLE + 1], "wider than the rest");
        assert_eq!(lines.last(), Some(&"(1001 rows)"));
    }

    #[test]
    fn a_streamed_table_row_is_laid_out_as_a_held_one() {
        use store::RowSink as _;
        let cols: Vec<String> = ["n", "x", "name", "maybe"].map(String::from).to_vec();
        let cell = |i: usize, k: usize| match k {
            0 => Cell::Integer((i % 100) as i64 - 7),
            1 => Cell::Real((i % 300) as f64 / 3.0),
            2 => Cell::Text(["é", "tab\t", "trailing  ", ""][i % 4]),
            _ => [Cell::Null, Cell::Blob(&[0xab, 1])][i % 2],
        };
        let n = TABLE_SAMPLE + 50;
        let mut w = RowWriter::new(Vec::new(), Format::Table);
        w.columns(&cols).unwrap();
        let mut held = Vec::new();
        for i in 0..n {
            let cells: Vec<Cell<'_>> = (0..4).map(|k| cell(i, k)).collect();
            w.row(&cells).unwrap();
            held.push(
                cells
                    .iter()
                    .map(|c| {
                        let mut s = String::new();
                        table_cell(&mut s, *c);
                        s
                    })
                    .collect::<Vec<_>>(),
            );
        }
        // The rows past the sample are no wider, so one layout of all of them is the same.
        let mut want = aligned(&cols, &held, &[false; 4], 60);
        want.push_str(&format!("({n} rows)\n"));
        assert_eq!(String::from_utf8(w.finish().unwrap()).unwrap(), want);
    }

    #[test]
    fn a_stop_ends_the_writing_between_rows() {
        use store::RowSink as _;
        let stopped = std::cell::Cell::new(false);
        let stop = || stopped.get().then_some("SIGTERM");
        let mut w = RowWriter::new(Vec::new(), Format::Csv).stopping(&stop);
        w.columns(&["v".into()]).unwrap();
        w.csv_line("1").unwrap();
        stopped.set(true);
        let e = w.csv_line("2").unwrap_err();
        assert_eq!(e.to_string(), "stopped by SIGTERM");
        assert!(matches!(
            w.row(&[Cell::Integer(3)]),
            Err(WriteError::Stopped(_))
        ));
        assert_eq!(w.rows(), 1);
    }

    #[test]
    fn json_keeps_the_columns_order() {
        let q = QueryResult {
            columns: vec!["z".into(), "a".into()],
            rows: vec![vec![Value::Integer(1), Value::Integer(2)]],
        };
        let j = json(&q);
        assert!(j.find("\"z\"") < j.find("\"a\""), "{j}");
    }
}
