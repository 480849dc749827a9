//! `telestudy`: parse the command line, validate it into a typed config, dispatch.

use std::process::ExitCode;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use clap::{Parser, Subcommand};

/// telestudy: run, record, replay and analyse a shared-control telemanipulation study.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Publish one message on every catalogue channel over LCM and print what came back.
    Smoke {
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Seconds to wait for the messages to come back.
        #[arg(long, default_value_t = 5.0, value_parser = positive_seconds)]
        timeout: f64,
    },
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

fn now_utime() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Smoke { lcm_url, timeout } => {
            let cfg = orchestrator::smoke::SmokeConfig {
                url: lcm_url,
                timeout: Duration::from_secs_f64(timeout),
            };
            let report = orchestrator::smoke::run(&cfg, now_utime())?;
            print!("{}", report.render());
            anyhow::ensure!(
                report.decode_errors() == 0,
                "{} catalogue messages did not decode",
                report.decode_errors()
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The whole chain: what failed, and why, down to the root cause.
            eprintln!("telestudy: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
