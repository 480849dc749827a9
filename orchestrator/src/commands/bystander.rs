//! `telestudy bystander run`: an evaluator's ranking session, on the full-screen console, from
//! lines on stdin, or ranked by the simulated evaluator (`--auto`).

use std::io::BufRead;
use std::sync::mpsc;

use clap::Subcommand;
use study::bystander::{self, BystanderDriver};

use super::session::ConsoleArgs;
use crate::cli::{parse_code, DbArg};

#[derive(Debug, Subcommand)]
pub enum BystanderCommand {
    /// Run (or resume) an evaluator's ranking session.
    Run {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_parser = parse_code)]
        evaluator: String,
        /// The simulated evaluator ranks.
        #[arg(long)]
        auto: bool,
        #[command(flatten)]
        console: ConsoleArgs,
    },
}

pub fn run(c: BystanderCommand) -> anyhow::Result<()> {
    let BystanderCommand::Run {
        db,
        evaluator,
        auto,
        console: console_args,
    } = c;
    let keys = console_args.keymap()?;
    if !auto && console_args.full_screen() {
        let n = orchestrator::console::run_bystander(&db.path, &evaluator, keys)?;
        outln!("{evaluator}: {n} sets ranked");
        return Ok(());
    }
    let (driver, interactive) = if auto {
        (BystanderDriver::Auto, false)
    } else {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut orders = Vec::new();
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                let labels: Vec<char> = line.chars().filter(|c| c.is_ascii_alphabetic()).collect();
                if labels.is_empty() {
                    continue;
                }
                orders.push(labels);
                if orders.len() == 3 && tx.send(std::mem::take(&mut orders)).is_err() {
                    break;
                }
            }
        });
        (BystanderDriver::Commands(rx), true)
    };
    let n = bystander::run(&db.path, &evaluator, driver, true, |shown, criteria| {
        if interactive {
            say!("set {} — task: {}", shown.set_id, shown.task.name());
            for (label, m) in &shown.labelled {
                if let Some(g) = &m.grasp {
                    say!(
                        "  {label}: robot {:?}\n     hand  {:?}",
                        g.robot_features
                            .iter()
                            .map(|v| (v * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>(),
                        g.human_features
                            .iter()
                            .map(|v| (v * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>()
                    );
                }
            }
            for c in criteria {
                say!("  rank on {}: the labels best first (e.g. B A C)", c.name());
            }
        }
    })?;
    outln!("{evaluator}: {n} sets ranked");
    Ok(())
}
