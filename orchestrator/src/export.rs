//! `telestudy export --csv`: the contract views as CSV files, streamed row by row, into a
//! directory that appears under its name only once every file in it is whole.
//!
//! The files are written into a hidden sibling (`.NAME.partial-PID`), synced, and the sibling
//! is renamed to NAME at the end: a full disk, a signal or an error removes the sibling and
//! says why; a kill that leaves no chance to clean up leaves only the sibling, whose name says
//! it is partial. Nothing existing is ever overwritten.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use store::{Store, VIEWS};

use crate::tables::{Format, RowWriter, Stop, WriteError};

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{}: already exists (an export never overwrites anything; name a new directory)", .0.display())]
    Exists(PathBuf),
    #[error("{}: cannot create the export's temporary directory", path.display())]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the export to {} failed at {what}; {cleanup}", dir.display())]
    Failed {
        dir: PathBuf,
        what: String,
        cleanup: String,
        #[source]
        source: Box<WriteError>,
    },
}

/// Where an export is written until it is complete.
pub fn partial_dir(dir: &Path) -> PathBuf {
    let name = dir
        .file_name()
        .map_or_else(|| "export".into(), |n| n.to_string_lossy().into_owned());
    let parent = dir.parent().filter(|p| !p.as_os_str().is_empty());
    parent
        .unwrap_or(Path::new("."))
        .join(format!(".{name}.partial-{}", std::process::id()))
}

/// Writes every view of [`VIEWS`] to `dir/VIEW.csv`; `each` hears of every file written (in
/// the temporary directory still) with its row count; `stop` is asked between rows. Returns the
/// rows written per view.
pub fn export_csv(
    store: &Store,
    dir: &Path,
    stop: Stop<'_>,
    mut each: impl FnMut(&str, u64),
) -> Result<Vec<(&'static str, u64)>, ExportError> {
    // A dangling symlink too: rename would replace it.
    if dir.symlink_metadata().is_ok() {
        return Err(ExportError::Exists(dir.to_owned()));
    }
    let tmp = partial_dir(dir);
    std::fs::create_dir(&tmp).map_err(|source| ExportError::Create {
        path: tmp.clone(),
        source,
    })?;
    let mut what = String::from("the start");
    let written = (|| {
        // The two largest views first: two views stream at once, each on its own core.
        let mut order: Vec<&'static str> = VIEWS.to_vec();
        order.sort_by_key(|v| !matches!(*v, "plans" | "hand_samples"));
        let mut jobs = Vec::with_capacity(order.len());
        for view in &order {
            what = format!("{view}.csv");
            let file = File::create_new(tmp.join(&what))?;
            let w =
                RowWriter::new(BufWriter::with_capacity(1 << 20, file), Format::Csv).stopping(stop);
            jobs.push((store::view_query(view)?, w));
        }
        what = String::from("the views");
        store.stream_csv_all(&mut jobs)?;
        let mut counts = Vec::with_capacity(order.len());
        for (view, (_, w)) in order.iter().zip(jobs) {
            what = format!("{view}.csv");
            let rows = w.rows();
            let file = w.finish()?.into_inner().map_err(|e| e.into_error())?;
            // Whole on disk before the directory can take its final name.
            file.sync_all()?;
            counts.push((*view, rows));
        }
        // In the views' order, for the reader.
        counts.sort_by_key(|(v, _)| VIEWS.iter().position(|x| x == v));
        for (view, rows) in &counts {
            each(view, *rows);
        }
        what = String::from("the end");
        if let Some(why) = stop() {
            return Err(WriteError::Stopped(why));
        }
        File::open(&tmp)?.sync_all()?;
        // Only if the name is still free: an empty directory made meanwhile would be replaced
        // (it holds nothing), anything else makes the rename fail.
        if dir.symlink_metadata().is_ok() {
            return Err(WriteError::Io(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("{} appeared meanwhile", dir.display()),
            )));
        }
        std::fs::rename(&tmp, dir)?;
        Ok(counts)
    })();
    if written.is_ok() {
        // The rename made durable; best effort: the export is complete whatever this says.
        let parent = dir.parent().filter(|p| !p.as_os_str().is_empty());
        let _ = File::open(parent.unwrap_or(Path::new("."))).and_then(|d| d.sync_all());
    }
    written.map_err(|source| {
        let cleanup = match std::fs::remove_dir_all(&tmp) {
            Ok(()) => format!(
                "nothing was left at {} (its partial files were removed)",
                dir.display()
            ),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                format!("nothing was left at {}", dir.display())
            }
            Err(e) => format!(
                "nothing was left at {}, but the partial files in {} could not be removed ({e})",
                dir.display(),
                tmp.display()
            ),
        };
        ExportError::Failed {
            dir: dir.to_owned(),
            what,
            cleanup,
            source: Box::new(source),
        }
    })
}
