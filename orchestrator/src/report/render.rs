//! The report's forms. One list of tables (`Report::tables`: key, title, the contract's
//! records as columns and rows), each title written there once, gives the text, the Markdown and
//! the CSV; the JSON is the records themselves.

use serde::Serialize;

use super::{RankUnit, Report, Sided};

/// One table of the report: its key (in the JSON and the CSV's `table` column), its title, its
/// records as columns and rows, and the (key, text) lines that explain it, listed under it.
struct Table<'a> {
    key: &'static str,
    title: String,
    rows: store::QueryResult,
    under: &'a [(String, String)],
}

/// Flat records (the contract's) as columns and rows; the columns are the record's fields
/// whatever the data (an empty table has them too).
pub(crate) fn records<T: Serialize + Default>(rows: &[T]) -> store::QueryResult {
    let columns: Vec<String> = match serde_json::to_value(T::default()) {
        Ok(serde_json::Value::Object(m)) => m.keys().cloned().collect(),
        _ => Vec::new(),
    };
    let mut out = Vec::new();
    for r in rows {
        let serde_json::Value::Object(m) =
            serde_json::to_value(r).unwrap_or(serde_json::Value::Null)
        else {
            continue;
        };
        out.push(
            columns
                .iter()
                .map(|c| match m.get(c) {
                    None | Some(serde_json::Value::Null) => store::Value::Null,
                    Some(serde_json::Value::Number(n)) => n.as_i64().map_or_else(
                        || store::Value::Real(n.as_f64().unwrap_or(f64::NAN)),
                        store::Value::Integer,
                    ),
                    Some(serde_json::Value::String(s)) => store::Value::Text(s.clone()),
                    Some(serde_json::Value::Bool(b)) => store::Value::Integer(i64::from(*b)),
                    Some(other) => store::Value::Text(other.to_string()),
                })
                .collect(),
        );
    }
    store::QueryResult { columns, rows: out }
}

/// Several tables as one CSV: a leading column `lead` (each row's part), then the union of
/// the parts' columns, empty where a part has no such column.
pub(crate) fn union_csv(lead: &str, parts: &[(&str, &store::QueryResult)]) -> String {
    let mut columns = vec![lead.to_string()];
    for (_, q) in parts {
        for c in &q.columns {
            if !columns.contains(c) {
                columns.push(c.clone());
            }
        }
    }
    let mut rows = Vec::new();
    for (key, q) in parts {
        for r in &q.rows {
            let mut row = vec![store::Value::Null; columns.len()];
            row[0] = store::Value::Text((*key).into());
            for (c, v) in q.columns.iter().zip(r) {
                if let Some(i) = columns.iter().position(|x| x == c) {
                    row[i] = v.clone();
                }
            }
            rows.push(row);
        }
    }
    crate::tables::csv(&store::QueryResult { columns, rows })
}

/// The items of `v` where `keep` says so.
fn kept<T>(v: Vec<T>, keep: &[bool]) -> Vec<T> {
    v.into_iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(x, _)| x)
        .collect()
}

/// `q` without the columns that are empty throughout (the published values without
/// `--paper`, notes where none is needed): what a reader is shown.
pub(crate) fn shown(mut q: store::QueryResult) -> store::QueryResult {
    let keep: Vec<bool> = (0..q.columns.len())
        .map(|i| q.rows.iter().any(|r| r[i] != store::Value::Null))
        .collect();
    q.columns = kept(std::mem::take(&mut q.columns), &keep);
    q.rows = std::mem::take(&mut q.rows)
        .into_iter()
        .map(|r| kept(r, &keep))
        .collect();
    q
}

/// `q` in aligned columns, two spaces apart, the numeric ones to the right; numbers as in
/// the Markdown, a missing one `-`.
pub(crate) fn aligned(q: &store::QueryResult) -> String {
    let cells: Vec<Vec<String>> = q
        .rows
        .iter()
        .map(|r| r.iter().map(|v| crate::tables::readable(v, "-")).collect())
        .collect();
    let numeric: Vec<bool> = (0..q.columns.len())
        .map(|i| {
            q.rows
                .iter()
                .any(|r| matches!(r[i], store::Value::Integer(_) | store::Value::Real(_)))
        })
        .collect();
    crate::tables::aligned(&q.columns, &cells, &numeric, usize::MAX)
}

