//! `telestudy report --plots DIR`: the paper's figures as PNG, drawn from the report's tables
//! (so every plotted number is one the report prints): success rates with their intervals
//! (Fig. 7), geometric mean times (Fig. 8), Likert means per item (Fig. 9), and the bystanders'
//! rank distributions per criterion, overall and per task (Figs. 10–15). Each names the view
//! it comes from and its n. Text is drawn with a system font (DejaVu Sans, Debian's
//! fonts-dejavu-core), loaded once.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{MeanRow, RankCountRow, Report, SuccessRow};

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: cannot create the plot directory (it must not exist: nothing is overwritten)", .0.display())]
    Dir(PathBuf, #[source] std::io::Error),
    #[error("no font for the plots' text: install fonts-dejavu-core ({0})")]
    Font(String),
    #[error("{}: {why}", path.display())]
    Draw { path: PathBuf, why: String },
}

const FONTS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

fn font() -> Result<(), PlotError> {
    static LOADED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    LOADED
        .get_or_init(|| {
            let bytes = FONTS
                .iter()
                .find_map(|p| std::fs::read(p).ok())
                .ok_or_else(|| format!("none of {}", FONTS.join(", ")))?;
            // Registered for the process's lifetime.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| "DejaVuSans.ttf does not parse".to_string())
        })
        .clone()
        .map_err(PlotError::Font)
}

const CONTROLLERS: [(&str, RGBColor); 3] = [
    ("mimic", RGBColor(90, 90, 90)),
    ("knitro", RGBColor(0, 114, 178)),
    ("intent", RGBColor(213, 94, 0)),
];

/// One interval chart: per category, a point and its 95 % interval per controller.
struct Intervals<'a> {
    title: String,
    y_desc: &'a str,
    categories: Vec<String>,
    /// (category index, controller index, mean, low, high, n)
    points: Vec<(usize, usize, f64, f64, f64, usize)>,
    y_range: Option<(f64, f64)>,
    legend: SeriesLabelPosition,
    /// Lines under the chart, two columns (what the categories mean).
    notes: Vec<String>,
}

