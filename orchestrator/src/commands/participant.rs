//! The study's setup: `telestudy init` (the protocol frozen into a new database), `protocol
//! show`, `participant add` and `list`, and the `schedule` preview.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Subcommand, ValueEnum};
use planner::Gain;
use rig::clock::{Clock, WallClock};
use store::{Access, NewParticipant, NewStudy, Role, Store, StudyKind};
use study::protocol::Protocol;
use study::schedule::{preview, schedule};
use study::session;

use crate::cli::{parse_code, DbArg};

#[derive(Debug, Subcommand)]
pub enum ProtocolCommand {
    /// Print the protocol: the study's (frozen in --db), else the default.
    Show {
        #[command(flatten)]
        db: DbArg,
        /// A protocol file to check and print instead.
        #[arg(long)]
        file: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = ProtocolFormat::Toml)]
        format: ProtocolFormat,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolFormat {
    Toml,
    Json,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RoleArg {
    Operator,
    Bystander,
}

#[derive(Debug, Subcommand)]
pub enum ParticipantCommand {
    /// Enrol a participant; an operator's planned trials are stored at once.
    Add {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_enum)]
        role: RoleArg,
        /// Pseudonymous code (default: the next P01, P02 … or B01, B02 …).
        #[arg(long, value_parser = parse_code)]
        code: Option<String>,
        /// Operators: the arbitration gain on the mimic term (default: the protocol's).
        #[arg(long)]
        gain: Option<Gain>,
    },
    /// Every participant and their progress.
    List {
        #[command(flatten)]
        db: DbArg,
    },
}

/// The protocol in `file` (its text and its meaning), or the paper's.
pub fn read_protocol(file: Option<&Path>) -> anyhow::Result<(String, Protocol)> {
    Ok(match file {
        Some(f) => {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read the protocol {}", f.display()))?;
            let p = Protocol::from_toml(&text).with_context(|| f.display().to_string())?;
            (text, p)
        }
        None => (study::protocol::DEFAULT_TOML.to_string(), Protocol::paper()),
    })
}

pub fn init(db: &DbArg, protocol: Option<&Path>) -> anyhow::Result<()> {
    let (toml, p) = read_protocol(protocol)?;
    let store = Store::open(&db.path, Access::Create)?;
    let created = store.init_study(&NewStudy {
        name: p.study.name.clone(),
        kind: StudyKind::Study,
        seed: p.study.seed,
        protocol_toml: toml,
        protocol_json: p.to_json(),
        items: p.likert_items(),
        created_utime: WallClock.now_utime(),
    })?;
    if created {
        outln!(
            "initialised {}: \"{}\", {} blocks × {} tasks × {} trials per operator, {} questionnaire items",
            db.path.display(),
            p.study.name,
            p.design.blocks.len(),
            p.design.tasks.len(),
            p.design.trials_per_task,
            p.questionnaire.items.len()
        );
        outln!(
            "next: telestudy participant add --role operator --db {}",
            db.path.display()
        );
    } else {
        outln!(
            "{} already holds this study with this protocol: nothing to do",
            db.path.display()
        );
    }
    Ok(())
}

pub fn protocol(c: ProtocolCommand) -> anyhow::Result<()> {
    let ProtocolCommand::Show { db, file, format } = c;
    let (p, whence) = if let Some(f) = file {
        let text = std::fs::read_to_string(&f)
            .with_context(|| format!("cannot read the protocol {}", f.display()))?;
        (
            Protocol::from_toml(&text).with_context(|| f.display().to_string())?,
            format!("{} (checked)", f.display()),
        )
    } else if db.path.exists() {
        let store = Store::open(&db.path, Access::ReadOnly)?;
        (
            session::frozen_protocol(&store)?,
            format!("frozen in {}", db.path.display()),
        )
    } else {
        (Protocol::paper(), "the default (the paper's)".into())
    };
    match format {
        ProtocolFormat::Toml => {
            outln!("# protocol: {whence}");
            out!("{}", p.to_toml());
        }
        ProtocolFormat::Json => outln!("{}", p.to_json()),
    }
    Ok(())
}

pub fn run(c: ParticipantCommand) -> anyhow::Result<()> {
    match c {
        ParticipantCommand::Add {
            db,
            role,
            code,
            gain,
        } => {
            let store = Store::open(&db.path, Access::Existing)?;
            let p = session::frozen_protocol(&store)?;
            let role = match role {
                RoleArg::Operator => Role::Operator,
                RoleArg::Bystander => Role::Bystander,
            };
            anyhow::ensure!(
                role == Role::Operator || gain.is_none(),
                "--gain is an operator's arbitration gain; bystanders have none"
            );
            let position = store.next_position(role)?;
            let code = match code {
                Some(c) => c,
                None => {
                    let prefix = if role == Role::Operator { "P" } else { "B" };
                    (position + 1..)
                        .map(|i| format!("{prefix}{i:02}"))
                        .find(|c| store.participant(c).ok().flatten().is_none())
                        .unwrap_or_default()
                }
            };
            let blocks = if role == Role::Operator {
                schedule(&p, position)
            } else {
                Vec::new()
            };
            let gain = (role == Role::Operator).then(|| gain.unwrap_or(p.arbitration.gain).get());
            store.add_participant(
                &NewParticipant {
                    code: code.clone(),
                    role,
                    position,
                    gain,
                    sim_seed: None,
                    enrolled_utime: WallClock.now_utime(),
                },
                &blocks,
            )?;
            let trials: usize = blocks.iter().map(|b| b.trials.len()).sum();
            outln!(
                "enrolled {code} as {} (position {position}{})",
                role.name(),
                if role == Role::Operator {
                    format!(", {trials} trials planned")
                } else {
                    String::new()
                }
            );
        }
        ParticipantCommand::List { db } => {
            let store = Store::open(&db.path, Access::ReadOnly)?;
            outln!(
                "{:<10} {:<10} {:>8} {:>6} {:>10}  enrolled",
                "code",
                "role",
                "position",
                "gain",
                "committed"
            );
            for p in store.participants()? {
                let progress = match p.role {
                    Role::Operator => format!("{}/{}", p.committed, p.planned),
                    Role::Bystander => {
                        let done = store.evaluator_progress(p.id)?;
                        format!("{}/{} sets", done.ranked.len(), done.sets)
                    }
                };
                outln!(
                    "{:<10} {:<10} {:>8} {:>6} {:>10}  {}",
                    p.code,
                    p.role.name(),
                    p.position,
                    p.gain.map_or("-".into(), |g| format!("{g}")),
                    progress,
                    p.enrolled_at
                );
            }
        }
    }
    Ok(())
}

pub fn schedule_preview(db: &DbArg, participants: u32) -> anyhow::Result<()> {
    let p = if db.path.exists() {
        session::frozen_protocol(&Store::open(&db.path, Access::ReadOnly)?)?
    } else {
        Protocol::paper()
    };
    out!("{}", preview(&p, participants));
    Ok(())
}
