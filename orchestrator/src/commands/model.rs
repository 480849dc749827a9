//! `telestudy model …` and `telestudy plan`.

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};
use orchestrator::planning::{model_show, models, plan_lines};
use planner::gmm::Covariance;
use planner::Hand;

use crate::cli::parse_hand;

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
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
        #[command(flatten)]
        planner: PlannerArgs,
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
pub enum Cov {
    Diagonal,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Text,
}

/// Which planner: the robot hand and its model files.
#[derive(Debug, Clone, clap::Args)]
pub struct PlannerArgs {
    /// Robot hand: human, mico3, gripper2, hand5.
    #[arg(long, value_parser = parse_hand)]
    pub hand: Hand,
    /// Robot model file (default: fitted from the shipped demonstrations).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Human model file, for intent inference and arbitration (default: shipped).
    #[arg(long)]
    pub human_model: Option<PathBuf>,
}

pub fn run(command: ModelCommand) -> anyhow::Result<()> {
    match command {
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
        ModelCommand::Show { planner, format } => {
            let p = load(&planner)?;
            let human = models::load_model(Hand::Human, planner.human_model.as_deref())?;
            let r = model_show::model_report(&p, &human)?;
            if format == Format::Json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                out!("{}", r.render());
            }
        }
        ModelCommand::Divergence { format } => {
            let m = model_show::divergence_matrix()?;
            if format == Format::Json {
                outln!("{}", serde_json::to_string_pretty(&m)?);
            } else {
                out!("{}", m.render());
            }
        }
    }
    Ok(())
}

fn load(a: &PlannerArgs) -> Result<planner::Planner, models::ModelsError> {
    models::load_planner(a.hand, a.model.as_deref(), a.human_model.as_deref())
}

pub fn plan(planner: &PlannerArgs) -> anyhow::Result<()> {
    let p = load(planner)?;
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    let r = plan_lines::plan_lines(&p, stdin.lock(), std::io::BufWriter::new(stdout.lock()))?;
    if r.errors > 0 {
        eprintln!(
            "telestudy plan: {} problems planned, {} lines refused",
            r.planned, r.errors
        );
    }
    Ok(())
}
