//! `telestudy demo`: the whole simulated study into a database (operators in parallel, their
//! questionnaires, the bystanders' rankings), watched on the console's session screen with
//! `--tui`.

use std::path::PathBuf;

use orchestrator::planning::models;
use orchestrator::tables;
use planner::Hand;
use rig::clock::{Clock, WallClock};
use store::{Access, Store};
use study::demo::{self, DemoConfig};

use super::participant::read_protocol;
use crate::cli::DbArg;

/// `telestudy demo`'s options.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Simulated operators (each runs the whole protocol).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub operators: u32,
    /// Simulated bystanders (each ranks every set).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=10_000))]
    pub bystanders: u32,
    /// The seed of every random draw: the same seed gives the same study.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Operators simulated at once (default: the machine's cores).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub jobs: Option<u32>,
    /// Add the simulated participants to a database that holds a real study.
    #[arg(long)]
    pub into_study: bool,
    /// The protocol to rehearse (TOML; default: the paper's). --seed and --bystanders
    /// override its seed and number of evaluators.
    #[arg(long)]
    pub protocol: Option<PathBuf>,
    /// Watch it: the console's session screen, live, for the operator being simulated.
    #[arg(long)]
    pub tui: bool,
}

pub fn run(db: &DbArg, a: DemoArgs) -> anyhow::Result<()> {
    let DemoArgs {
        operators,
        bystanders,
        seed,
        jobs,
        into_study,
        protocol,
        tui,
    } = a;
    if tui {
        use std::io::IsTerminal;
        anyhow::ensure!(
            std::io::stdin().is_terminal() && std::io::stdout().is_terminal(),
            "--tui needs a terminal"
        );
    }
    let (_, base) = read_protocol(protocol.as_deref())?;
    let jobs = jobs.map_or_else(
        || std::thread::available_parallelism().map_or(2, |n| n.get()),
        |j| j as usize,
    );
    let planner = models::load_planner(Hand::Mico3, None, None)?;
    let t0 = std::time::Instant::now();
    let cfg = DemoConfig {
        operators,
        bystanders,
        seed,
        jobs,
        into_study,
        // Progress bars, unless the console owns the terminal.
        progress: !tui && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        protocol: base,
        watch: tui.then(demo::Watch::default),
    };
    eprintln!(
        "demo: {operators} simulated operators ({} at a time) and {bystanders} bystanders into {}",
        jobs.min(operators as usize).max(1),
        db.path.display()
    );
    let now = WallClock.now_utime();
    let r = match cfg.watch.clone() {
        Some(w) => orchestrator::console::watch_demo(&db.path, w, tui::Keymap::default(), || {
            demo::run(&db.path, &cfg, &planner, now)
        })??,
        None => demo::run(&db.path, &cfg, &planner, now)?,
    };
    let store = Store::open(&db.path, Access::ReadOnly)?;
    out!("{}", tables::summary(&store)?);
    let size = std::fs::metadata(&db.path).map(|m| m.len()).unwrap_or(0);
    outln!(
        "\n{} in {:.1} s: {} messages logged ({} dropped, {} lost), {} bystander sets; {:.0} MB{}",
        db.path.display(),
        t0.elapsed().as_secs_f64(),
        r.messages,
        r.dropped,
        r.lost,
        r.sets,
        size as f64 / 1e6,
        if r.resumed { " (resumed)" } else { "" }
    );
    let d = db.path.display();
    outln!("\nnext:");
    outln!("  telestudy report --db {d} --paper");
    outln!("  telestudy report --db {d} --plots figs/");
    outln!("  telestudy power --from {d}");
    outln!("  telestudy sql --db {d} \"SELECT controller, task, avg(success), count(*) FROM trial_results WHERE training = 0 GROUP BY 1, 2\"");
    outln!("  telestudy export --db {d} --csv results/");
    outln!("  telestudy session status --db {d}");
    outln!("  telestudy participant list --db {d}");
    Ok(())
}
