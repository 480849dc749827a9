//! The command line's common ground: the study database most commands take, and the parsers
//! that turn text into checked values. Each group's clap types stand beside the function that
//! runs it, in `commands`; nothing here runs anything.

use std::path::PathBuf;

use planner::{Controller, Hand, Task};

/// The study database.
#[derive(Debug, Clone, clap::Args)]
pub struct DbArg {
    /// The study database (SQLite).
    #[arg(long = "db", env = "TELESTUDY_DB", default_value = "study.db")]
    pub path: PathBuf,
}

/// A participant code: 1 to 32 letters, digits, `-` or `_`.
pub fn parse_code(s: &str) -> Result<String, String> {
    let ok = !s.is_empty()
        && s.len() <= 32
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(s.to_string())
    } else {
        Err(format!(
            "{s:?} is not a participant code (1 to 32 letters, digits, - or _; pseudonymous: no names)"
        ))
    }
}

pub fn parse_hand(s: &str) -> Result<Hand, String> {
    Hand::parse(s).ok_or_else(|| format!("unknown hand {s:?} (human, mico3, gripper2, hand5)"))
}

pub fn parse_task(s: &str) -> Result<Task, String> {
    Task::parse(s).ok_or_else(|| format!("unknown task {s:?} (use, transfer, handover)"))
}

pub fn parse_controller(s: &str) -> Result<Controller, String> {
    Controller::parse(s).ok_or_else(|| format!("unknown controller {s:?} (mimic, intent, knitro)"))
}

pub fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

pub fn positive_scale(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a time scale in (0, 1000]")),
    }
}

pub fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=86_400.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in [0, 86400]")),
    }
}

/// Anchored: a pattern names whole channels, as liblcm's subscriptions do.
pub fn channel_regex(s: &str) -> Result<regex::Regex, String> {
    regex::Regex::new(&format!("^(?:{s})$")).map_err(|e| format!("{s:?}: {e}"))
}

pub fn positive_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 100_000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a rate in (0, 100000] Hz")),
    }
}

/// Numbers of participants, ascending without repeats, each 2 to 10,000.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grid(pub Vec<usize>);

/// A [`Grid`]: `A..B` (8 values evenly spaced, rounded), `A..B:STEP`, or a list `A,B,C`.
pub fn parse_grid(s: &str) -> Result<Grid, String> {
    let bad = || {
        format!("{s:?} is not a grid of participants (A..B, A..B:STEP or A,B,C; each 2 to 10000)")
    };
    let num = |x: &str| {
        x.trim()
            .parse::<usize>()
            .ok()
            .filter(|n| (2..=10_000).contains(n))
    };
    let v: Vec<usize> = if let Some((a, rest)) = s.split_once("..") {
        let (b, step) = match rest.split_once(':') {
            Some((b, st)) => (
                b,
                Some(
                    st.trim()
                        .parse::<usize>()
                        .ok()
                        .filter(|x| *x > 0)
                        .ok_or_else(bad)?,
                ),
            ),
            None => (rest, None),
        };
        let (a, b) = (num(a).ok_or_else(bad)?, num(b).ok_or_else(bad)?);
        if a > b {
            return Err(bad());
        }
        match step {
            Some(st) => (a..=b).step_by(st).collect(),
            None => {
                let mut v: Vec<usize> = (0..8)
                    .map(|k| a + ((b - a) as f64 * k as f64 / 7.0).round() as usize)
                    .collect();
                v.dedup();
                v
            }
        }
    } else {
        s.split(',')
            .map(|x| num(x).ok_or_else(bad))
            .collect::<Result<_, _>>()?
    };
    if v.is_empty() || v.windows(2).any(|w| w[0] >= w[1]) {
        return Err(bad());
    }
    Ok(Grid(v))
}

/// A test's level: strictly between 0 and 1 (checked as a probability).
pub fn parse_level(s: &str) -> Result<f64, String> {
    let p = s
        .parse::<f64>()
        .ok()
        .and_then(|v| planner::Probability::new(v).ok())
        .map(planner::Probability::get);
    match p {
        Some(v) if v > 0.0 && v < 1.0 => Ok(v),
        _ => Err(format!(
            "{s:?} is not a level (a number strictly between 0 and 1)"
        )),
    }
}
