//! `telestudy report`: the paper's tables from the analysed trials, answers and rankings, in
//! four formats, and with `--plots` its figures.

use std::path::Path;

use orchestrator::report::{self, RankUnit, ReportOptions, Sided};
use store::{Access, Store};

use crate::cli::DbArg;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReportFormat {
    /// Aligned tables, with the paper's values beside ours under --paper.
    Text,
    /// A heading and a pipe table per table.
    Markdown,
    /// The contract (ARCHITECTURE.md): one key per table, flat records.
    Json,
    /// One CSV of every table: a leading `table` column (the JSON key), then the fields.
    Csv,
}

pub fn run(
    db: &DbArg,
    format: ReportFormat,
    one_sided: bool,
    rank_unit: RankUnit,
    paper: bool,
    plots: Option<&Path>,
) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let sided = if one_sided { Sided::One } else { Sided::Two };
    let mut r = report::report(&store, ReportOptions { sided, rank_unit })?;
    if paper {
        r = r.with_paper();
    }
    // The figures first: a directory that exists is refused before anything is printed.
    let drawn = match plots {
        Some(dir) => report::plots::write(&r, dir)?,
        None => Vec::new(),
    };
    match format {
        ReportFormat::Text => out!("{}", r.render(sided)),
        ReportFormat::Markdown => out!("{}", r.markdown(sided)),
        ReportFormat::Json => outln!("{}", serde_json::to_string_pretty(&r)?),
        ReportFormat::Csv => out!("{}", r.csv(sided)),
    }
    for p in drawn {
        eprintln!("plot: {}", p.display());
    }
    Ok(())
}
