//! Rendering: each screen is drawn from its view model and the console's state, by
//! `impl Widget for &Ui`. Meaning is carried by text and marks; colour only repeats it.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{self, Canvas, Rectangle};
use ratatui::widgets::{Block, Clear, Paragraph, Widget, Wrap};

use crate::input::{ConsoleInput, Overlay, Screen, REPLAY_KEYS};
use crate::keymap::Bind;
use crate::view::{
    ArmView, Cell, HandView, HomeView, Phase, PlanView, QuestionnaireView, RankingView, ReplayView,
    SessionView, SideView, WorldView,
};

/// What is on the screen.
#[derive(Debug, Clone, Copy)]
pub enum ScreenView<'a> {
    Home(&'a HomeView),
    Session(&'a SessionView),
    Questionnaire(&'a SessionView, &'a QuestionnaireView),
    Ranking(&'a RankingView),
    Replay(&'a ReplayView),
}

impl ScreenView<'_> {
    pub fn screen(&self) -> Screen {
        match self {
            ScreenView::Home(_) => Screen::Home,
            ScreenView::Session(_) => Screen::Session,
            ScreenView::Questionnaire(..) => Screen::Questionnaire,
            ScreenView::Ranking(_) => Screen::Ranking,
            ScreenView::Replay(_) => Screen::Replay,
        }
    }
}

/// A screen and the console's state: the widget drawn every frame.
pub struct Ui<'a> {
    pub view: ScreenView<'a>,
    pub console: &'a ConsoleInput,
}

/// Smaller than this, the screen only says so (and the keys still work).
pub const MIN_WIDTH: u16 = 40;
pub const MIN_HEIGHT: u16 = 12;

const ALARM: Style = Style::new()
    .fg(Color::White)
    .bg(Color::Red)
    .add_modifier(Modifier::BOLD);
const BAD: Style = Style::new().fg(Color::Red).add_modifier(Modifier::BOLD);
const GOOD: Style = Style::new().fg(Color::Green);
const DIM: Style = Style::new().fg(Color::DarkGray);
const KEY: Style = Style::new().add_modifier(Modifier::REVERSED);

impl Widget for &Ui<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        if area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
            let msg = format!(
                "terminal {}x{}: telestudy needs {MIN_WIDTH}x{MIN_HEIGHT}. E-stop: {}",
                area.width,
                area.height,
                self.console.keys.label(Bind::EStop)
            );
            Paragraph::new(msg)
                .wrap(Wrap { trim: true })
                .render(area, buf);
            return;
        }
        let [top, body, bottom] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Min(0),
            Constraint::Length(1),
        ])
        .areas(area);
        header(&self.view, top, buf);
        match self.view {
            ScreenView::Home(h) => home(h, body, buf),
            ScreenView::Session(s) => session(s, body, buf),
            ScreenView::Questionnaire(s, q) => questionnaire(s, q, self.console, body, buf),
            ScreenView::Ranking(r) => ranking(r, self.console, body, buf),
            ScreenView::Replay(r) => replay(r, body, buf),
        }
        status_bar(self.console, self.view.screen(), bottom, buf);
        overlay(self.console, self.view.screen(), area, buf);
    }
}

fn header(view: &ScreenView<'_>, area: Rect, buf: &mut Buffer) {
    let (title, estop) = match view {
        ScreenView::Home(h) => (format!("telestudy · {}", h.study), Some(h.estop)),
        ScreenView::Session(s) | ScreenView::Questionnaire(s, _) => (
            format!(
                "telestudy · {} · {} · {}/{} committed{}",
                s.participant,
                s.phase.name(),
                s.committed,
                s.total,
                if s.paused { " · PAUSED" } else { "" }
            ),
            Some(s.estop),
        ),
        ScreenView::Ranking(r) => (
            format!("telestudy · bystander {} · {}", r.evaluator, r.progress),
            None,
        ),
        ScreenView::Replay(r) => (format!("telestudy · replay · {}", r.title), Some(r.estop)),
    };
    // What must be seen first: the e-stop, then required nodes not heard from; the title
    // after them, where a narrow terminal may cut it.
    let mut spans = Vec::new();
    if estop == Some(true) {
        spans.push(Span::styled(" E-STOP ENGAGED ", ALARM));
        spans.push(Span::raw(" "));
    }
    if let ScreenView::Session(s) | ScreenView::Questionnaire(s, _) = view {
        if !s.missing.is_empty() {
            spans.push(Span::styled(
                format!("MISSING: {} ", s.missing.join(", ")),
                BAD,
            ));
        }
    }
    spans.push(Span::styled(
        title,
        Style::new().add_modifier(Modifier::BOLD),
    ));
    Paragraph::new(Line::from(spans)).render(area, buf);
}

