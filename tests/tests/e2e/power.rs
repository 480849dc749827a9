//! `telestudy power`: for two independent proportions its simulated power is the exact power of
//! the N-1 chi-squared test and statsmodels' normal approximation (within the Monte-Carlo
//! intervals); the same seed gives the same numbers whatever the threads; the paper's effects
//! leave most of its per-task comparisons under-powered at its 5 operators; bad settings are
//! refused before anything is simulated.

use std::process::Command;

use telestudy_tests::fixtures::{ok, refused, s};

#[test]
fn two_proportions_have_the_exact_and_the_closed_form_power() {
    let dir = tempfile::tempdir().unwrap();
    // --icc 0: an operator's trials are independent, each success test one of two binomials.
    let json = ok(&[
        "power",
        "--paper",
        "--icc",
        "0",
        "--operators",
        "10,20,40",
        "--bystanders",
        "10",
        "--format",
        "json",
    ]);
    let path = dir.path().join("power.json");
    std::fs::write(&path, &json).unwrap();
    let root = telestudy_tests::harness::workspace_root();
    let python = root.join("bench/.venv/bin/python");
    let out = Command::new(&python)
        .arg(root.join("tests/py/power_check.py"))
        .arg(&path)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // 27 per-task comparisons against the exact power, some against NormalIndPower too.
    assert!(said.starts_with("checked "), "{said}");
    let n: usize = said.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(n > 27, "{said}");
}

#[test]
fn the_paper_at_five_operators_is_mostly_under_powered_and_the_seed_decides_the_numbers() {
    let args = [
        "power",
        "--paper",
        "--replicates",
        "300",
        "--operators",
        "5,10",
        "--bystanders",
        "20",
        "--format",
        "json",
    ];
    let one = ok(&[&args[..], &["--jobs", "1"]].concat());
    let two = ok(&[&args[..], &["--jobs", "2"]].concat());
    assert_eq!(one, two, "the threads changed the numbers");
    let other = ok(&[&args[..], &["--seed", "2"]].concat());
    assert_ne!(one, other);
    let r: serde_json::Value = serde_json::from_str(&one).unwrap();
    let at = |table: &str, subject: &str, task: &str, a: &str, b: &str, n: u64| -> f64 {
        r["power"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| {
                p["table"] == table
                    && p["subject"] == subject
                    && p["task"] == task
                    && p["a"] == a
                    && p["b"] == b
                    && p["n"] == n
            })
            .unwrap_or_else(|| panic!("{table} {subject} {task} {a} {b} {n}"))["power"]
            .as_f64()
            .unwrap()
    };
    // Table II's per-task comparisons at the paper's 5 operators: most under 80 %; the one
    // the paper found strongest (handover, Mimic against KNITRO, p = 0.0013) well over half.
    let per_task: Vec<f64> = ["use", "transfer", "handover"]
        .iter()
        .flat_map(|t| {
            [
                ("mimic", "knitro"),
                ("mimic", "intent"),
                ("knitro", "intent"),
            ]
            .map(|(a, b)| at("success_tests", t, t, a, b, 5))
        })
        .collect();
    assert!(
        per_task.iter().filter(|p| **p < 0.8).count() >= 7,
        "{per_task:?}"
    );
    assert!(
        at(
            "success_tests",
            "handover",
            "handover",
            "mimic",
            "knitro",
            5
        ) > 0.6
    );
    // More operators, more power (the same effect).
    assert!(
        at(
            "operator_tests",
            "success",
            "handover",
            "mimic",
            "knitro",
            10
        ) > at(
            "operator_tests",
            "success",
            "handover",
            "mimic",
            "knitro",
            5
        )
    );
    // Beside each test the paper has a p for: that p and its sidedness.
    let small = r["smallest_n"].as_array().unwrap();
    let mk = small
        .iter()
        .find(|s| {
            s["table"] == "success_tests"
                && s["task"] == "all"
                && s["a"] == "mimic"
                && s["b"] == "knitro"
        })
        .unwrap();
    assert_eq!(
        (mk["paper_p"].as_f64(), mk["paper_sided"].as_str()),
        (Some(0.002), Some("one"))
    );
    // The text and the CSV carry the same tests.
    let quick = [
        "power",
        "--paper",
        "--replicates",
        "20",
        "--operators",
        "5,10",
        "--bystanders",
        "20",
    ];
    let text = ok(&quick);
    assert!(
        text.contains("n=5") && text.contains("n_80") && text.contains("assumed: --icc 0.2"),
        "{text}"
    );
    let csv = ok(&[&quick[..], &["--format", "csv"]].concat());
    assert!(
        csv.starts_with("section,table,subject,task,test,a,b,unit,n,"),
        "{csv}"
    );
    assert_eq!(
        csv.lines().filter(|l| l.starts_with("smallest_n,")).count(),
        small.len()
    );
}

#[test]
fn the_plot_is_drawn_and_bad_settings_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("power.png");
    ok(&[
        "power",
        "--paper",
        "--replicates",
        "20",
        "--operators",
        "5,10",
        "--bystanders",
        "10,20",
        "--plot",
        s(&plot),
    ]);
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // An existing file is not overwritten.
    let err = refused(&["power", "--paper", "--plot", s(&plot)]);
    assert!(err.contains("exists"), "{err}");
    assert_eq!(std::fs::read(&plot).unwrap(), png);
    for (flag, value) in [
        ("--alpha", "1"),
        ("--alpha", "0"),
        ("--operators", "1..5"),
        ("--operators", "9..5"),
        ("--icc", "1"),
    ] {
        let err = refused(&["power", "--paper", flag, value]);
        assert!(err.contains(value), "{flag} {value}: {err}");
    }
    // No pilot where one is named: a clear error, nothing created.
    let missing = dir.path().join("none.db");
    let err = refused(&["power", "--from", s(&missing)]);
    assert!(err.contains("none.db"), "{err}");
    assert!(!missing.exists());
    assert!(refused(&["power", "--paper", "--from", s(&missing)]).contains("cannot be used with"));
}
