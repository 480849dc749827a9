//! `telestudy plan`: planning problems as JSON lines, answered one line each.

use std::io::{BufRead, Write};
use std::time::Instant;

use planner::{Controller, Gain, HandSample, PlanRequest, PlanStatus, Planner, Probability};
use serde::{Deserialize, Serialize};

use crate::planning::models::ModelsError;

/// One line of `telestudy plan` input.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanLine {
    controller: Controller,
    hand: HandLine,
    #[serde(default)]
    intent: Option<[f64; 3]>,
    #[serde(default)]
    gain: Option<Gain>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct HandLine {
    position: [f64; 3],
    orientation: [f64; 4],
    fingers: [f64; 5],
}

#[derive(Debug, Serialize)]
struct PlanOut<'a> {
    robot: &'a [f64],
    human_features: &'a [f64],
    intent: [f64; 3],
    p_human: &'a [f64],
    p_robot: &'a [f64],
    weights: &'a [f64],
    gamma: f64,
    objective: f64,
    iterations: u32,
    solve_us: u64,
    status: PlanStatus,
}

fn parse_request(line: &str) -> Result<PlanRequest, String> {
    let l: PlanLine = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let sample = HandSample::new(l.hand.position, l.hand.orientation, l.hand.fingers)
        .map_err(|e| e.to_string())?;
    let intent = l
        .intent
        .map(|v| -> Result<[Probability; 3], String> {
            let mut out = [Probability::ZERO; 3];
            for (o, p) in out.iter_mut().zip(v) {
                *o = Probability::new(p).map_err(|e| format!("intent: {e}"))?;
            }
            Ok(out)
        })
        .transpose()?;
    Ok(PlanRequest {
        controller: l.controller,
        sample,
        intent,
        gain: l.gain.unwrap_or(Gain::ONE),
    })
}

/// Summary of a `plan` run.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct PlanRun {
    pub planned: usize,
    pub errors: usize,
}

/// `telestudy plan`: one JSON problem per input line, one JSON answer per line; a bad line gets
/// `{"line": N, "error": "..."}` and the rest still run. Each line is solved cold (no warm
/// start), so the answers do not depend on the order of the lines.
pub fn plan_lines(
    p: &Planner,
    input: impl BufRead,
    mut out: impl Write,
) -> Result<PlanRun, ModelsError> {
    let mut run = PlanRun::default();
    for (i, line) in input.lines().enumerate() {
        let n = i + 1;
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                run.errors += 1;
                writeln!(
                    out,
                    "{}",
                    serde_json::json!({"line": n, "error": format!("unreadable line: {e}")})
                )
                .map_err(ModelsError::Output)?;
                continue;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        match parse_request(&line) {
            Ok(req) => {
                let t0 = Instant::now();
                let plan = p.plan(&req, None);
                let solve_us = t0.elapsed().as_micros() as u64;
                let o = PlanOut {
                    robot: &plan.robot,
                    human_features: &plan.human_features,
                    intent: plan.intent,
                    p_human: &plan.p_human,
                    p_robot: &plan.p_robot,
                    weights: &plan.weights,
                    gamma: plan.gamma,
                    objective: plan.objective,
                    iterations: plan.iterations,
                    solve_us,
                    status: plan.status,
                };
                let s = serde_json::to_string(&o).map_err(|e| ModelsError::Output(e.into()))?;
                writeln!(out, "{s}").map_err(ModelsError::Output)?;
                run.planned += 1;
            }
            Err(e) => {
                run.errors += 1;
                writeln!(out, "{}", serde_json::json!({"line": n, "error": e}))
                    .map_err(ModelsError::Output)?;
            }
        }
    }
    out.flush().map_err(ModelsError::Output)?;
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::models::load_planner;
    use planner::Hand;

    #[test]
    fn plan_lines_reports_bad_lines_and_runs_the_rest() {
        let p = load_planner(Hand::Mico3, None, None).unwrap();
        let input = "{\"controller\": \"mimic\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}}\n\
                     garbage\n\
                     \n\
                     {\"controller\": \"knitro\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 2, 0, 0]}}\n\
                     {\"controller\": \"fast\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}}\n\
                     {\"controller\": \"intent\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}, \"intent\": [0.2, 1.5, 0]}\n\
                     {\"controller\": \"knitro\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0.5, 0.5, 0.5, 0.5, 0.5]}, \"intent\": [0.8, 0.3, 0.78], \"gain\": 0.5}\n";
        let mut out = Vec::new();
        let run = plan_lines(&p, input.as_bytes(), &mut out).unwrap();
        assert_eq!(
            run,
            PlanRun {
                planned: 2,
                errors: 4
            }
        );
        let lines: Vec<serde_json::Value> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 6);
        assert_eq!(lines[1]["line"], 2);
        assert_eq!(lines[2]["line"], 4);
        assert!(lines[2]["error"].as_str().unwrap().contains("closure 2"));
        assert_eq!(lines[3]["line"], 5);
        assert!(lines[4]["error"].as_str().unwrap().contains("intent"));
        assert_eq!(lines[5]["p_human"][7].as_f64().unwrap(), 0.8 * 0.3 * 0.78);
        for key in [
            "robot",
            "human_features",
            "intent",
            "p_human",
            "p_robot",
            "weights",
            "gamma",
            "objective",
            "iterations",
            "solve_us",
            "status",
        ] {
            assert!(lines[5].get(key).is_some(), "{key}");
        }
    }
}