fn status_bar(console: &ConsoleInput, screen: Screen, area: Rect, buf: &mut Buffer) {
    let mut spans = Vec::new();
    for (i, (k, what)) in console.hints(screen).into_iter().enumerate() {
        spans.push(Span::styled(format!(" {k} "), KEY));
        spans.push(Span::raw(format!(" {what} ")));
        // The e-stop's key first, always; then what went wrong, then the other keys.
        if i == 0 {
            if let Some(h) = &console.hint {
                spans.push(Span::styled(format!("{h} "), BAD));
            }
        }
    }
    Paragraph::new(Line::from(spans)).render(area, buf);
}

fn home(h: &HomeView, area: Rect, buf: &mut Buffer) {
    let [proto, people] = Layout::vertical([
        Constraint::Length(h.protocol.len() as u16 + 2),
        Constraint::Min(0),
    ])
    .areas(area);
    let lines: Vec<Line> = h.protocol.iter().map(|l| Line::raw(l.clone())).collect();
    Paragraph::new(lines)
        .block(Block::bordered().title(" protocol "))
        .wrap(Wrap { trim: false })
        .render(proto, buf);
    let mut lines = vec![Line::styled(
        format!(
            "{:<8} {:<10} {:>8} {:>10} {:>8}",
            "code", "role", "planned", "committed", "aborted"
        ),
        DIM,
    )];
    for p in &h.participants {
        lines.push(Line::raw(format!(
            "{:<8} {:<10} {:>8} {:>10} {:>8}",
            p.code, p.role, p.planned, p.committed, p.aborted
        )));
    }
    lines.push(Line::raw(""));
    for n in &h.next {
        lines.push(Line::styled(
            n.clone(),
            Style::new().add_modifier(Modifier::BOLD),
        ));
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(" participants "))
        .render(people, buf);
}

fn session(s: &SessionView, area: Rect, buf: &mut Buffer) {
    let grid_h = s.grid.len() as u16 + 3;
    let [top, grid, live] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(grid_h),
        Constraint::Min(0),
    ])
    .areas(area);
    let [estop, trial] =
        Layout::horizontal([Constraint::Length(22), Constraint::Min(0)]).areas(top);
    estop_box(s.estop, estop, buf);
    trial_box(s, trial, buf);
    progress_grid(s, grid, buf);
    let cols = if live.width >= 120 { 3 } else { 2 };
    if cols == 3 {
        let [a, b, c] = Layout::horizontal([
            Constraint::Percentage(34),
            Constraint::Percentage(33),
            Constraint::Percentage(33),
        ])
        .areas(live);
        intent_panel(s.plan.as_ref(), a, buf);
        robot_panel(s.hand.as_ref(), s.arm.as_ref(), s.world.as_ref(), b, buf);
        bus_panel(s, c, buf);
    } else {
        let [a, b] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)])
            .areas(live);
        let [b1, b2] = Layout::vertical([Constraint::Length(6), Constraint::Min(0)]).areas(b);
        intent_panel(s.plan.as_ref(), a, buf);
        robot_panel(s.hand.as_ref(), s.arm.as_ref(), s.world.as_ref(), b1, buf);
        bus_panel(s, b2, buf);
    }
}

fn estop_box(engaged: bool, area: Rect, buf: &mut Buffer) {
    let (text, style) = if engaged {
        ("E-STOP ENGAGED", ALARM)
    } else {
        ("e-stop: off", GOOD)
    };
    Paragraph::new(Line::styled(text, style).centered())
        .block(Block::bordered().border_style(if engaged { BAD } else { Style::new() }))
        .render(area, buf);
}

