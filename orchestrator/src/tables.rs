//! Query results as text: aligned tables, CSV (RFC 4180), JSON; the contract views; the demo's
//! summary.

use store::{QueryResult, Store, StoreError, Value};

fn text(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::Integer(i) => i.to_string(),
        // Shortest text that reads back as the same double.
        Value::Real(f) => format!("{f:?}"),
        Value::Text(s) => s.clone(),
        Value::Blob(b) => b.iter().map(|x| format!("{x:02x}")).collect(),
    }
}

/// An aligned table with a header.
pub fn table(q: &QueryResult) -> String {
    let cells: Vec<Vec<String>> = q
        .rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|v| match v {
                    Value::Null => "NULL".into(),
                    v => text(v),
                })
                .collect()
        })
        .collect();
    let right = vec![false; q.columns.len()];
    let mut out = aligned(&q.columns, &cells, &right, 60);
    let n = q.rows.len();
    out.push_str(&format!("({n} row{})\n", if n == 1 { "" } else { "s" }));
    out
}

/// A header and rows as aligned columns, two spaces apart: left-aligned, or right-aligned
/// where `right` says; a cell wider than `cap` widens its column only to `cap`.
pub fn aligned(columns: &[String], cells: &[Vec<String>], right: &[bool], cap: usize) -> String {
    let mut width: Vec<usize> = columns.iter().map(|c| c.chars().count()).collect();
    for r in cells {
        for (w, c) in width.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count().min(cap));
        }
    }
    let line = |r: &[String]| {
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
    };
    let mut out = line(columns);
    for r in cells {
        out.push_str(&line(r));
    }
    out
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// CSV with a header; NULL is an empty field, blobs are hex.
pub fn csv(q: &QueryResult) -> String {
    let mut out = q
        .columns
        .iter()
        .map(|c| csv_field(c))
        .collect::<Vec<_>>()
        .join(",");
    out.push('\n');
    for r in &q.rows {
        out.push_str(
            &r.iter()
                .map(|v| csv_field(&text(v)))
                .collect::<Vec<_>>()
                .join(","),
        );
        out.push('\n');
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

/// A JSON array of objects, one per row.
pub fn json(q: &QueryResult) -> String {
    let rows: Vec<serde_json::Value> = q
        .rows
        .iter()
        .map(|r| {
            let obj: serde_json::Map<String, serde_json::Value> = q
                .columns
                .iter()
                .zip(r)
                .map(|(c, v)| {
                    let j = match v {
                        Value::Null => serde_json::Value::Null,
                        Value::Integer(i) => (*i).into(),
                        Value::Real(f) => serde_json::Number::from_f64(*f)
                            .map_or(serde_json::Value::Null, serde_json::Value::Number),
                        Value::Text(s) => s.clone().into(),
                        Value::Blob(_) => text(v).into(),
                    };
                    (c.clone(), j)
                })
                .collect();
            serde_json::Value::Object(obj)
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&rows).unwrap_or_else(|_| "[]".into());
    s.push('\n');
    s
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
    fn json_keeps_the_columns_order() {
        let q = QueryResult {
            columns: vec!["z".into(), "a".into()],
            rows: vec![vec![Value::Integer(1), Value::Integer(2)]],
        };
        let j = json(&q);
        assert!(j.find("\"z\"") < j.find("\"a\""), "{j}");
    }
}
