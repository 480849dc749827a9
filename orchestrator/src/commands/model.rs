//! `telestudy model …` and `telestudy plan`.

use orchestrator::{batch, models, reports};
use planner::gmm::Covariance;
use planner::Hand;

use crate::cli::{Cov, Format, ModelCommand, PlannerArgs};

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
            let r = reports::model_report(&p, &human)?;
            if format == Format::Json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                out!("{}", r.render());
            }
        }
        ModelCommand::Divergence { format } => {
            let m = reports::divergence_matrix()?;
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
    let r = batch::plan_lines(&p, stdin.lock(), std::io::BufWriter::new(stdout.lock()))?;
    if r.errors > 0 {
        eprintln!(
            "telestudy plan: {} problems planned, {} lines refused",
            r.planned, r.errors
        );
    }
    Ok(())
}