fn trial_box(s: &SessionView, area: Rect, buf: &mut Buffer) {
    let lines = match (&s.current, s.phase) {
        (_, Phase::Done) => vec![Line::raw("every planned trial is committed")],
        (Some(c), phase) => {
            let what = format!(
                "block {} {} · {} · {} {}/{}",
                c.block + 1,
                c.controller,
                c.task,
                if c.training { "training" } else { "trial" },
                c.trial,
                c.trials
            );
            let clock = if phase == Phase::Running {
                format!(
                    "{:.1} of {:.0} s · attempts {} of {}",
                    c.elapsed_s, c.timeout_s, c.attempts, c.max_attempts
                )
            } else {
                phase.name().to_string()
            };
            vec![
                Line::styled(what, Style::new().add_modifier(Modifier::BOLD)),
                Line::raw(clock),
            ]
        }
        (None, phase) => vec![Line::raw(phase.name())],
    };
    Paragraph::new(lines)
        .block(Block::bordered().title(" trial "))
        .render(area, buf);
}

fn progress_grid(s: &SessionView, area: Rect, buf: &mut Buffer) {
    let mut lines = Vec::new();
    for b in &s.grid {
        let mut spans = vec![Span::raw(format!("{:<10}", b.label))];
        for t in &b.tasks {
            spans.push(Span::styled(format!(" {} ", t.task), DIM));
            spans.extend(t.training.iter().map(|c| cell(*c)));
            if !t.training.is_empty() {
                spans.push(Span::raw(" "));
            }
            spans.extend(t.trials.iter().map(|c| cell(*c)));
        }
        lines.push(Line::from(spans));
    }
    lines.push(Line::styled(
        "# done  > current  x aborted  . to do   (training, then trials)",
        DIM,
    ));
    Paragraph::new(lines)
        .block(Block::bordered().title(" progress "))
        .render(area, buf);
}

fn cell(c: Cell) -> Span<'static> {
    let style = match c {
        Cell::Done => GOOD,
        Cell::Current => Style::new().add_modifier(Modifier::BOLD | Modifier::REVERSED),
        Cell::Aborted => BAD,
        Cell::ToDo => DIM,
    };
    Span::styled(c.mark().to_string(), style)
}

/// A bar of `width` cells for a value in 0..1, in eighths.
fn bar(v: f64, width: usize) -> String {
    const EIGHTHS: [char; 8] = [' ', '▏', '▎', '▍', '▌', '▋', '▊', '▉'];
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let eighths = (v * width as f64 * 8.0).round() as usize;
    let mut s = "█".repeat(eighths / 8);
    if !eighths.is_multiple_of(8) && s.chars().count() < width {
        s.push(EIGHTHS[eighths % 8]);
    }
    format!("{s:<width$}")
}

fn intent_panel(plan: Option<&PlanView>, area: Rect, buf: &mut Buffer) {
    let mut lines = Vec::new();
    match plan {
        None => lines.push(Line::styled("no plan yet", DIM)),
        Some(p) => {
            let inner_h = area.height.saturating_sub(2) as usize;
            let full = inner_h >= 1 + p.p_task.len() + 1 + p.combinations.len() + 2;
            if full {
                let w = (area.width as usize).saturating_sub(18).clamp(4, 30);
                lines.push(Line::styled(format!("P(w), {}", p.controller), DIM));
                for (task, v) in &p.p_task {
                    lines.push(Line::raw(format!("{task:<9}{} {v:.2}", bar(*v, w))));
                }
            } else {
                let tasks: Vec<String> = p
                    .p_task
                    .iter()
                    .map(|(t, v)| format!("{t} {v:.2}"))
                    .collect();
                lines.push(Line::raw(format!("P(w) {}", tasks.join(" "))));
            }
            if full {
                let w2 = (area.width as usize).saturating_sub(22).clamp(2, 30) / 2;
                lines.push(Line::styled(
                    format!("{:<5}{:<w$}  {}", "k", "Pᴴ", "Pᴿ", w = w2 + 5),
                    DIM,
                ));
                for (i, name) in p.combinations.iter().enumerate() {
                    let h = p.p_human.get(i).copied().unwrap_or(0.0);
                    let r = p.p_robot.get(i).copied().unwrap_or(0.0);
                    lines.push(Line::raw(format!(
                        "{name:<5}{} {h:.2}  {} {r:.2}",
                        bar(h, w2),
                        bar(r, w2)
                    )));
                }
            } else {
                // Two combinations a line, Pᴴ then Pᴿ.
                lines.push(Line::styled("k    Pᴴ   Pᴿ  | k    Pᴴ   Pᴿ", DIM));
                let cell = |i: usize| {
                    format!(
                        "{:<4} {:.2} {:.2}",
                        p.combinations[i],
                        p.p_human.get(i).copied().unwrap_or(0.0),
                        p.p_robot.get(i).copied().unwrap_or(0.0)
                    )
                };
                let n = p.combinations.len();
                for i in (0..n).step_by(2) {
                    let right = if i + 1 < n {
                        cell(i + 1)
                    } else {
                        String::new()
                    };
                    lines.push(Line::raw(format!("{} | {right}", cell(i))));
                }
            }
            let mean_w = if p.weights.is_empty() {
                0.0
            } else {
                p.weights.iter().sum::<f64>() / p.weights.len() as f64
            };
            let all: Vec<String> = p.weights.iter().map(|w| format!("{w:.2}")).collect();
            let all = format!("w {}  γ {:.2}", all.join(" "), p.gamma);
            // Every weight when they fit, else their mean and least.
            if all.chars().count() + 2 <= area.width as usize {
                lines.push(Line::raw(all));
            } else {
                lines.push(Line::raw(format!(
                    "weights mean {mean_w:.2} min {:.2}  γ {:.2}",
                    p.weights
                        .iter()
                        .copied()
                        .fold(f64::INFINITY, f64::min)
                        .min(1.0),
                    p.gamma
                )));
            }
            lines.push(Line::raw(format!(
                "solve {:.1} ms · {}",
                p.solve_ms, p.status
            )));
        }
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(" intent & arbitration "))
        .render(area, buf);
}

