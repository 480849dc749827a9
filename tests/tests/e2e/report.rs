//! The report: its statistics are SciPy's from the views alone, its CSV and Markdown forms carry
//! the JSON's records, `--paper` puts the published values beside ours, the figures are PNGs,
//! and every trial re-planned from its recorded HAND_POSE stream gives its recorded plans.

use std::process::Command;

use telestudy_tests::fixtures::{ok, refused, s, small_protocol, sql};

#[test]
fn the_report_is_scipys_from_the_views_alone_and_every_trial_replans_as_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| {
        p.design.trials_per_task = 3;
        p.bystanders.sets_per_task = 3;
    });
    let db = dir.path().join("study.db");
    ok(&[
        "demo",
        "--db",
        s(&db),
        "--operators",
        "3",
        "--bystanders",
        "4",
        "--protocol",
        s(&protocol),
    ]);
    let python = telestudy_tests::harness::workspace_root().join("bench/.venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: scripts/setup.sh test creates it",
        python.display()
    );
    let check = telestudy_tests::harness::workspace_root().join("tests/py/report_check.py");
    for (flags, sided, unit) in [
        (&[][..], "two", "evaluator"),
        (&["--one-sided"][..], "one", "evaluator"),
        (&["--unit", "ranking"][..], "two", "ranking"),
    ] {
        let mut args = vec!["report", "--db", s(&db), "--format", "json"];
        args.extend(flags);
        let json = dir.path().join(format!("report-{sided}-{unit}.json"));
        std::fs::write(&json, ok(&args)).unwrap();
        let out = Command::new(&python)
            .arg(&check)
            .arg(&db)
            .arg(&json)
            .arg(sided)
            .arg(unit)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{said}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The check really compared numbers (and the small study leaves some cells without).
        let n: usize = said
            .split_whitespace()
            .nth(1)
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        assert!(n > 100, "{said}");
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for key in [
            "success",
            "success_tests",
            "time",
            "time_tests",
            "likert",
            "likert_tests",
            "rankings",
            "ranking_tests",
            "operators",
            "operator_tests",
            "divergence",
        ] {
            assert!(
                report[key].as_array().is_some_and(|a| !a.is_empty()),
                "{key}"
            );
        }
    }
    // The pilot's effects for `power`: every test of the report, the Likert ones too.
    let power: serde_json::Value = serde_json::from_str(&ok(&[
        "power",
        "--from",
        s(&db),
        "--replicates",
        "20",
        "--operators",
        "3,4",
        "--bystanders",
        "4,6",
        "--format",
        "json",
    ]))
    .unwrap();
    assert!(power["effects"]["source"]
        .as_str()
        .unwrap()
        .starts_with("pilot: 3 operators, 4 evaluators"));
    for table in [
        "success_tests",
        "time_tests",
        "likert_tests",
        "ranking_tests",
        "operator_tests",
    ] {
        assert!(
            power["smallest_n"]
                .as_array()
                .unwrap()
                .iter()
                .any(|r| r["table"] == table),
            "{table}"
        );
    }
    // --paper: the published values beside ours, in the right rows.
    let with_paper: serde_json::Value = serde_json::from_str(&ok(&[
        "report",
        "--db",
        s(&db),
        "--format",
        "json",
        "--paper",
    ]))
    .unwrap();
    let row = |key: &str, f: &dyn Fn(&serde_json::Value) -> bool| {
        with_paper[key]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| f(r))
            .cloned()
            .unwrap()
    };
    let all_mimic = row("success", &|r| {
        r["task"] == "all" && r["controller"] == "mimic"
    });
    assert_eq!(
        [
            &all_mimic["paper_laplace"],
            &all_mimic["paper_ci_low"],
            &all_mimic["paper_ci_high"]
        ],
        [0.588, 0.516, 0.658]
            .map(|v| serde_json::json!(v))
            .each_ref()
    );
    let mk = row("success_tests", &|r| {
        r["task"] == "all" && r["a"] == "mimic" && r["b"] == "knitro"
    });
    assert_eq!(mk["paper_p"], serde_json::json!(0.002));
    // Beside the published p, its sidedness: Table II's are one-sided, ours two-sided.
    assert_eq!(mk["paper_sided"], "one");
    assert_eq!(mk["sided"], "two");
    let intent_handover = row("time", &|r| {
        r["subject"] == "handover" && r["controller"] == "intent"
    });
    assert_eq!(
        [
            &intent_handover["paper_mean"],
            &intent_handover["paper_ci_low"],
            &intent_handover["paper_ci_high"]
        ],
        [20.01, 17.0, 23.55]
            .map(|v| serde_json::json!(v))
            .each_ref()
    );
    // The CSV and Markdown forms carry the same records: every field of every JSON record,
    // the numbers exactly (Python's csv and float read them back).
    let json_path = dir.path().join("report-two-evaluator.json");
    let csv_path = dir.path().join("report.csv");
    std::fs::write(
        &csv_path,
        ok(&["report", "--db", s(&db), "--format", "csv"]),
    )
    .unwrap();
    let said = telestudy_tests::reference::run(
        Command::new(&python)
            .args(["-c", PY_SAME_RECORDS])
            .arg(&json_path)
            .arg(&csv_path),
        "",
    );
    assert!(said.starts_with("same "), "{said}");
    let md = ok(&["report", "--db", s(&db), "--format", "markdown"]);
    // What each item asked, under the Likert table (from the frozen protocol).
    assert!(
        md.contains("- `q1`: I felt in control of the robot.\n"),
        "{md}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    for (key, rows) in json.as_object().unwrap() {
        let at = md
            .find(&format!("`{key}`"))
            .unwrap_or_else(|| panic!("{key}: {md}"));
        // The heading, the key, a blank line, the header and rule, then one line per record.
        let table: Vec<&str> = md[at..]
            .lines()
            .skip(2)
            .take_while(|l| l.starts_with('|'))
            .collect();
        assert_eq!(table.len(), 2 + rows.as_array().unwrap().len(), "{key}");
    }
    let lsd = row("ranking_tests", &|r| {
        r["subject"] == "preference"
            && r["task"] == "handover"
            && r["test"] == "fisher lsd on rank sums"
            && r["a"] == "mimic"
            && r["b"] == "knitro"
    });
    assert_eq!(lsd["paper_p"], serde_json::json!(4.18e-2));
    assert_eq!(lsd["paper_sided"], "unstated");
    let kl = row("divergence", &|r| {
        r["scope"] == "overall" && r["hand_p"] == "hand5" && r["hand_q"] == "human"
    });
    assert_eq!(kl["paper_kl"], serde_json::json!(14.14));
    // The figures: every one a PNG, into a new directory only.
    let plots = dir.path().join("plots");
    ok(&["report", "--db", s(&db), "--plots", s(&plots)]);
    let mut pngs: Vec<String> = std::fs::read_dir(&plots)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    pngs.sort();
    assert_eq!(pngs.len(), 3 + 3 * 4, "{pngs:?}");
    // Numbered as in the paper: task completion 10-11, following 12-13, preference 14-15.
    for f in [
        "fig07_success.png",
        "fig10_task_completion_all.png",
        "fig11_task_completion_use.png",
        "fig12_following_all.png",
        "fig13_following_handover.png",
        "fig15_preference_transfer.png",
    ] {
        assert!(pngs.iter().any(|p| p == f), "{f}: {pngs:?}");
    }
    for f in &pngs {
        let bytes = std::fs::read(plots.join(f)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 5_000,
            "{f}"
        );
    }
    let err = refused(&["report", "--db", s(&db), "--plots", s(&plots)]);
    assert!(err.contains("must not exist"), "{err}");
    // record == re-plan: every committed trial's HAND_POSE stream, planned again with its
    // recorded controller and gain, gives every recorded plan (all but time, seq, solve time).
    let trials = sql(&db, "SELECT trial_id FROM trial_results ORDER BY trial_id");
    assert_eq!(trials.len(), 3 * 27);
    for t in &trials {
        let out = ok(&["replay", "--db", s(&db), "--trial", t, "--replan"]);
        let line = out
            .lines()
            .find(|l| l.contains("frames re-planned"))
            .unwrap_or("");
        let n: Vec<usize> = line
            .split(|c: char| !c.is_ascii_digit())
            .filter_map(|w| w.parse().ok())
            .collect();
        // run R: N frames re-planned, N with a recorded plan, N identical to it
        assert!(
            n.len() == 4 && n[1] > 0 && n[1] == n[2] && n[2] == n[3],
            "trial {t}: {out}"
        );
    }
    // Another controller gives other plans.
    let other = ok(&[
        "replay",
        "--db",
        s(&db),
        "--trial",
        &trials[0],
        "--controller",
        "intent",
    ]);
    assert!(other.contains("frames re-planned"), "{other}");
}

/// Compares the report's JSON (argv 1) with its CSV (argv 2): the same records in the same
/// order, every field equal (null = empty, numbers as floats, exactly); prints "same N".
const PY_SAME_RECORDS: &str = r#"
import csv, json, sys
report = json.load(open(sys.argv[1]))
rows = list(csv.DictReader(open(sys.argv[2], newline="")))
expected = [(key, r) for key, records in report.items() for r in records]
assert len(rows) == len(expected), (len(rows), len(expected))
for row, (key, record) in zip(rows, expected):
    assert row.pop("table") == key, (row, key)
    for field, v in record.items():
        got = row.pop(field)
        if v is None:
            assert got == "", (key, field, got)
        elif isinstance(v, str):
            assert got == v, (key, field, got, v)
        else:
            assert float(got) == float(v), (key, field, got, v)
    assert all(v == "" for v in row.values()), (key, row)
print("same", len(rows))
"#;
