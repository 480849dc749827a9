//! `telestudy power`: how many operators and bystanders a study needs, by simulation of its
//! design from a pilot's effects or the paper's.

use std::path::PathBuf;

use anyhow::Context;
use orchestrator::power::effects::{Design, Effects};
use orchestrator::power::{self, PowerConfig};
use orchestrator::report::analysis::Sample;
use orchestrator::report::Sided;
use store::{Access, Store};
use study::protocol::Protocol;

use super::participant::read_protocol;
use crate::cli::{parse_grid, parse_level, Grid};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PowerFormat {
    /// The settings, then one row per test: its power at each n, its smallest n.
    Text,
    /// Settings, design, effects, every point and every smallest n.
    Json,
    /// The points and the smallest n in one CSV (a leading `section` column).
    Csv,
}

/// `telestudy power`'s options.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").args(["from", "paper"])))]
pub struct PowerArgs {
    /// The pilot study whose effects to draw from (default study.db, unless --paper).
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Draw from the paper's published Tables I, III and V-VII instead.
    #[arg(long)]
    pub paper: bool,
    /// Numbers of operators: A..B (8 values, evenly spaced), A..B:STEP (A, A+STEP, … up to B),
    /// or a list A,B,C.
    #[arg(long, default_value = "5..40", value_parser = parse_grid)]
    pub operators: Grid,
    /// Numbers of bystanders (evaluators), as --operators.
    #[arg(long, default_value = "10..60", value_parser = parse_grid)]
    pub bystanders: Grid,
    /// Simulated studies per point.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub replicates: u32,
    /// The tests' level.
    #[arg(long, default_value_t = 0.05, value_parser = parse_level)]
    pub alpha: f64,
    /// One-sided tests, in the direction of the effect (the paper's convention in Table II).
    #[arg(long)]
    pub one_sided: bool,
    /// The seed of every draw: the same seed gives the same numbers.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = PowerFormat::Text)]
    pub format: PowerFormat,
    /// Also draw power against n (PNG) into this new file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// The share of variance between operators (and between evaluators): assumed with --paper
    /// (default 0.2), replaces the pilot's estimate with --from.
    #[arg(long, value_parser = parse_share)]
    pub icc: Option<f64>,
    /// The design to plan (TOML; default: the pilot's protocol, or the paper's).
    #[arg(long)]
    pub protocol: Option<PathBuf>,
    /// Worker threads (default: the machine's cores; the numbers do not depend on it).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub jobs: Option<u32>,
}

fn parse_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..0.95).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share of variance in [0, 0.95)")),
    }
}

pub fn run(a: PowerArgs) -> anyhow::Result<()> {
    if let Some(p) = &a.plot {
        // Refused before anything is simulated: nothing is overwritten.
        anyhow::ensure!(
            !p.exists(),
            "{}: the plot file exists (nothing is overwritten)",
            p.display()
        );
    }
    let (effects, pilot_protocol) = if a.paper {
        (Effects::paper(a.icc.unwrap_or(0.2)), Protocol::paper())
    } else {
        let path = a.from.clone().unwrap_or_else(|| PathBuf::from("study.db"));
        let store = Store::open(&path, Access::ReadOnly)
            .with_context(|| format!("the pilot {} (or give --paper)", path.display()))?;
        let row = store
            .study()?
            .with_context(|| format!("{}: no study in it (telestudy init)", path.display()))?;
        let protocol = Protocol::from_toml(&row.protocol_toml)
            .with_context(|| format!("{}: its protocol", path.display()))?;
        let sample = Sample::from_rows(
            &store.analysed_trial_rows()?,
            &store.likert_rows()?,
            &store.rank_rows()?,
        );
        anyhow::ensure!(
            sample.operators.len() >= 2 || !sample.evaluators.is_empty(),
            "{}: a pilot needs analysed trials of 2 operators or more, or bystanders' rankings",
            path.display()
        );
        let mut e = Effects::from_pilot(&sample, a.icc, protocol.questionnaire.points);
        e.source = format!("{} ({})", e.source, path.display());
        (e, protocol)
    };
    let protocol = match &a.protocol {
        Some(f) => read_protocol(Some(f))?.1,
        None => pilot_protocol,
    };
    let design = Design::of(&protocol);
    let mut effects = effects;
    // A cell the design runs that the source has nothing for gets no trials: said.
    for (c, ctrl) in orchestrator::report::analysis::CONTROLLERS
        .iter()
        .enumerate()
    {
        for t in &design.tasks {
            if design.trials[c] > 0 && effects.success[c][t.index()].is_none() {
                effects.assumptions.push(format!(
                    "no {} trials of {} in the source: none drawn",
                    ctrl.name(),
                    t.name()
                ));
            }
        }
    }
    let cfg = PowerConfig {
        operators: a.operators.0,
        bystanders: a.bystanders.0,
        replicates: a.replicates as usize,
        alpha: a.alpha,
        sided: if a.one_sided { Sided::One } else { Sided::Two },
        seed: a.seed,
        threads: a.jobs.map_or_else(
            || std::thread::available_parallelism().map_or(2, |n| n.get()),
            |j| j as usize,
        ),
    };
    let total = (cfg.operators.len() + cfg.bystanders.len()) * cfg.replicates;
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(total as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("power [{bar:40}] {pos}/{len} studies {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut report = power::simulate(&effects, &design, &cfg, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if a.paper {
        report = report.with_paper();
    }
    if let Some(p) = &a.plot {
        orchestrator::report::plots::power(&report, p)?;
    }
    match a.format {
        PowerFormat::Text => out!("{}", report.render()),
        PowerFormat::Json => outln!("{}", serde_json::to_string_pretty(&report)?),
        PowerFormat::Csv => out!("{}", report.csv()),
    }
    if let Some(p) = &a.plot {
        eprintln!("plot: {}", p.display());
    }
    Ok(())
}