fn robot_panel(
    hand: Option<&HandView>,
    arm: Option<&ArmView>,
    world: Option<&WorldView>,
    area: Rect,
    buf: &mut Buffer,
) {
    let mut lines = Vec::new();
    match hand {
        Some(h) => {
            let (t, style) = if h.tracking {
                ("tracking", GOOD)
            } else {
                ("HAND LOST", BAD)
            };
            lines.push(Line::from(vec![
                Span::raw(format!("hand {:.0} Hz ", h.rate_hz)),
                Span::styled(t, style),
                Span::raw(format!(" conf {:.2}", h.confidence)),
            ]));
            lines.push(Line::raw(format!(
                " at {:+.2} {:+.2} {:+.2} m curl {}",
                h.position[0],
                h.position[1],
                h.position[2],
                h.fingers
                    .iter()
                    .map(|f| format!("{:.0}", (f * 9.0).clamp(0.0, 9.0)))
                    .collect::<String>()
            )));
        }
        None => lines.push(Line::styled("hand: no HAND_POSE yet", BAD)),
    }
    match arm {
        Some(a) => {
            let mut spans = vec![Span::raw(format!("arm {}", a.state))];
            if a.estop_latched {
                spans.push(Span::styled(" LATCHED", BAD));
            }
            spans.push(Span::raw(format!(
                " at {:+.2} {:+.2} {:+.2}",
                a.position[0], a.position[1], a.position[2]
            )));
            lines.push(Line::from(spans));
            if !a.fault.is_empty() {
                lines.push(Line::styled(format!(" {}", a.fault), BAD));
            }
        }
        None => lines.push(Line::styled("arm: no status yet", BAD)),
    }
    match world {
        Some(w) => lines.push(Line::raw(format!(
            "cup {} · attempts {}",
            w.object, w.attempts
        ))),
        None => lines.push(Line::styled("world: no state yet", DIM)),
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(" hand, arm, cup "))
        .render(area, buf);
}

