//! `telestudy plan` and `telestudy model` as outside tools use them: the objective and the
//! posteriors are rebuilt here from `model show` alone and must equal what `plan` reports.

use std::io::Write;
use std::process::{Command, Stdio};

use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use telestudy_tests::harness::{telestudy_bin, workspace_root};

fn run(args: &[&str], stdin: &str) -> (bool, String, String) {
    let mut child = Command::new(telestudy_bin())
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Eq. 2–3 from the JSON components, written independently of the planner crate.
fn posterior(components: &[Value], x: &[f64]) -> Vec<f64> {
    let d = x.len();
    let logs: Vec<f64> = components
        .iter()
        .map(|c| {
            let mean = DVector::from_vec(vecf(&c["mean"]));
            let rows: Vec<Vec<f64>> = c["cov"].as_array().unwrap().iter().map(vecf).collect();
            let cov = DMatrix::from_fn(d, d, |i, j| rows[i][j]);
            let diff = DVector::from_column_slice(x) - mean;
            let inv = cov.clone().try_inverse().unwrap();
            let quad = (diff.transpose() * inv * &diff)[(0, 0)];
            c["prior"].as_f64().unwrap().ln()
                - 0.5 * (d as f64 * (2.0 * std::f64::consts::PI).ln() + cov.determinant().ln())
                - 0.5 * quad
        })
        .collect();
    let m = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = logs.iter().map(|l| (l - m).exp()).sum();
    logs.iter().map(|l| (l - m).exp() / z).collect()
}

const PROBLEMS: &str = r#"{"controller": "knitro", "hand": {"position": [-0.06, 0.45, 0.06], "orientation": [0.8253, 0.0, 0.5646, 0.0], "fingers": [0.8, 0.8, 0.8, 0.8, 0.8]}, "intent": [0.8, 0.3, 0.78]}
{"controller": "intent", "hand": {"position": [-0.06, 0.46, 0.09], "orientation": [0.8253, 0.0, 0.5646, 0.0], "fingers": [0.7, 0.9, 0.8, 0.6, 0.8]}}
{"controller": "knitro", "hand": {"position": [3.0, -2.0, -1.0], "orientation": [0.0, 0.0, 0.0, 1.0], "fingers": [0, 0, 0, 0, 0]}, "intent": [0.5, 0.5, 0.5]}
{"controller": "knitro", "hand": {"position": [0.1, 0.3, 0.3], "orientation": [0.5, 0.5, 0.5, 0.5], "fingers": [1, 1, 1, 1, 1]}, "intent": [1, 0, 1], "gain": 3.0}
{"controller": "mimic", "hand": {"position": [0.9, 0.45, 0.0], "orientation": [1, 0, 0, 0], "fingers": [0.3, 0.3, 0.3, 0.3, 0.3]}}
"#;

#[test]
fn plan_answers_match_the_model_rebuilt_from_model_show() {
    let (ok, show, err) = run(
        &["model", "show", "--hand", "mico3", "--format", "json"],
        "",
    );
    assert!(ok, "{err}");
    let model: Value = serde_json::from_str(&show).unwrap();
    let (lower, upper) = (vecf(&model["lower"]), vecf(&model["upper"]));
    let comps = model["components"].as_array().unwrap().clone();
    assert_eq!(comps.len(), 8);
    assert_eq!(model["combinations"][7], "use+transfer+handover");
    let c = vecf(&model["mimic_coefficients"]);
    let (ok, out, err) = run(&["plan", "--hand", "mico3"], PROBLEMS);
    assert!(ok, "{err}");
    let problems: Vec<Value> = PROBLEMS
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let answers: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), problems.len());
    for (p, a) in problems.iter().zip(&answers) {
        let r = vecf(&a["robot"]);
        let h = vecf(&a["human_features"]);
        assert!(
            r.iter()
                .zip(lower.iter().zip(&upper))
                .all(|(v, (l, u))| l <= v && v <= u),
            "{a}"
        );
        let w = vecf(&a["intent"]);
        let ph: Vec<f64> = (0..8)
            .map(|k| {
                (0..3)
                    .map(|j| if k & (1 << j) != 0 { w[j] } else { 1.0 - w[j] })
                    .product()
            })
            .collect();
        let reported_ph = vecf(&a["p_human"]);
        assert!(ph
            .iter()
            .zip(&reported_ph)
            .all(|(x, y)| (x - y).abs() < 1e-12));
        assert!((reported_ph.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let pr = posterior(&comps, &r);
        assert!(
            pr.iter()
                .zip(vecf(&a["p_robot"]))
                .all(|(x, y)| (x - y).abs() < 1e-9),
            "{a}"
        );
        let gain = p.get("gain").and_then(Value::as_f64).unwrap_or(1.0);
        let objective = match p["controller"].as_str().unwrap() {
            "mimic" => 0.0,
            ctl => {
                let intent: f64 = 0.5
                    * pr.iter()
                        .zip(&ph)
                        .map(|(x, y)| (x - y).powi(2))
                        .sum::<f64>();
                let mimic: f64 = if ctl == "knitro" {
                    (0..r.len())
                        .map(|i| gain * c[i] * (r[i] - h[i]).powi(2))
                        .sum()
                } else {
                    0.0
                };
                intent + mimic
            }
        };
        assert!(
            (objective - a["objective"].as_f64().unwrap()).abs() < 1e-9,
            "{objective} vs {a}"
        );
    }
    // The worked example of the paper, through the binary.
    assert!((vecf(&answers[0]["p_human"])[1] - 0.1232).abs() < 1e-12);
    assert!((vecf(&answers[0]["p_human"])[7] - 0.1872).abs() < 1e-12);
}

#[test]
fn fit_writes_a_model_that_plans_like_the_default_and_nothing_is_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.json");
    let demos = workspace_root().join("data/demos/mico3.csv");
    let fit = [
        "model",
        "fit",
        "--hand",
        "mico3",
        "--demos",
        demos.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ];
    let (ok, _, err) = run(&fit, "");
    assert!(ok, "{err}");
    // Again: the model file exists and is not replaced.
    let (ok, _, err) = run(&fit, "");
    assert!(!ok && err.contains("already exists"), "{err}");
    let (_, a, _) = run(&["plan", "--hand", "mico3"], PROBLEMS);
    let (_, b, _) = run(
        &[
            "plan",
            "--hand",
            "mico3",
            "--model",
            model.to_str().unwrap(),
        ],
        PROBLEMS,
    );
    let strip = |s: &str| -> Vec<Value> {
        s.lines()
            .map(|l| {
                let mut v: Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("solve_us");
                v
            })
            .collect()
    };
    assert_eq!(strip(&a), strip(&b));
    let out = dir.path().join("demos.csv");
    let (ok, _, err) = run(
        &[
            "model",
            "demos",
            "--hand",
            "gripper2",
            "--seed",
            "5",
            "--per-combination",
            "20",
            "--out",
            out.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap().lines().count(),
        1 + 8 * 20
    );
}

#[test]
fn bad_model_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"hand\": \"mico3\"}").unwrap();
    let (ok, _, err) = run(
        &["plan", "--hand", "mico3", "--model", bad.to_str().unwrap()],
        "",
    );
    assert!(!ok && err.contains("not a grasp model file"), "{err}");
    let (ok, show, _) = run(
        &["model", "show", "--hand", "gripper2", "--format", "json"],
        "",
    );
    assert!(ok);
    // A model of another hand, and one with a broken covariance.
    let dir2 = dir.path().join("g.json");
    let (ok, _, _) = run(
        &[
            "model",
            "fit",
            "--hand",
            "gripper2",
            "--demos",
            workspace_root()
                .join("data/demos/gripper2.csv")
                .to_str()
                .unwrap(),
            "--out",
            dir2.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok);
    let (ok, _, err) = run(
        &["plan", "--hand", "mico3", "--model", dir2.to_str().unwrap()],
        "",
    );
    assert!(!ok && err.contains("model is for hand gripper2"), "{err}");
    let mut m: Value = serde_json::from_str(&std::fs::read_to_string(&dir2).unwrap()).unwrap();
    m["components"][0]["cov"][0][0] = Value::from(-1.0);
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, m.to_string()).unwrap();
    let (ok, _, err) = run(
        &[
            "plan",
            "--hand",
            "gripper2",
            "--model",
            broken.to_str().unwrap(),
        ],
        "",
    );
    assert!(!ok && err.contains("not positive definite"), "{err}");
    let _ = show;
    // Files that would widen the safety bounds, move the scene, or disagree in dimension are
    // refused with a message, never a panic (exit code 1, not 101).
    let original: Value = serde_json::from_str(&std::fs::read_to_string(&dir2).unwrap()).unwrap();
    let mut variants = Vec::new();
    let mut v = original.clone();
    v["schema"]["lower"][2] = Value::from(-5.0);
    variants.push((v, "table floor"));
    let mut v = original.clone();
    v["scene"]["object"][0] = Value::from(1e308);
    variants.push((v, "scene"));
    let mut v = original.clone();
    for c in v["components"].as_array_mut().unwrap() {
        c["mean"].as_array_mut().unwrap().pop();
        let cov = c["cov"].as_array_mut().unwrap();
        cov.pop();
        for row in cov {
            row.as_array_mut().unwrap().pop();
        }
    }
    variants.push((v, "features"));
    for (i, (v, needle)) in variants.into_iter().enumerate() {
        let f = dir.path().join(format!("v{i}.json"));
        std::fs::write(&f, v.to_string()).unwrap();
        let out = Command::new(telestudy_bin())
            .args(["plan", "--hand", "gripper2", "--model", f.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "variant {i}: {err}");
        assert!(err.contains(needle), "variant {i}: {err}");
    }
    // Hands absurdly far away are refused per line.
    let (ok, out, _) = run(&["plan", "--hand", "mico3"], "{\"controller\": \"intent\", \"hand\": {\"position\": [1e200, 0, 0], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}}\n");
    assert!(ok && out.contains("more than 10 m"), "{out}");
}

#[test]
fn divergence_prints_the_matrix() {
    let (ok, out, err) = run(&["model", "divergence"], "");
    assert!(ok, "{err}");
    assert!(out.contains("KL(P || Q), overall (rows P, columns Q)"));
    assert!(out.contains("handover"));
    let (ok, json, _) = run(&["model", "divergence", "--format", "json"], "");
    assert!(ok);
    let v: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["hands"].as_array().unwrap().len(), 4);
    assert_eq!(v["cells"][0][1]["per_task"].as_array().unwrap().len(), 3);
}
