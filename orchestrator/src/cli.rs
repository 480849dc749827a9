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