fn bus_panel(s: &SessionView, area: Rect, buf: &mut Buffer) {
    let mut lines = Vec::new();
    let mut spans = vec![Span::raw("nodes ")];
    for n in &s.nodes {
        let (mark, style) = match (n.present, n.required) {
            (true, _) => ("ok", GOOD),
            (false, true) => ("MISSING", BAD),
            (false, false) => ("absent", DIM),
        };
        spans.push(Span::raw(format!("{} ", n.name)));
        spans.push(Span::styled(format!("{mark} "), style));
        // A clock off from the orchestrator's beyond the bound: its utimes, and the planner's
        // stale check, are off by as much.
        if let Some(ms) = n.clock_ahead_ms.filter(|ms| ms.abs() > s.max_clock_skew_ms) {
            spans.push(Span::styled(format!("clock {ms:+.0}ms "), BAD));
        }
    }
    lines.push(Line::from(spans));
    lines.push(Line::styled(
        format!(
            "{:<13}{:>6}{:>7}{:>5}{:>4}",
            "channel", "Hz", "KiB/s", "gap", "err"
        ),
        DIM,
    ));
    for c in &s.channels {
        let style = if c.decode_errors > 0 || c.gaps > 0 {
            BAD
        } else {
            Style::new()
        };
        lines.push(Line::styled(
            format!(
                "{:<13}{:>6.1}{:>7.1}{:>5}{:>4}",
                truncate(&c.channel, 12),
                c.hz,
                c.kib_s,
                c.gaps,
                c.decode_errors
            ),
            style,
        ));
    }
    for l in s.log.iter().rev().take(3).rev() {
        lines.push(Line::styled(l.clone(), DIM));
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(format!(" bus · log: {} lost ", s.lost)))
        .render(area, buf);
}

fn replay(r: &ReplayView, area: Rect, buf: &mut Buffer) {
    // The panels as tall as the plan needs (P(w), the eight combinations, weights, solve);
    // the messages below get the rest.
    let [top, live, recent] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Max(17),
        Constraint::Min(3),
    ])
    .areas(area);
    let (mark, style) = if r.playing {
        ("▶ playing", GOOD)
    } else {
        (r.state.as_str(), Style::new().add_modifier(Modifier::BOLD))
    };
    let mark = if r.playing {
        mark.to_string()
    } else {
        format!("‖ {mark}")
    };
    let inner = usize::from(top.width.saturating_sub(2));
    let clock = format!(" {:.2} / {:.2} s ", r.position_s, r.duration_s);
    let width = inner.saturating_sub(clock.chars().count() + 2).max(4);
    let fraction = if r.duration_s > 0.0 {
        r.position_s / r.duration_s
    } else {
        0.0
    };
    Paragraph::new(vec![
        Line::from(vec![
            Span::styled(mark, style),
            Span::raw(format!(
                " · {} · frame {} of {} · {} published",
                r.speed, r.frame.0, r.frame.1, r.published
            )),
        ]),
        Line::raw(format!("[{}]{clock}", bar(fraction, width))),
    ])
    .block(Block::bordered().title(format!(" replay: {} ", r.target)))
    .render(top, buf);
    let [a, b] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(live);
    intent_panel(r.plan.as_ref(), a, buf);
    robot_panel(r.hand.as_ref(), r.arm.as_ref(), r.world.as_ref(), b, buf);
    let rows = usize::from(recent.height.saturating_sub(2));
    let lines: Vec<Line> = r
        .recent
        .iter()
        .skip(r.recent.len().saturating_sub(rows))
        .map(|l| Line::raw(l.clone()))
        .collect();
    Paragraph::new(lines)
        .block(Block::bordered().title(" last messages before the position "))
        .render(recent, buf);
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

