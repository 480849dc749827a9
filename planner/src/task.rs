//! The study's tasks and their combinations: the index k of eq. 1 is a bitmask over tasks.

use std::fmt;

use serde::{Deserialize, Serialize};

/// One of the study's three tasks with the cup, in the bit order of [`Combination`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Using (drinking from) the cup: bit 0.
    Use,
    /// Transferring the cup to another place: bit 1.
    Transfer,
    /// Handing the cup over to another person: bit 2.
    Handover,
}

impl Task {
    /// Every task, in bit order.
    pub const ALL: [Task; 3] = [Task::Use, Task::Transfer, Task::Handover];

    /// The position of this task's bit in a combination index (use 0, transfer 1, handover 2).
    pub const fn index(self) -> usize {
        match self {
            Task::Use => 0,
            Task::Transfer => 1,
            Task::Handover => 2,
        }
    }

    pub fn from_index(i: usize) -> Option<Task> {
        Task::ALL.get(i).copied()
    }

    pub const fn name(self) -> &'static str {
        match self {
            Task::Use => "use",
            Task::Transfer => "transfer",
            Task::Handover => "handover",
        }
    }

    pub fn parse(s: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == s)
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Number of task combinations, 2^m.
pub const COMBINATIONS: usize = 1 << Task::ALL.len();

/// A set of tasks, as the combination index k of eq. 1: bit j is set when task j is part of it
/// (k = 0 none, k = 1 use only, k = 7 all three).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Combination(u8);

impl Combination {
    pub const NONE: Combination = Combination(0);

    /// The combination with index `k`, if there is one.
    pub fn from_index(k: usize) -> Option<Combination> {
        (k < COMBINATIONS).then_some(Combination(k as u8))
    }

    /// Every combination, by index.
    pub fn all() -> impl Iterator<Item = Combination> {
        (0..COMBINATIONS as u8).map(Combination)
    }

    pub fn only(task: Task) -> Combination {
        Combination(1 << task.index())
    }

    pub fn index(self) -> usize {
        usize::from(self.0)
    }

    pub fn contains(self, task: Task) -> bool {
        self.0 & (1 << task.index()) != 0
    }

    pub fn with(self, task: Task) -> Combination {
        Combination(self.0 | 1 << task.index())
    }

    pub fn tasks(self) -> impl Iterator<Item = Task> {
        Task::ALL.into_iter().filter(move |t| self.contains(*t))
    }

    /// Its tasks joined by `+`, or `none`.
    pub fn name(self) -> String {
        let parts: Vec<&str> = self.tasks().map(Task::name).collect();
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join("+")
        }
    }

    /// Parses `use+handover`, `none`, or an empty field (none).
    pub fn parse(s: &str) -> Option<Combination> {
        let s = s.trim();
        if s.is_empty() || s == "none" {
            return Some(Combination::NONE);
        }
        s.split(['+', '|']).try_fold(Combination::NONE, |k, part| {
            Some(k.with(Task::parse(part.trim())?))
        })
    }
}

impl fmt::Display for Combination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combinations_are_bitmasks_over_tasks() {
        assert_eq!(Combination::parse("use+handover").unwrap().index(), 5);
        assert_eq!(
            Combination::from_index(7).unwrap().name(),
            "use+transfer+handover"
        );
        assert_eq!(Combination::parse(" none ").unwrap(), Combination::NONE);
        assert_eq!(Combination::parse("drink"), None);
        assert_eq!(Combination::from_index(8), None);
        assert_eq!(Combination::all().count(), COMBINATIONS);
        for k in Combination::all() {
            assert_eq!(Combination::parse(&k.name()), Some(k));
        }
        assert!(Combination::only(Task::Transfer).contains(Task::Transfer));
        assert_eq!(Combination::only(Task::Transfer).index(), 2);
        for t in Task::ALL {
            assert_eq!(Task::parse(t.name()), Some(t));
            assert_eq!(Task::from_index(t.index()), Some(t));
        }
    }
}
