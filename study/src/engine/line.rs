//! The line console's grammar: one [`Command`] per line (`telestudy session run` without a
//! terminal reads them from stdin).

use std::str::FromStr;

use super::api::Command;

/// What the line console understands, for its prompt and its errors.
pub const LINE_COMMANDS: &str = "start | start! (without every node) | success | fell | retry | \
     abort [why] | answer N N … | pause | resume | note TEXT | estop | reset | quit (or end of input)";

/// Why a line is not a command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("an empty line")]
    Empty,
    #[error("answers are numbers on the scale")]
    Answers,
    #[error("unknown command {0:?}")]
    Unknown(String),
}

impl FromStr for Command {
    type Err = LineError;

    fn from_str(line: &str) -> Result<Command, LineError> {
        let line = line.trim();
        let (word, rest) = line.split_once(' ').unwrap_or((line, ""));
        Ok(match word {
            "" => return Err(LineError::Empty),
            "start" => Command::StartTrial {
                confirm_missing: false,
            },
            "start!" => Command::StartTrial {
                confirm_missing: true,
            },
            "success" => Command::MarkSuccess,
            "fell" => Command::MarkFell,
            "retry" => Command::RetryAttempt,
            "abort" => Command::AbortTrial {
                reason: if rest.is_empty() {
                    "aborted by the experimenter".into()
                } else {
                    rest.into()
                },
            },
            "answer" => Command::Submit(
                rest.split_whitespace()
                    .map(str::parse::<u8>)
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|_| LineError::Answers)?,
            ),
            "pause" => Command::Pause,
            "resume" => Command::Resume,
            "note" => Command::Note(rest.into()),
            "estop" => Command::EStop,
            "reset" => Command::ResetEStop,
            "quit" => Command::Quit,
            other => return Err(LineError::Unknown(other.to_string())),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_has_its_line() {
        let cases = [
            (
                "start",
                Command::StartTrial {
                    confirm_missing: false,
                },
            ),
            (
                "  start!  ",
                Command::StartTrial {
                    confirm_missing: true,
                },
            ),
            ("success", Command::MarkSuccess),
            ("fell", Command::MarkFell),
            ("retry", Command::RetryAttempt),
            (
                "abort",
                Command::AbortTrial {
                    reason: "aborted by the experimenter".into(),
                },
            ),
            (
                "abort cup moved",
                Command::AbortTrial {
                    reason: "cup moved".into(),
                },
            ),
            ("answer 1 7  4", Command::Submit(vec![1, 7, 4])),
            ("answer", Command::Submit(vec![])),
            ("pause", Command::Pause),
            ("resume", Command::Resume),
            (
                "note the tracker lost the hand",
                Command::Note("the tracker lost the hand".into()),
            ),
            ("estop", Command::EStop),
            ("reset", Command::ResetEStop),
            ("quit", Command::Quit),
        ];
        for (line, cmd) in cases {
            assert_eq!(line.parse::<Command>(), Ok(cmd), "{line:?}");
        }
    }

    #[test]
    fn what_is_not_a_command_says_why() {
        assert_eq!("".parse::<Command>(), Err(LineError::Empty));
        assert_eq!("   ".parse::<Command>(), Err(LineError::Empty));
        assert_eq!("answer 1 x".parse::<Command>(), Err(LineError::Answers));
        assert_eq!("answer 256".parse::<Command>(), Err(LineError::Answers));
        assert_eq!("answer -1".parse::<Command>(), Err(LineError::Answers));
        assert_eq!(
            "Start".parse::<Command>(),
            Err(LineError::Unknown("Start".into()))
        );
    }
}