fn questionnaire(
    s: &SessionView,
    q: &QuestionnaireView,
    console: &ConsoleInput,
    area: Rect,
    buf: &mut Buffer,
) {
    let [head, items] = Layout::vertical([Constraint::Length(3), Constraint::Min(0)]).areas(area);
    let scale = match (q.labels.first(), q.labels.last()) {
        (Some(a), Some(b)) => format!("1 = {a} … {} = {b}", q.points),
        _ => format!("1 … {}", q.points),
    };
    Paragraph::new(vec![
        Line::styled(
            format!("{} · {}", q.trial, q.outcome),
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Line::raw(scale),
    ])
    .block(Block::bordered().title(format!(
        " questionnaire ({}) ",
        if s.estop {
            "E-STOP ENGAGED"
        } else {
            "answer every item"
        }
    )))
    .render(head, buf);
    let f = &console.form;
    // "  1. " before the text, " (−)" after it, then 3 cells a point and a "?".
    let scale_w = q.points as usize * 3 + 1;
    let text_w = (items.width as usize)
        .saturating_sub(2 + 5 + 4 + 1 + scale_w)
        .max(8);
    let mut lines = Vec::new();
    for (i, item) in q.items.iter().enumerate() {
        let chosen = f.answers.get(i).copied().flatten();
        let here = i == f.cursor;
        let mut spans = vec![Span::styled(
            format!("{}{:>2}. ", if here { '▶' } else { ' ' }, i + 1),
            if here { KEY } else { Style::new() },
        )];
        let text = truncate(&item.text, text_w);
        let neg = if item.negative { " (−)" } else { "" };
        spans.push(Span::raw(format!("{text:<text_w$}{neg:<4} ")));
        for v in 1..=q.points {
            if chosen == Some(v) {
                spans.push(Span::styled(format!("[{v}]"), KEY));
            } else {
                spans.push(Span::styled(format!(" {v} "), DIM));
            }
        }
        if chosen.is_none() {
            spans.push(Span::styled("?", BAD));
        }
        lines.push(Line::from(spans));
    }
    let answered = f.answers.iter().filter(|a| a.is_some()).count();
    lines.push(Line::raw(""));
    lines.push(Line::raw(format!(
        "{answered} of {} answered; (−) marks a negative item. Enter submits and commits.",
        q.items.len()
    )));
    Paragraph::new(lines)
        .block(Block::bordered())
        .render(items, buf);
}

fn ranking(r: &RankingView, console: &ConsoleInput, area: Rect, buf: &mut Buffer) {
    let crit_h = r.criteria.len() as u16 + 2;
    let [head, pics, ranks] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(4),
        Constraint::Length(crit_h),
    ])
    .areas(area);
    Paragraph::new(Line::styled(
        format!(
            "task: {}   (side view: the cup, a palm and its fingers)",
            r.task
        ),
        Style::new().add_modifier(Modifier::BOLD),
    ))
    .render(head, buf);
    let n = 1 + r.grasps.len() as u32;
    let cols = Layout::horizontal(vec![Constraint::Ratio(1, n); n as usize]).split(pics);
    side_view("operator's hand", r.hand, r.cup, cols[0], buf);
    for (i, (label, g)) in r.grasps.iter().enumerate() {
        side_view(&format!("robot {label}"), *g, r.cup, cols[i + 1], buf);
    }
    let rf = &console.rank;
    let mut lines = Vec::new();
    for (i, c) in r.criteria.iter().enumerate() {
        let here = i == rf.criterion;
        let order = rf.orders.get(i).cloned().unwrap_or_default();
        let shown: Vec<String> = (0..r.grasps.len())
            .map(|k| {
                order
                    .get(k)
                    .and_then(|&j| r.grasps.get(j))
                    .map_or("_".to_string(), |(l, _)| l.to_string())
            })
            .collect();
        lines.push(Line::from(vec![
            Span::styled(
                format!("{}{c:<18}", if here { '▶' } else { ' ' }),
                if here { KEY } else { Style::new() },
            ),
            Span::raw(format!(" best → worst: {}", shown.join(" "))),
        ]));
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(" rank each criterion: press the labels, best first "))
        .render(ranks, buf);
}

/// Palm and fingers against the cup, seen from the side (metres).
fn side_view(title: &str, g: Option<SideView>, cup: (f64, f64), area: Rect, buf: &mut Buffer) {
    let (radius, height) = cup;
    Canvas::default()
        .block(Block::bordered().title(format!(" {title} ")))
        .marker(Marker::Braille)
        .x_bounds([-0.15, 0.15])
        .y_bounds([-0.02, 0.22])
        .paint(move |ctx| {
            ctx.draw(&Rectangle {
                x: -radius,
                y: 0.0,
                width: 2.0 * radius,
                height,
                color: Color::Yellow,
            });
            ctx.draw(&canvas::Line {
                x1: -0.15,
                y1: 0.0,
                x2: 0.15,
                y2: 0.0,
                color: Color::DarkGray,
            });
            if let Some(g) = g {
                let (c, s) = (g.pitch.cos(), g.pitch.sin());
                // The palm: 8 cm across, perpendicular to where the fingers point.
                let (px, pz) = (-s * 0.04, c * 0.04);
                ctx.draw(&canvas::Line {
                    x1: g.x - px,
                    y1: g.z - pz,
                    x2: g.x + px,
                    y2: g.z + pz,
                    color: Color::Cyan,
                });
                // Two fingers from the palm's ends, bending toward each other as they close.
                for side in [-1.0, 1.0] {
                    let bend = side * g.closure.clamp(0.0, 1.0) * 1.2;
                    let (bx, bz) = (g.x + side * px, g.z + side * pz);
                    let a = g.pitch - bend;
                    let (mx, mz) = (bx + a.cos() * 0.04, bz + a.sin() * 0.04);
                    let a2 = a - bend;
                    ctx.draw(&canvas::Line {
                        x1: bx,
                        y1: bz,
                        x2: mx,
                        y2: mz,
                        color: Color::Cyan,
                    });
                    ctx.draw(&canvas::Line {
                        x1: mx,
                        y1: mz,
                        x2: mx + a2.cos() * 0.03,
                        y2: mz + a2.sin() * 0.03,
                        color: Color::Cyan,
                    });
                }
            }
        })
        .render(area, buf);
}

