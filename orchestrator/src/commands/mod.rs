//! One function per subcommand: each turns its parsed arguments into typed configurations and
//! calls the library (`orchestrator`, `rig`).

mod model;
mod node;
mod rig;
mod study;

use std::time::Duration;

use ::rig::clock::{Clock, WallClock};

use crate::cli::Command;

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Smoke { lcm_url, timeout } => smoke(lcm_url, timeout),
        Command::Model { command } => model::run(command),
        Command::Plan { planner } => model::plan(&planner),
        Command::Node { node } => node::run(node),
        Command::Rig { command } => rig::run(command),
        Command::Init { db, protocol } => study::init(&db, protocol.as_deref()),
        Command::Protocol { command } => study::protocol(command),
        Command::Participant { command } => study::participant(command),
        Command::Schedule { db, participants } => study::schedule_preview(&db, participants),
        Command::Session { command } => study::session(command),
        Command::Bystander { command } => study::bystander_run(command),
        Command::Sql {
            db,
            statement,
            csv,
            json,
        } => study::sql(&db, &statement, csv, json),
        Command::Export { db, csv } => study::export(&db, &csv),
        Command::Log { command } => study::log(command),
        Command::Demo {
            db,
            operators,
            bystanders,
            seed,
            jobs,
            into_study,
            protocol,
        } => study::demo_run(
            &db,
            study::DemoArgs {
                operators,
                bystanders,
                seed,
                jobs,
                into_study,
                protocol,
            },
        ),
    }
}

fn smoke(url: Option<lcm::Url>, timeout: f64) -> anyhow::Result<()> {
    let cfg = orchestrator::smoke::SmokeConfig {
        url,
        timeout: Duration::from_secs_f64(timeout),
    };
    let report = orchestrator::smoke::run(&cfg, WallClock.now_utime())?;
    print!("{}", report.render());
    anyhow::ensure!(
        report.decode_errors() == 0,
        "{} catalogue messages did not decode",
        report.decode_errors()
    );
    Ok(())
}