impl Report {
    /// Every table, titled, in the contract's order (the JSON's keys).
    fn tables(&self, sided: Sided) -> Vec<Table<'_>> {
        let side = match sided {
            Sided::Two => "two-sided p",
            Sided::One => "one-sided p, the paper's convention",
        };
        let t = |key, title: String, rows| Table {
            key,
            title,
            rows,
            under: &[],
        };
        vec![
            t(
                "success",
                "Table I: success of analysed trials (Laplace estimate, adjusted-Wald 95 % CI; both Mimic blocks pooled)".into(),
                records(&self.success),
            ),
            t(
                "success_tests",
                format!("Table II: N-1 chi-squared tests of success ({side})"),
                records(&self.success_tests),
            ),
            t(
                "time",
                "Table III: geometric mean completion time of successful trials, s (95 % CI, t on log times)".into(),
                records(&self.time),
            ),
            t(
                "time_tests",
                format!("Table IV: Welch t-tests on log completion times (unequal variances; {side})"),
                records(&self.time_tests),
            ),
            Table {
                key: "likert",
                title: "Likert: mean answer per item and controller (1-7; negative items as answered), 95 % t CI".into(),
                rows: records(&self.likert),
                // What each item asked, under its means.
                under: &self.items,
            },
            t(
                "likert_tests",
                format!("Likert: Welch t-tests per item ({side})"),
                records(&self.likert_tests),
            ),
            t(
                "rankings",
                "Tables V-VII: bystanders' first, second and third choices".into(),
                records(&self.rankings),
            ),
            t(
                "ranking_tests",
                match self.rank_unit {
                    RankUnit::Evaluator => "Tables V-VII: Friedman tests and Fisher's LSD on rank sums over evaluators (each one's mean rank per controller, ranked; two-sided p)".into(),
                    RankUnit::Ranking => "Tables V-VII: Friedman tests and Fisher's LSD on rank sums over rankings (each ranking a block: one person's rankings counted as independent, p too small; two-sided p)".into(),
                },
                records(&self.ranking_tests),
            ),
            t(
                "operators",
                "Within subjects: each operator's success rate, mean log time of successes (ln s) and mean answer per controller (Mimic's blocks pooled); mean over operators, 95 % t CI".into(),
                records(&self.operators),
            ),
            t(
                "operator_tests",
                format!("Within subjects: Friedman tests and paired t-tests over operators (Friedman upper tail; pairs {side})"),
                records(&self.operator_tests),
            ),
            t(
                "divergence",
                "Table VIII: KL(P || Q) over the hand structures".into(),
                records(&self.divergence),
            ),
        ]
    }

    /// The tables as text: each title, then its columns aligned (those empty throughout left
    /// out, as in the Markdown) or "no data", then the lines that explain it.
    pub fn render(&self, sided: Sided) -> String {
        let mut out = String::new();
        for (i, t) in self.tables(sided).into_iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            out.push_str(&t.title);
            out.push('\n');
            if t.rows.rows.is_empty() {
                out.push_str("no data\n");
            } else {
                out.push_str(&aligned(&shown(t.rows)));
            }
            for (key, text) in t.under {
                out.push_str(&format!("  {key}: {text}\n"));
            }
        }
        out
    }

    /// The tables as Markdown: a heading and a pipe table each, without the columns that are
    /// empty throughout (the published values without `--paper`, notes where none is needed).
    pub fn markdown(&self, sided: Sided) -> String {
        let mut out = String::from("# telestudy report\n");
        for t in self.tables(sided) {
            if t.rows.rows.is_empty() {
                out.push_str(&format!("\n## {}\n\n`{}`\n\nno data\n", t.title, t.key));
                continue;
            }
            let table = crate::tables::markdown(&shown(t.rows));
            out.push_str(&format!("\n## {}\n\n`{}`\n\n{table}", t.title, t.key));
            if !t.under.is_empty() {
                out.push('\n');
                for (key, text) in t.under {
                    out.push_str(&format!("- `{key}`: {text}\n"));
                }
            }
        }
        out
    }

    /// One CSV of every table: a leading `table` column (the JSON key), then the union of the
    /// tables' fields, empty where a table has no such field: one file, one read in R or pandas.
    pub fn csv(&self, sided: Sided) -> String {
        let tables = self.tables(sided);
        let parts: Vec<(&str, &store::QueryResult)> =
            tables.iter().map(|t| (t.key, &t.rows)).collect();
        union_csv("table", &parts)
    }

    /// The JSON contract: one key per table, each a list of the flat records (pretty printed,
    /// without a final newline).
    pub fn json(&self) -> serde_json::Result<String> {
        serde_json::to_string_pretty(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{DivergenceRow, SuccessRow};

    fn report() -> Report {
        let success = |task: &str, laplace| SuccessRow {
            task: task.into(),
            controller: "mimic".into(),
            n: 10,
            successes: 5,
            laplace,
            ci_low: laplace.map(|l| l - 0.1),
            ci_high: laplace.map(|l| l + 0.1),
            paper_laplace: None,
            paper_ci_low: None,
            paper_ci_high: None,
        };
        Report {
            success: vec![success("use", Some(0.5)), success("all", None)],
            success_tests: Vec::new(),
            time: Vec::new(),
            time_tests: Vec::new(),
            likert: Vec::new(),
            likert_tests: Vec::new(),
            rankings: Vec::new(),
            ranking_tests: Vec::new(),
            operators: Vec::new(),
            operator_tests: Vec::new(),
            divergence: vec![DivergenceRow {
                scope: "overall".into(),
                hand_p: "human, a".into(),
                hand_q: "mico".into(),
                kl: 0.25,
                paper_kl: None,
            }],
            rank_unit: RankUnit::Evaluator,
            items: vec![("q1".into(), "I felt in control of the robot.".into())],
        }
    }

    #[test]
    fn one_csv_holds_every_table_under_the_union_of_their_fields() {
        let csv = report().csv(Sided::Two);
        let lines: Vec<&str> = csv.lines().collect();
        // Every table's fields, the empty tables' too: the same columns whatever the data.
        assert_eq!(
            lines[0],
            "table,task,controller,n,successes,laplace,ci_low,ci_high,paper_laplace,\
             paper_ci_low,paper_ci_high,subject,test,a,b,unit,n_units,statistic,df,p,sided,note,\
             paper_p,paper_sided,mean,kind,paper_mean,criterion,first,second,third,measure,\
             operators,scope,hand_p,hand_q,kl,paper_kl"
        );
        let empty = ",".repeat(30);
        assert_eq!(
            lines[1],
            format!("success,use,mimic,10,5,0.5,0.4,0.6{empty}")
        );
        assert_eq!(lines[2], format!("success,all,mimic,10,5,,,{empty}"));
        assert!(lines[3].starts_with("divergence,,,,"), "{}", lines[3]);
        assert!(
            lines[3].ends_with(",overall,\"human, a\",mico,0.25,"),
            "{}",
            lines[3]
        );
        assert_eq!(lines[3].matches(',').count(), 38, "{}", lines[3]);
        assert_eq!(lines.len(), 4);
    }

    #[test]
    fn markdown_heads_every_table_and_drops_columns_empty_throughout() {
        let md = report().markdown(Sided::One);
        assert!(md.contains("## Table II: N-1 chi-squared tests of success (one-sided p"));
        assert!(md.contains("| task | controller | n | successes | laplace | ci_low | ci_high |\n"));
        assert!(md.contains("| all | mimic | 10 | 5 | – | – | – |\n"));
        assert!(!md.contains("paper_"));
        assert_eq!(md.matches("\n## ").count(), 11);
        assert!(md.contains("`time`\n\nno data\n"));
        // The items only under a Likert table that has rows.
        assert!(!md.contains("q1"));
    }

    #[test]
    fn the_text_has_the_markdowns_titles_and_columns_aligned() {
        let r = report();
        let text = r.render(Sided::Two);
        let md = r.markdown(Sided::Two);
        let titles: Vec<&str> = md.lines().filter_map(|l| l.strip_prefix("## ")).collect();
        assert_eq!(titles.len(), 11);
        for title in titles {
            assert!(text.contains(&format!("{title}\n")), "{title}: {text}");
        }
        assert!(
            text.starts_with(
                "Table I: success of analysed trials (Laplace estimate, adjusted-Wald 95 % CI; \
             both Mimic blocks pooled)\n\
             task  controller   n  successes  laplace  ci_low  ci_high\n\
             use   mimic       10          5   0.5000  0.4000   0.6000\n\
             all   mimic       10          5        -       -        -\n\
             \nTable II: N-1 chi-squared tests of success (two-sided p)\nno data\n"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "95 % t CI\nno data\n  q1: I felt in control of the robot.\n\nLikert: Welch"
            ),
            "{text}"
        );
        assert!(
            text.ends_with(
                "scope    hand_p    hand_q      kl\n\
             overall  human, a  mico    0.2500\n"
            ),
            "{text}"
        );
    }
}