fn centered(area: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(area.width);
    let h = h.min(area.height);
    Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    }
}

fn overlay(console: &ConsoleInput, screen: Screen, area: Rect, buf: &mut Buffer) {
    match &console.overlay {
        Overlay::None => {}
        Overlay::Help => {
            let mut lines = vec![Line::styled(
                "Every key of this screen (any key closes this help):",
                Style::new().add_modifier(Modifier::BOLD),
            )];
            let binds: &[Bind] = match screen {
                Screen::Session => &Bind::ALL,
                Screen::Questionnaire => &[
                    Bind::EStop,
                    Bind::ResetEStop,
                    Bind::Note,
                    Bind::Quit,
                    Bind::Help,
                ],
                Screen::Replay => &[
                    Bind::EStop,
                    Bind::ResetEStop,
                    Bind::Pause,
                    Bind::Quit,
                    Bind::Help,
                ],
                _ => &[Bind::EStop, Bind::ResetEStop, Bind::Quit, Bind::Help],
            };
            for b in binds {
                lines.push(Line::from(vec![
                    Span::styled(format!(" {:<12}", console.keys.label(*b)), KEY),
                    Span::raw(format!(" {}", b.describe())),
                ]));
            }
            let extra: &[(&str, &str)] = match screen {
                Screen::Home => &[("Enter", "begin the session")],
                Screen::Session => &[],
                Screen::Questionnaire => &[
                    ("1-7", "answer the item, go to the next"),
                    ("← →", "lower / raise the answer"),
                    ("↑ ↓ Tab", "previous / next item"),
                    ("Enter", "submit (every item answered): commits the trial"),
                ],
                Screen::Replay => &REPLAY_KEYS,
                Screen::Ranking => &[
                    ("A B C", "rank the grasps on this criterion, best first"),
                    ("Tab ↑ ↓", "next / previous criterion"),
                    ("Backspace", "take back the last label"),
                    ("Enter", "submit the set (every criterion ranked)"),
                ],
            };
            for (k, what) in extra {
                lines.push(Line::from(vec![
                    Span::styled(format!(" {k:<12}"), KEY),
                    Span::raw(format!(" {what}")),
                ]));
            }
            let r = centered(area, 72, lines.len() as u16 + 2);
            Clear.render(r, buf);
            Paragraph::new(lines)
                .block(Block::bordered().title(" help "))
                .render(r, buf);
        }
        Overlay::Confirm(c) => {
            // As many rows as the question needs, wrapped, with the answer line below it.
            let w = 64.min(area.width);
            let inner = usize::from(w.saturating_sub(2)).max(1);
            let rows = c.question().chars().count().div_ceil(inner) as u16;
            let r = centered(area, w, rows + 4);
            Clear.render(r, buf);
            Paragraph::new(vec![
                Line::raw(c.question()),
                Line::raw(""),
                Line::raw("y: yes   any other key: no"),
            ])
            .wrap(Wrap { trim: true })
            .block(Block::bordered().title(" confirm "))
            .render(r, buf);
        }
        Overlay::Note(text) => {
            let r = centered(area, 70, 5);
            Clear.render(r, buf);
            Paragraph::new(vec![
                Line::raw(format!("{text}▏")),
                Line::raw(""),
                Line::styled("Enter: store the note   Esc: cancel   Ctrl-E: e-stop", DIM),
            ])
            .wrap(Wrap { trim: false })
            .block(Block::bordered().title(" note "))
            .render(r, buf);
        }
    }
}
