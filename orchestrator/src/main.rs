//! `telestudy`: parse the command line, validate it into a typed config, dispatch.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use clap::{Parser, Subcommand, ValueEnum};
use orchestrator::models;
use planner::gmm::Covariance;
use planner::Hand;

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
    /// Grasp models: demonstrations, fitting, inspection, divergences.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
    },
    /// Run one node of the rig.
    Node {
        #[command(subcommand)]
        node: NodeCommand,
    },
    /// Plan JSON problems from stdin (one per line), one JSON answer per line on stdout.
    Plan {
        /// Robot hand: human, mico3, gripper2, hand5.
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        /// Robot model file (default: fitted from the shipped demonstrations).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Human model file, for intent inference and arbitration (default: shipped).
        #[arg(long)]
        human_model: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum NodeCommand {
    /// HAND_POSE + TRIAL_CONTROL in; GRASP_PLAN, MICO_COMMAND and HEARTBEAT out.
    Planner {
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// MICO model file (default: fitted from the shipped demonstrations).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        human_model: Option<PathBuf>,
        /// Milliseconds after which a hand sample is stale (the node then holds).
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        stale_ms: u64,
        /// Heartbeat period in milliseconds (200 to 1000: 1 to 5 Hz).
        #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(200..=1000))]
        heartbeat_ms: u64,
        /// Stop after this many heartbeats (bounded runs); default: run until killed.
        #[arg(long)]
        heartbeats: Option<u64>,
    },
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Generate seeded demonstrations from the simulated world's ground truth (CSV).
    Demos {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        #[arg(long, default_value_t = models::SHIPPED_SEED)]
        seed: u64,
        #[arg(long, default_value_t = models::SHIPPED_PER_COMBINATION)]
        per_combination: usize,
        /// Output CSV (must not exist).
        #[arg(long)]
        out: PathBuf,
    },
    /// Fit a grasp model (EM) to demonstrations.
    Fit {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        /// CSV: the schema's feature columns and `tasks`.
        #[arg(long)]
        demos: PathBuf,
        /// Output model file (must not exist).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Cov::Diagonal)]
        covariance: Cov,
    },
    /// Print everything needed to rebuild the planner's objective.
    Show {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        human_model: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
    },
    /// The KL divergence matrix over the four hand structures (rows P, columns Q).
    Divergence {
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Cov {
    Diagonal,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    Json,
    Text,
}

fn parse_hand(s: &str) -> Result<Hand, String> {
    Hand::parse(s).ok_or_else(|| format!("unknown hand {s:?} (human, mico3, gripper2, hand5)"))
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
        }
        Command::Model { command } => match command {
            ModelCommand::Demos {
                hand,
                seed,
                per_combination,
                out,
            } => {
                let n = models::write_demos(hand, seed, per_combination, &out)?;
                eprintln!(
                    "wrote {n} demonstrations of {} to {}",
                    hand.name(),
                    out.display()
                );
            }
            ModelCommand::Fit {
                hand,
                demos,
                out,
                covariance,
            } => {
                let cov = match covariance {
                    Cov::Diagonal => Covariance::Diagonal,
                    Cov::Full => Covariance::Full,
                };
                let m = models::fit(hand, &demos, cov, &out)?;
                eprintln!(
                    "fitted {} components for {} to {}",
                    m.components.len(),
                    hand.name(),
                    out.display()
                );
            }
            ModelCommand::Show {
                hand,
                model,
                human_model,
                format,
            } => {
                let p = models::load_planner(hand, model.as_deref(), human_model.as_deref())?;
                let human = models::load_model(Hand::Human, human_model.as_deref())?;
                let r = models::report(&p, &human)?;
                if format == Format::Json {
                    println!("{}", serde_json::to_string_pretty(&r)?);
                } else {
                    println!(
                        "hand {}: features {}",
                        hand.name(),
                        r.feature_names.join(", ")
                    );
                    println!(
                        "lower {:?}\nupper {:?}\nscale {:?}",
                        r.lower, r.upper, r.scale
                    );
                    println!(
                        "gamma {:.4}, weights {:?}",
                        r.arbitration.gamma, r.arbitration.weights
                    );
                    for c in &r.components {
                        println!(
                            "{:<22} prior {:.4} mean {:?}",
                            c.combination, c.prior, c.mean
                        );
                    }
                }
            }
            ModelCommand::Divergence { format } => {
                let m = models::divergence_matrix()?;
                if format == Format::Json {
                    println!("{}", serde_json::to_string_pretty(&m)?);
                } else {
                    print!("{}", m.render());
                }
            }
        },
        Command::Node {
            node:
                NodeCommand::Planner {
                    lcm_url,
                    model,
                    human_model,
                    stale_ms,
                    heartbeat_ms,
                    heartbeats,
                },
        } => {
            let p = models::load_planner(Hand::Mico3, model.as_deref(), human_model.as_deref())?;
            let cfg = rig::planner_node::NodeConfig {
                stale_after: Duration::from_millis(stale_ms),
                ..Default::default()
            };
            let node = rig::planner_node::PlannerNode::new(p, cfg).map_err(anyhow::Error::msg)?;
            rig::planner_node::run(
                node,
                lcm_url.as_ref(),
                std::sync::Arc::new(rig::clock::WallClock),
                Duration::from_millis(heartbeat_ms),
                heartbeats,
            )?;
        }
        Command::Plan {
            hand,
            model,
            human_model,
        } => {
            let p = models::load_planner(hand, model.as_deref(), human_model.as_deref())?;
            let stdin = std::io::stdin();
            let stdout = std::io::stdout();
            let r = models::plan_lines(&p, stdin.lock(), std::io::BufWriter::new(stdout.lock()))?;
            if r.errors > 0 {
                eprintln!(
                    "telestudy plan: {} problems planned, {} lines refused",
                    r.planned, r.errors
                );
            }
        }
    }
    Ok(())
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