fn draw_intervals(path: &Path, c: &Intervals<'_>) -> Result<(), PlotError> {
    let err = |why: String| PlotError::Draw {
        path: path.to_owned(),
        why,
    };
    const NOTE_ROW: u32 = 22;
    let note_rows = c.notes.len().div_ceil(2) as u32;
    let footer = if note_rows == 0 {
        0
    } else {
        note_rows * NOTE_ROW + 12
    };
    let full = BitMapBackend::new(path, (1000, 560 + footer)).into_drawing_area();
    full.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (root, below) = full.split_vertically(560);
    for (i, note) in c.notes.iter().enumerate() {
        let (col, row) = ((i as u32) / note_rows.max(1), (i as u32) % note_rows.max(1));
        below
            .draw(&Text::new(
                note.clone(),
                (80 + 460 * col as i32, (row * NOTE_ROW) as i32),
                ("sans-serif", 15),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    let (lo, hi) = c.y_range.unwrap_or_else(|| {
        let lo = c.points.iter().map(|p| p.3).fold(f64::INFINITY, f64::min);
        let hi = c
            .points
            .iter()
            .map(|p| p.4)
            .fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi.is_finite() {
            let pad = (hi - lo).max(1e-9) * 0.1;
            // Headroom for the legend.
            ((lo - pad).max(0.0), hi + 4.0 * pad)
        } else {
            (0.0, 1.0)
        }
    });
    let n = c.categories.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(&c.title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), lo..hi)
        .map_err(|e| err(e.to_string()))?;
    let cats = c.categories.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&move |x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                cats.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(c.y_desc)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (ci, (name, color)) in CONTROLLERS.iter().enumerate() {
        let offset = (ci as f64 - 1.0) * 0.22;
        let pts: Vec<_> = c.points.iter().filter(|p| p.1 == ci).collect();
        // The largest cell: "all" for tasks, any item for the questionnaire.
        let total: usize = pts.iter().map(|p| p.5).max().unwrap_or(0);
        chart
            .draw_series(pts.iter().map(|p| {
                ErrorBar::new_vertical(
                    p.0 as f64 + offset,
                    p.3,
                    p.2,
                    p.4,
                    color.filled().stroke_width(2),
                    12,
                )
            }))
            .map_err(|e| err(e.to_string()))?
            .label(format!("{name} (n = {total})"))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(c.legend.clone())
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    full.present().map_err(|e| err(e.to_string()))
}

fn ci_of(c: &str) -> Option<usize> {
    CONTROLLERS.iter().position(|(n, _)| *n == c)
}

fn scopes() -> [&'static str; 4] {
    ["all", "use", "transfer", "handover"]
}

fn success_chart(rows: &[SuccessRow]) -> Intervals<'static> {
    // The Laplace estimate and its interval, drawn as any other interval.
    let as_means: Vec<MeanRow> = rows
        .iter()
        .map(|r| MeanRow {
            subject: r.task.clone(),
            controller: r.controller.clone(),
            n: r.n as usize,
            mean: r.laplace,
            ci_low: r.ci_low,
            ci_high: r.ci_high,
            kind: "success rate".into(),
            paper_mean: None,
            paper_ci_low: None,
            paper_ci_high: None,
        })
        .collect();
    let mut c = mean_chart(
        &as_means,
        scopes().iter().map(|s| s.to_string()).collect(),
        "Fig. 7: success rate, Laplace estimate and adjusted-Wald 95% CI (trial_results)".into(),
        "success rate",
        Some((0.0, 1.0)),
    );
    // The rates sit high: the legend goes below them.
    c.legend = SeriesLabelPosition::LowerLeft;
    c
}

fn mean_chart(
    rows: &[MeanRow],
    cats: Vec<String>,
    title: String,
    y_desc: &'static str,
    y_range: Option<(f64, f64)>,
) -> Intervals<'static> {
    Intervals {
        title,
        y_desc,
        points: rows
            .iter()
            .filter_map(|r| {
                let i = cats.iter().position(|c| *c == r.subject)?;
                Some((
                    i,
                    ci_of(&r.controller)?,
                    r.mean?,
                    r.ci_low?,
                    r.ci_high?,
                    r.n,
                ))
            })
            .collect(),
        categories: cats,
        y_range,
        // Above the data: the range leaves room for it.
        legend: SeriesLabelPosition::UpperRight,
        notes: Vec::new(),
    }
}

/// First/second/third choices per controller for one criterion and scope, as grouped bars.
fn draw_ranks(
    path: &Path,
    fig: u32,
    criterion: &str,
    task: &str,
    rows: &[&RankCountRow],
) -> Result<(), PlotError> {
    let err = |why: String| PlotError::Draw {
        path: path.to_owned(),
        why,
    };
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let max = rows
        .iter()
        .flat_map(|r| [r.first, r.second, r.third])
        .max()
        .unwrap_or(1)
        .max(1);
    let n: u32 = rows
        .iter()
        .map(|r| r.first + r.second + r.third)
        .sum::<u32>()
        / 3;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Fig. {fig}: bystanders, {}, {task}: how often ranked 1st / 2nd / 3rd (rankings_long, {n} rankings)",
                criterion.replace('_', " ")
            ),
            ("sans-serif", 19),
        )
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(60)
        // Headroom above the tallest bar for the legend.
        .build_cartesian_2d(-0.5f64..2.5f64, 0u32..(max + max * 2 / 5 + 1))
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(3)
        .x_label_formatter(&|x| match x.round() as i64 {
            0 => "1st choice".into(),
            1 => "2nd choice".into(),
            2 => "3rd choice".into(),
            _ => String::new(),
        })
        .y_desc("times chosen")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (ci, (name, color)) in CONTROLLERS.iter().enumerate() {
        let Some(r) = rows.iter().find(|r| r.controller == *name) else {
            continue;
        };
        let x0 = (ci as f64 - 1.0) * 0.27;
        chart
            .draw_series(
                [r.first, r.second, r.third]
                    .iter()
                    .enumerate()
                    .map(|(k, v)| {
                        let x = k as f64 + x0;
                        Rectangle::new([(x - 0.12, 0), (x + 0.12, *v)], color.filled())
                    }),
            )
            .map_err(|e| err(e.to_string()))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperMiddle)
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

