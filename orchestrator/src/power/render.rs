//! `telestudy power`'s forms: text (the settings, then one row per test with its power at each
//! n and its smallest n for 80 % and 90 %), JSON (the whole [`PowerReport`]) and CSV (the long
//! rows and the smallest n in one file, a leading `section` column saying which).

use super::{PowerReport, PowerRow, SmallestRow};
use crate::report::render::{aligned, records, shown, union_csv};
use crate::report::Sided;

impl PowerReport {
    /// The lines that say what was simulated.
    fn header(&self) -> String {
        let c = &self.config;
        let d = &self.design;
        let e = &self.effects;
        let mut out = format!(
            "power: {} replicates a point, alpha {}, {} p, seed {}\n",
            c.replicates,
            c.alpha,
            match c.sided {
                Sided::Two => "two-sided",
                Sided::One => "one-sided (in the direction of the effect)",
            },
            c.seed
        );
        out.push_str(&format!("effects: {}\n", e.source));
        out.push_str(&format!(
            "design: analysed trials per operator and task mimic {}, knitro {}, intent {}; tasks {}; {} sets a task per evaluator\n",
            d.trials[0],
            d.trials[1],
            d.trials[2],
            d.tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(", "),
            d.sets_per_task
        ));
        for (what, s) in [
            ("success", e.success_shares),
            ("log time", e.time_shares),
            ("answers", e.likert_shares),
        ] {
            out.push_str(&format!(
                "between operators, {what}: {:.3} of the latent variance shared by the controllers, {:.3} per controller\n",
                s.operator, s.operator_controller
            ));
        }
        for r in &e.ranks {
            out.push_str(&format!(
                "between evaluators, {}: sigma_v {:.3} (per-set noise 1)\n",
                r.criterion, r.sigma_v
            ));
        }
        for a in &e.assumptions {
            out.push_str(&format!("assumed: {a}\n"));
        }
        out
    }

    /// One row per test: its key, its power at each n of its side, its smallest n.
    fn wide(&self, side_n: &[usize], rows: &[&SmallestRow]) -> store::QueryResult {
        let mut columns: Vec<String> = ["table", "subject", "task", "test", "a", "b", "unit"]
            .map(String::from)
            .to_vec();
        columns.extend(side_n.iter().map(|n| format!("n={n}")));
        columns.extend(["n_80", "n_90", "paper_p", "paper_sided", "note"].map(String::from));
        let text = |s: &str| store::Value::Text(s.to_string());
        let opt_n =
            |n: Option<usize>| n.map_or(store::Value::Null, |n| store::Value::Integer(n as i64));
        let out = rows
            .iter()
            .map(|s| {
                let k = &s.key;
                let mut row = vec![
                    text(k.table),
                    text(&k.subject),
                    text(&k.task),
                    text(k.test),
                    text(&k.a),
                    text(&k.b),
                    text(k.unit.name()),
                ];
                for n in side_n {
                    let p = self.power.iter().find(|p| p.n == *n && p.key == s.key);
                    row.push(p.map_or(store::Value::Null, |p| store::Value::Real(p.power)));
                }
                row.push(opt_n(s.n_80));
                row.push(opt_n(s.n_90));
                row.push(s.paper_p.map_or(store::Value::Null, store::Value::Real));
                row.push(s.paper_sided.map_or(store::Value::Null, text));
                row.push(s.note.as_deref().map_or(store::Value::Null, text));
                row
            })
            .collect();
        store::QueryResult { columns, rows: out }
    }

    /// The text form.
    pub fn render(&self) -> String {
        let mut out = self.header();
        for (title, grid, operators) in [
            (
                "Operator tests (n = operators)",
                &self.config.operators,
                true,
            ),
            (
                "Rank tests (n = evaluators)",
                &self.config.bystanders,
                false,
            ),
        ] {
            let rows: Vec<&SmallestRow> = self
                .smallest_n
                .iter()
                .filter(|s| (s.key.table != "ranking_tests") == operators)
                .collect();
            out.push_str(&format!(
                "\n{title}: power at each n, smallest n for 80 % and 90 %\n"
            ));
            if rows.is_empty() {
                out.push_str("no tests\n");
            } else {
                out.push_str(&aligned(&shown(self.wide(grid, &rows))));
            }
        }
        out
    }

    /// The CSV form: a `section` column ("power" or "smallest_n"), then the union of the
    /// fields.
    pub fn csv(&self) -> String {
        let (power, smallest) = (
            records::<PowerRow>(&self.power),
            records::<SmallestRow>(&self.smallest_n),
        );
        union_csv("section", &[("power", &power), ("smallest_n", &smallest)])
    }
}
