//! The study protocol: TOML in, a checked [`Protocol`] out. The embedded default
//! (`protocol/default.toml`) is the paper's design. A bad file gets an error naming the key
//! and the reason; `telestudy init` freezes the protocol into the database.

use planner::{Controller, Gain, Task};
use serde::{Deserialize, Serialize};

/// The paper's protocol, as shipped.
pub const DEFAULT_TOML: &str = include_str!("../protocol/default.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    pub study: StudySection,
    pub design: Design,
    pub trial: TrialEnd,
    pub questionnaire: Questionnaire,
    pub arbitration: Arbitration,
    pub bystanders: Bystanders,
    pub rig: Rig,
    /// A protocol frozen before this section existed ran the global multistart: a missing
    /// section means that.
    #[serde(default)]
    pub planner: PlannerSection,
}

/// How the planner searches for Intent Only's and KNITRO's plans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSection {
    pub search: planner::Search,
}

impl Default for PlannerSection {
    /// What a protocol frozen before the section existed ran (the shipped protocol says
    /// `local`).
    fn default() -> Self {
        PlannerSection {
            search: planner::Search::Global,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    pub name: String,
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskOrder {
    /// A balanced Latin square (Williams) over participants.
    LatinSquare,
    /// The order of `tasks` for everyone.
    Fixed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AssistedOrder {
    Fixed,
    /// Odd positions get the assisted blocks in reverse order (ABAC / ACAB).
    Alternate,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Grouping {
    Blocked,
    Interleaved,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Design {
    pub blocks: Vec<Controller>,
    pub tasks: Vec<Task>,
    pub trials_per_task: u32,
    pub training_per_task: u32,
    pub task_order: TaskOrder,
    pub assisted_order: AssistedOrder,
    pub grouping: Grouping,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialEnd {
    pub end_on_fall: bool,
    pub max_attempts: u32,
    pub timeout_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Questionnaire {
    pub points: u8,
    pub labels: Vec<String>,
    pub items: Vec<Item>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    Positive,
    Negative,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Item {
    pub key: String,
    pub text: String,
    pub polarity: Polarity,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arbitration {
    pub gain: Gain,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Perceived task completion by the robot.
    TaskCompletion,
    /// Perceived following of the operator.
    Following,
    /// Overall preference.
    Preference,
}

impl Criterion {
    pub fn name(self) -> &'static str {
        match self {
            Criterion::TaskCompletion => "task_completion",
            Criterion::Following => "following",
            Criterion::Preference => "preference",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bystanders {
    pub sets_per_task: u32,
    pub evaluators: u32,
    pub criteria: Vec<Criterion>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    pub required_nodes: Vec<String>,
    pub heartbeat_timeout_s: f64,
}

/// Why a protocol is refused: the key, and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    #[error("protocol: {0}")]
    Toml(String),
    #[error("protocol: `{key}`: {why}")]
    Invalid { key: &'static str, why: String },
}

fn invalid(key: &'static str, why: impl Into<String>) -> ProtocolError {
    ProtocolError::Invalid {
        key,
        why: why.into(),
    }
}

fn unique<T: PartialEq>(v: &[T]) -> bool {
    v.iter().enumerate().all(|(i, a)| !v[..i].contains(a))
}

impl Protocol {
    /// The shipped protocol.
    pub fn paper() -> Protocol {
        Protocol::from_toml(DEFAULT_TOML).expect("the shipped protocol is valid")
    }

    pub fn from_toml(text: &str) -> Result<Protocol, ProtocolError> {
        // toml's message names the line, the key and what was expected.
        let p: Protocol =
            toml::from_str(text).map_err(|e| ProtocolError::Toml(e.to_string().trim().into()))?;
        p.validate()?;
        Ok(p)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// The canonical JSON form (what `init` compares).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    fn validate(&self) -> Result<(), ProtocolError> {
        let d = &self.design;
        if self.study.name.trim().is_empty() {
            return Err(invalid("study.name", "must not be empty"));
        }
        if d.blocks.is_empty() || d.blocks.len() > 16 {
            return Err(invalid("design.blocks", "1 to 16 blocks"));
        }
        if d.tasks.is_empty() || !unique(&d.tasks) {
            return Err(invalid("design.tasks", "at least one task, none twice"));
        }
        if !(1..=100).contains(&d.trials_per_task) {
            return Err(invalid("design.trials_per_task", "must be 1 to 100"));
        }
        if d.training_per_task > 20 {
            return Err(invalid("design.training_per_task", "must be 0 to 20"));
        }
        if d.assisted_order == AssistedOrder::Alternate
            && d.blocks.iter().filter(|c| **c != d.blocks[0]).count() < 2
        {
            return Err(invalid(
                "design.assisted_order",
                "\"alternate\" needs at least two blocks with another controller than the first",
            ));
        }
        let t = &self.trial;
        if !(1..=100).contains(&t.max_attempts) {
            return Err(invalid("trial.max_attempts", "must be 1 to 100"));
        }
        if !(t.timeout_s.is_finite() && t.timeout_s > 0.0 && t.timeout_s <= 3600.0) {
            return Err(invalid("trial.timeout_s", "must be in (0, 3600] seconds"));
        }
        let q = &self.questionnaire;
        if !(2..=11).contains(&q.points) {
            return Err(invalid("questionnaire.points", "must be 2 to 11"));
        }
        if q.labels.len() != usize::from(q.points) {
            return Err(invalid(
                "questionnaire.labels",
                format!("{} labels for a {}-point scale", q.labels.len(), q.points),
            ));
        }
        if q.items.is_empty() || q.items.len() > 50 {
            return Err(invalid("questionnaire.items", "1 to 50 items"));
        }
        let keys: Vec<&str> = q.items.iter().map(|i| i.key.as_str()).collect();
        if !unique(&keys) || keys.iter().any(|k| k.trim().is_empty() || k.len() > 32) {
            return Err(invalid(
                "questionnaire.items.key",
                "every item needs its own key of 1 to 32 characters",
            ));
        }
        if q.items.iter().any(|i| i.text.trim().is_empty()) {
            return Err(invalid("questionnaire.items.text", "must not be empty"));
        }
        let b = &self.bystanders;
        if !(1..=1000).contains(&b.sets_per_task) {
            return Err(invalid("bystanders.sets_per_task", "must be 1 to 1000"));
        }
        if b.evaluators > 10_000 {
            return Err(invalid("bystanders.evaluators", "must be 0 to 10000"));
        }
        if b.criteria.is_empty() || !unique(&b.criteria) {
            return Err(invalid("bystanders.criteria", "at least one, none twice"));
        }
        let r = &self.rig;
        if !(r.heartbeat_timeout_s.is_finite() && r.heartbeat_timeout_s > 0.0) {
            return Err(invalid("rig.heartbeat_timeout_s", "must be positive"));
        }
        Ok(())
    }

    /// Analysed trials per operator.
    pub fn trials_per_operator(&self) -> usize {
        self.design.blocks.len() * self.design.tasks.len() * self.design.trials_per_task as usize
    }

    pub fn timeout(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.trial.timeout_s)
    }

    /// The questionnaire as the store keeps it.
    pub fn likert_items(&self) -> Vec<store::LikertItem> {
        self.questionnaire
            .items
            .iter()
            .map(|i| store::LikertItem {
                item: i.key.clone(),
                text: i.text.clone(),
                polarity: match i.polarity {
                    Polarity::Positive => store::Polarity::Positive,
                    Polarity::Negative => store::Polarity::Negative,
                },
                points: self.questionnaire.points,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A protocol frozen before `[planner]` existed ran the global multistart, and reads back
    /// so; a protocol can say which search it freezes.
    #[test]
    fn the_planner_search_is_frozen_with_the_protocol() {
        let mut old: serde_json::Value =
            serde_json::from_str(&Protocol::paper().to_json()).unwrap();
        old.as_object_mut().unwrap().remove("planner");
        let back: Protocol = serde_json::from_value(old).unwrap();
        assert_eq!(back.planner.search, planner::Search::Global);
        assert_eq!(Protocol::paper().planner.search, planner::Search::Local);
        let global = DEFAULT_TOML.replace("search = \"local\"", "search = \"global\"");
        let p = Protocol::from_toml(&global).unwrap();
        assert_eq!(p.planner.search, planner::Search::Global);
        assert!(p.to_json().contains("\"search\": \"global\""));
        assert!(Protocol::from_toml(&global.replace("\"global\"", "\"nearest\"")).is_err());
    }

    #[test]
    fn the_shipped_protocol_is_the_papers() {
        let p = Protocol::paper();
        use Controller::*;
        assert_eq!(p.design.blocks, [Mimic, Knitro, Mimic, Intent]);
        assert_eq!(p.design.tasks, Task::ALL);
        assert_eq!(p.trials_per_operator(), 72);
        assert_eq!(p.questionnaire.items.len(), 8);
        let negative = p
            .questionnaire
            .items
            .iter()
            .filter(|i| i.polarity == Polarity::Negative)
            .count();
        assert_eq!(negative, 3);
        assert_eq!(p.bystanders.sets_per_task * 3, 54);
        assert_eq!(p.bystanders.evaluators, 20);
        // Its TOML and JSON forms are the same protocol.
        assert_eq!(Protocol::from_toml(&p.to_toml()).unwrap(), p);
    }

    #[test]
    fn bad_files_name_the_key_and_the_reason() {
        let cases = [
            (
                "trials_per_task = 6",
                "trials_per_task = 0",
                "design.trials_per_task",
            ),
            ("max_attempts = 4", "max_attempts = 0", "trial.max_attempts"),
            ("timeout_s = 60.0", "timeout_s = -1.0", "trial.timeout_s"),
            ("points = 7", "points = 5", "questionnaire.labels"),
            ("key = \"q2\"", "key = \"q1\"", "questionnaire.items.key"),
            ("gain = 1.0", "gain = -2.0", "arbitration gain -2"),
            (
                "\"knitro\", \"mimic\"",
                "\"knitro\", \"minic\"",
                "unknown variant `minic`",
            ),
            (
                "seed = 1",
                "seed = 1\ncolour = \"red\"",
                "unknown field `colour`",
            ),
            (
                "grouping = \"blocked\"",
                "grouping = \"random\"",
                "unknown variant `random`",
            ),
        ];
        for (from, to, want) in cases {
            assert!(DEFAULT_TOML.contains(from), "{from}");
            let text = DEFAULT_TOML.replacen(from, to, 1);
            let e = Protocol::from_toml(&text).unwrap_err().to_string();
            assert!(e.contains(want), "{to}: {e}");
        }
        assert!(Protocol::from_toml("not = [toml").is_err());
    }
}