/// Writes every figure into the new directory `dir`; returns the files written.
pub fn write(report: &Report, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    std::fs::create_dir(dir).map_err(|e| PlotError::Dir(dir.to_owned(), e))?;
    let mut written = Vec::new();
    let mut out = |name: &str| {
        let p = dir.join(name);
        written.push(p.clone());
        p
    };
    draw_intervals(&out("fig07_success.png"), &success_chart(&report.success))?;
    draw_intervals(
        &out("fig08_time.png"),
        &mean_chart(
            &report.time,
            scopes().iter().map(|s| s.to_string()).collect(),
            "Fig. 8: completion time of successful trials, geometric mean and 95% CI (trial_results)".into(),
            "seconds",
            None,
        ),
    )?;
    let mut items: Vec<String> = Vec::new();
    for r in &report.likert {
        let label = if r.kind == "negative" {
            format!("{} (-)", r.subject)
        } else {
            r.subject.clone()
        };
        if !items.contains(&label) {
            items.push(label);
        }
    }
    let likert: Vec<MeanRow> = report
        .likert
        .iter()
        .map(|r| MeanRow {
            subject: if r.kind == "negative" {
                format!("{} (-)", r.subject)
            } else {
                r.subject.clone()
            },
            ..r.clone()
        })
        .collect();
    let mut chart = mean_chart(
        &likert,
        items,
        "Fig. 9: questionnaire, mean answer and 95% t CI per item; (-) negative items (likert_answers)".into(),
        "answer (1 = strongly disagree, 7 = strongly agree)",
        // The scale, and room above it for the legend.
        Some((1.0, 8.6)),
    );
    // What each item asked, under the chart: the figure reads without the protocol.
    chart.notes = report
        .items
        .iter()
        .map(|(key, text)| format!("{key}: {text}"))
        .collect();
    draw_intervals(&out("fig09_likert.png"), &chart)?;
    let mut criteria: Vec<&str> = Vec::new();
    for r in &report.rankings {
        if !criteria.contains(&r.criterion.as_str()) {
            criteria.push(&r.criterion);
        }
    }
    // The paper's numbers: task completion in Figs. 10 (all tasks) and 11 (per task),
    // following in 12 and 13, preference in 14 and 15; a protocol's other criteria after them.
    let mut extra = 16;
    for crit in criteria {
        let fig = match crit {
            "task_completion" => 10,
            "following" => 12,
            "preference" => 14,
            _ => {
                extra += 2;
                extra - 2
            }
        };
        for scope in scopes() {
            let rows: Vec<&RankCountRow> = report
                .rankings
                .iter()
                .filter(|r| r.criterion == crit && r.task == scope)
                .collect();
            let fig = if scope == "all" { fig } else { fig + 1 };
            draw_ranks(
                &out(&format!("fig{fig:02}_{crit}_{scope}.png")),
                fig,
                crit,
                scope,
                &rows,
            )?;
        }
    }
    Ok(written)
}

/// The colours of a panel's lines: the omnibus test, then the three pairs.
const LINES: [RGBColor; 4] = [
    RGBColor(0, 0, 0),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
];

/// `telestudy power --plot FILE`: power against n, one panel per (table, subject, task), one
/// line per comparison in it (the omnibus test and the pairs), the 80 % and 90 % levels dashed.
pub fn power(report: &crate::power::PowerReport, path: &Path) -> Result<(), PlotError> {
    font()?;
    let err = |why: String| PlotError::Draw {
        path: path.to_owned(),
        why,
    };
    // Panels in the order the tests come.
    let mut panels: Vec<(&str, &str, &str)> = Vec::new();
    for s in &report.smallest_n {
        let key = (s.key.table, s.key.subject.as_str(), s.key.task.as_str());
        if !panels.contains(&key) {
            panels.push(key);
        }
    }
    const COLS: usize = 4;
    let (w, h) = (420u32, 300u32);
    let rows = panels.len().div_ceil(COLS).max(1);
    let root = BitMapBackend::new(path, (w * COLS as u32, h * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((rows, COLS));
    for ((table, subject, task), area) in panels.iter().zip(areas) {
        let lines: Vec<&crate::power::SmallestRow> = report
            .smallest_n
            .iter()
            .filter(|s| {
                (s.key.table, s.key.subject.as_str(), s.key.task.as_str())
                    == (*table, *subject, *task)
            })
            .collect();
        let points = |s: &crate::power::SmallestRow| -> Vec<(f64, f64)> {
            report
                .power
                .iter()
                .filter(|p| p.key == s.key)
                .map(|p| (p.n as f64, p.power))
                .collect()
        };
        let xs: Vec<f64> = lines.iter().flat_map(|s| points(s)).map(|p| p.0).collect();
        let (lo, hi) = xs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(*x), b.max(*x))
            });
        let (lo, hi) = if lo < hi {
            (lo, hi)
        } else {
            (lo - 1.0, lo + 1.0)
        };
        let mut chart = ChartBuilder::on(&area)
            .caption(
                if subject == task {
                    format!("{table}: {task}")
                } else {
                    format!("{table}: {subject}, {task}")
                },
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(36)
            .build_cartesian_2d(lo..hi, 0f64..1f64)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(if *table == "ranking_tests" {
                "evaluators"
            } else {
                "operators"
            })
            .y_labels(6)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for level in [0.8, 0.9] {
            chart
                .draw_series(DashedLineSeries::new(
                    [(lo, level), (hi, level)],
                    4,
                    4,
                    RGBColor(150, 150, 150).into(),
                ))
                .map_err(|e| err(e.to_string()))?;
        }
        for s in &lines {
            // One colour per comparison in every panel: the omnibus test black, each pair its own.
            let k = [
                ("mimic", "knitro"),
                ("mimic", "intent"),
                ("knitro", "intent"),
            ]
            .iter()
            .position(|p| *p == (s.key.a.as_str(), s.key.b.as_str()))
            .map_or(0, |i| i + 1);
            let color = LINES[k];
            let label = if s.key.a == "all" {
                s.key.test.to_string()
            } else {
                format!("{}-{}", s.key.a, s.key.b)
            };
            chart
                .draw_series(LineSeries::new(points(s), color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 14, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 11))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
