//! The console's screens, drawn from its state and nothing else: `draw` is a
//! pure function of (`Console`, `Keymap`, `Theme`) and the frame's size, so the
//! tests render it into `ratatui`'s `TestBackend` at any size.
//!
//! A terminal of at least 150x44 shows every panel at once; a smaller one shows
//! the status line, one panel (the `next_panel` key cycles them) and the latest
//! message. Below 60x16 it only says that the terminal is too small.

mod replay;

use super::action::Action;
use super::keymap::Keymap;
pub use super::state::MIN_SIZE;
use super::state::{Console, JogFrame, Panel, STEPS};
use super::tools::{GripperState, SpindleState};
use super::watch::{self, Level, Quantity};
use crate::ik::Mode;
use crate::kinematics::{disks, tool_pose};
use crate::link::protocol::{MotorReport, MotorState, PackState, errors};
use crate::math::{Point, Vec3, deg};
use crate::motors::arm_motors;
use crate::profile::Profile;
use crate::shape::{ArmShape, CABLES_PER_SECTION, SECTION_NAMES};
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as Segment, Points};
use ratatui::widgets::{Block, Borders, Cell, Clear, Paragraph, Row, Table, Wrap};

/// A message this old is shown dimmed with its age; older still, the reason
/// nothing moves (if something stops it) takes the bottom line, s.
const FRESH: f64 = 5.0;
/// The bottom line grows to at most this many rows for a long message.
const MESSAGE_ROWS: usize = 3;
/// The smallest terminal that shows every panel at once.
pub const FULL_SIZE: (u16, u16) = (150, 44);

/// Colours, or (NO_COLOR, `--no-color`) none: then states are told apart by
/// symbols and by bold and reversed text.
#[derive(Debug, Clone, Copy)]
pub struct Theme {
    pub color: bool,
}

impl Theme {
    /// Colour unless `NO_COLOR` is set to anything non-empty or `no_color` is asked for.
    pub fn from_env(no_color: bool) -> Theme {
        let env = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
        Theme { color: !(no_color || env) }
    }

    fn paint(&self, color: Color, plain: Modifier) -> Style {
        if self.color { Style::new().fg(color) } else { Style::new().add_modifier(plain) }
    }

    fn fault(&self) -> Style {
        self.paint(Color::Red, Modifier::REVERSED).add_modifier(Modifier::BOLD)
    }

    fn warn(&self) -> Style {
        self.paint(Color::Yellow, Modifier::BOLD)
    }

    fn good(&self) -> Style {
        self.paint(Color::Green, Modifier::empty())
    }

    fn dim(&self) -> Style {
        self.paint(Color::DarkGray, Modifier::empty())
    }

    /// How near a limit is: a fraction of it past 80 % warns, past 95 % alarms.
    fn usage(&self, used: f64) -> Style {
        if used > 0.95 {
            self.fault()
        } else if used > 0.8 {
            self.warn()
        } else {
            Style::new()
        }
    }

    fn title(&self) -> Style {
        Style::new().add_modifier(Modifier::BOLD)
    }

    fn arm(&self, i: usize) -> Color {
        match (self.color, i) {
            (false, _) => Color::Reset,
            (true, 0) => Color::Cyan,
            (true, _) => Color::Magenta,
        }
    }
}

/// Draw the whole screen.
pub fn draw(frame: &mut Frame, console: &Console, keymap: &Keymap, theme: &Theme) {
    let area = frame.area();
    if area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1 {
        too_small(frame, area, console, keymap, theme);
        return;
    }
    let message = message_lines(console, keymap, theme, usize::from(area.width));
    let rows = message.len() as u16;
    // The status line takes a second row rather than lose its end.
    let status_text = status_line(console, theme);
    let status_rows = if status_text.width() > usize::from(area.width) { 2 } else { 1 };
    let [status, body, footer] =
        Layout::vertical([Constraint::Length(status_rows), Constraint::Min(0), Constraint::Length(rows)]).areas(area);
    frame.render_widget(Paragraph::new(status_text).wrap(Wrap { trim: true }), status);
    frame.render_widget(Paragraph::new(message), footer);
    if console.log_view.is_some() {
        log_screen(frame, body, console, keymap, theme);
        return;
    }
    if area.width >= FULL_SIZE.0 && area.height >= FULL_SIZE.1 {
        let [top, middle, bottom] =
            Layout::vertical([Constraint::Length(16), Constraint::Length(23), Constraint::Min(3)]).areas(body);
        // The link panel as wide as the arm views can spare: its long lines
        // (the recording's path, the arming state) then fit whole.
        let link_width = area.width.saturating_sub(64 + 40).clamp(44, 84);
        let [views, tip, link] =
            Layout::horizontal([Constraint::Min(30), Constraint::Length(64), Constraint::Length(link_width)])
                .areas(top);
        arm_views(frame, views, console, theme, true);
        tip_panel(frame, tip, console, theme, true);
        link_panel(frame, link, console, theme, true);
        let [cables, motors] =
            Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).areas(middle);
        cable_table(frame, cables, console, theme, true);
        motor_table(frame, motors, console, theme, true);
        let [sequence, log] = Layout::horizontal([Constraint::Length(64), Constraint::Min(0)]).areas(bottom);
        sequence_panel(frame, sequence, console, theme, true);
        log_panel(frame, log, console, theme, true);
    } else {
        match console.panel {
            Panel::Overview => {
                let [tip, views] = if body.width >= 120 {
                    Layout::horizontal([Constraint::Length(64), Constraint::Min(0)]).areas(body)
                } else {
                    Layout::vertical([Constraint::Length(13), Constraint::Min(0)]).areas(body)
                };
                tip_panel(frame, tip, console, theme, false);
                arm_views(frame, views, console, theme, false);
            }
            Panel::Sequence => sequence_panel(frame, body, console, theme, false),
            Panel::Cables => cable_table(frame, body, console, theme, false),
            Panel::Motors => motor_table(frame, body, console, theme, false),
            Panel::Link => {
                // Every line of the link panel (the gripper's and the recording's
                // last), with room for the long ones to wrap.
                let [link, log] = Layout::vertical([Constraint::Length(15), Constraint::Min(0)]).areas(body);
                link_panel(frame, link, console, theme, false);
                log_panel(frame, log, console, theme, false);
            }
        }
    }
    if let Some(text) = &console.prompt {
        prompt_line(frame, area, text, keymap, theme);
    }
    if console.help {
        match &console.replay {
            Some(r) => replay::help_overlay(frame, area, keymap, r, theme),
            None => help_overlay(frame, area, keymap, console, theme),
        }
    }
}

/// The file prompt, over the bottom of the screen.
fn prompt_line(frame: &mut Frame, area: Rect, text: &str, keymap: &Keymap, theme: &Theme) {
    // A stop key that types a character is text here, while another one is not.
    let stops = keymap.keys_for(Action::Stop);
    let stop = stops.iter().find(|k| !k.is_printable()).or(stops.first());
    let stop = stop.map_or("stop".to_string(), |k| k.to_string());
    let rect =
        Rect { x: area.x, y: area.y + area.height.saturating_sub(3), width: area.width, height: 3.min(area.height) };
    frame.render_widget(Clear, rect);
    let title = format!(" load a sequence (TOML, CSV, G-code): enter loads, {stop} cancels and stops ");
    let line = Line::from(vec![Span::raw(format!("file: {text}")), Span::styled("_", theme.title())]);
    frame.render_widget(Paragraph::new(line).block(block(title, true, theme)), rect);
}

fn sequence_panel(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    if let Some(r) = &console.replay {
        return replay::sequence_panel(frame, area, console, r, theme, boxed);
    }
    let title = folded_title(console, "sequence", boxed);
    let key = |a: Action| console.key(a);
    let Some(run) = &console.sequence else {
        let lines = vec![
            Line::raw(format!("no sequence loaded: {} loads one (or start with --path FILE)", key(Action::LoadPath))),
            Line::styled("e.g. profiles/paths/sample-removal.toml", theme.dim()),
        ];
        frame.render_widget(Paragraph::new(lines).block(block(title, boxed, theme)), area);
        return;
    };
    let plan = &run.plan;
    let mut lines = vec![Line::raw(format!("file     {}", run.path))];
    match plan.failures.first() {
        Some(f) => {
            lines.push(Line::styled("preflight FAILED: it will not run", theme.fault()));
            lines.push(Line::styled(format!("  {f}"), theme.warn()));
            lines.push(Line::styled(format!("  fix: {}", console.preflight_fix(run.from_home_passes)), theme.warn()));
        }
        None => lines.push(Line::styled(
            format!(
                "preflight passed: {} waypoints (+{}), cut within {:.3} mm",
                plan.waypoints, plan.inserted, plan.max_cut_deviation
            ),
            theme.good(),
        )),
    }
    let fraction = if plan.total_time > 0.0 { run.clock / plan.total_time } else { 0.0 };
    let state_style = match run.state {
        super::sequence::RunState::Running => theme.good().add_modifier(Modifier::BOLD),
        super::sequence::RunState::Paused { halted: Some(_) } | super::sequence::RunState::Failed => theme.fault(),
        _ => theme.title(),
    };
    lines.push(Line::from(vec![
        Span::raw("state    "),
        Span::styled(run.state.name(), state_style),
        Span::raw(format!(
            "  speed {}%  {:.1} / {:.1} s {} {:3.0}%",
            run.override_percent(),
            run.clock,
            plan.total_time,
            gauge(fraction, 10),
            100.0 * fraction
        )),
    ]));
    if let super::sequence::RunState::Paused { halted: Some(why) } = &run.state {
        lines.push(Line::styled(format!("halted   {why}"), theme.fault()));
    }
    if let Some(place) = run.place(&console.profile, run.clock) {
        let stage = &run.sequence.stages[place.stage];
        lines.push(Line::raw(format!(
            "stage    {} of {}: {}   point {} of {}",
            place.stage + 1,
            run.sequence.stages.len(),
            stage.name(),
            place.point + 1,
            plan.points.len()
        )));
    }
    let t = &run.tracking;
    lines.push(Line::raw(format!(
        "measured vs planned tip: now {:.2} mm, mean {:.2}, max {:.2}",
        t.last,
        t.mean(),
        t.max
    )));
    lines.push(Line::styled(
        format!(
            "{} run/pause  {} step  {} back  {} abort  {} speed  {} load",
            key(Action::RunPause),
            key(Action::StepForward),
            key(Action::StepBack),
            key(Action::Abort),
            key(Action::SpeedOverride),
            key(Action::LoadPath)
        ),
        theme.dim(),
    ));
    frame.render_widget(Paragraph::new(lines).block(block(title, boxed, theme)).wrap(Wrap { trim: false }), area);
}

/// A panel's frame: boxed when there is room, a titled rule when there is not.
fn block<'a>(title: impl Into<Line<'a>>, boxed: bool, theme: &Theme) -> Block<'a> {
    let borders = if boxed { Borders::ALL } else { Borders::TOP };
    Block::new().borders(borders).title(title).title_style(theme.title()).border_style(theme.dim())
}

/// The small-terminal title: this panel, and what `next_panel` shows next.
fn folded_title(console: &Console, name: &str, boxed: bool) -> String {
    if boxed { format!(" {name} ") } else { format!(" {name} (next: {}) ", console.panel.next().name()) }
}

fn pack_state(console: &Console) -> (&'static str, &'static str) {
    if console.estop() {
        return ("E-STOP", "!");
    }
    if console.link_lost {
        return ("LINK LOST", "x");
    }
    match console.pack.as_ref().map(|t| t.state) {
        None => ("NO TELEMETRY", "?"),
        Some(PackState::Fault) => ("FAULT", "!"),
        Some(PackState::Stopping) => ("STOPPING", "!"),
        Some(_) if console.arming.is_arming() => ("ARMING", "~"),
        Some(PackState::Armed) if console.armed() => ("ARMED", "*"),
        Some(PackState::Armed) => ("ARMED (pack)", "*"),
        Some(PackState::Idle) => ("DISARMED", "-"),
    }
}

fn status_line<'a>(console: &'a Console, theme: &Theme) -> Line<'a> {
    let arm = &console.profile.arms[console.selected];
    let state = &console.arms[console.selected];
    let (mm, degrees) = STEPS[console.step];
    let (pack, symbol) = pack_state(console);
    let pack_style = match pack {
        "ARMED" => theme.good().add_modifier(Modifier::BOLD),
        "DISARMED" => theme.title(),
        _ => theme.fault(),
    };
    let frame = if console.frame == JogFrame::Robot { "robot frame" } else { "tool frame" };
    let line = Line::from(vec![
        Span::styled(format!("[{symbol} {pack}]"), pack_style),
        Span::raw(" "),
        Span::styled(format!("{} arm", arm.name), Style::new().fg(theme.arm(console.selected)).bold()),
        Span::raw(format!(" ({}) | {} | {frame} | step {mm} mm {degrees} deg", arm.tool.name(), state.mode.name())),
    ]);
    let line = match &console.banner {
        Some(banner) => {
            let mut spans = vec![Span::styled(format!("[{banner}] "), theme.warn())];
            spans.extend(line.spans);
            Line::from(spans)
        }
        None => line,
    };
    match &console.sequence {
        Some(run) => {
            let mut line = line;
            line.push_span(Span::raw(" | sequence "));
            line.push_span(Span::styled(run.state.name(), theme.title()));
            line
        }
        None => line,
    }
}

/// The bottom line, wrapped to the screen's width (at most `MESSAGE_ROWS`
/// rows): a question waiting for its second press, else the latest answer
/// while fresh, else why nothing moves, else the latest answer with its age.
fn message_lines(console: &Console, keymap: &Keymap, theme: &Theme, width: usize) -> Vec<Line<'static>> {
    let help = keymap.keys_for(Action::Help).first().map(|k| format!("  [{k}: help]")).unwrap_or_default();
    // In a replay the stop key pauses it: nothing is sent.
    let what = if console.replay.is_some() { "pause" } else { "STOP" };
    let stop = keymap.keys_for(Action::Stop).first().map(|k| format!("[{k}: {what}] ")).unwrap_or_default();
    // A replay sends nothing: what would stop the robot does not apply.
    let blocked = if console.banner.is_some() { None } else { console.blocked() };
    let (text, style) = match (&console.confirm, console.last_word(), blocked) {
        (Some(c), _, _) => {
            let left = (c.until - console.now).max(0.0);
            let key = console.key(c.action);
            // The key first: a long consequence must not push it off the screen.
            (format!("CONFIRM: press {key} again ({left:.0} s) to {}; any other key cancels", c.what), theme.warn())
        }
        (None, Some((t, m)), _) if console.now - t < FRESH => (m.to_string(), message_style(m, theme)),
        (None, _, Some(reason)) => (reason, theme.warn()),
        (None, Some((t, m)), None) => (format!("{m} ({:.0} s ago)", console.now - t), theme.dim()),
        (None, None, None) => ("ready".to_string(), theme.dim()),
    };
    let mut rows: Vec<String> =
        textwrap::wrap(&format!("{stop}{text}"), wrapping(width)).into_iter().map(|c| c.into_owned()).collect();
    // Where help is, if it fits on the last row: never a row of its own.
    if let Some(last) = rows.last_mut()
        && last.chars().count() + help.chars().count() <= width
    {
        last.push_str(&help);
    }
    if rows.len() > MESSAGE_ROWS {
        rows.truncate(MESSAGE_ROWS);
        let more = format!(" ~ {}: all", console.key(Action::Messages));
        let last = rows.last_mut().map(std::mem::take).unwrap_or_default();
        let keep = width.saturating_sub(more.chars().count());
        *rows.last_mut().expect("three rows") = format!("{}{more}", truncate_plain(&last, keep));
    }
    rows.into_iter()
        .enumerate()
        .map(|(i, row)| {
            // The stop key stands out at the start of the first row.
            match row.strip_prefix(stop.as_str()).filter(|_| i == 0 && !stop.is_empty()) {
                Some(rest) => Line::from(vec![
                    Span::styled(stop.trim_end().to_string(), theme.title()),
                    Span::raw(" "),
                    Span::styled(rest.to_string(), style),
                ]),
                None => Line::styled(row, style),
            }
        })
        .collect()
}

/// Below the smallest size: what is wrong, what still works, and the latest word.
fn too_small(frame: &mut Frame, area: Rect, console: &Console, keymap: &Keymap, theme: &Theme) {
    let first = |a: Action| keymap.keys_for(a).first().map_or("unbound".to_string(), |k| k.to_string());
    let mut lines = vec![
        Line::styled(
            format!(
                "terminal too small: {}x{}; make it at least {}x{}. Until then only stop ({}) and quit ({}) work.",
                area.width,
                area.height,
                MIN_SIZE.0,
                MIN_SIZE.1,
                first(Action::Stop),
                first(Action::Quit)
            ),
            theme.warn(),
        ),
        Line::raw(format!(
            "state: {}{}",
            pack_state(console).0,
            console.sequence.as_ref().map_or(String::new(), |r| format!(", sequence {}", r.state.name()))
        )),
    ];
    if let Some((_, m)) = console.last_word() {
        lines.push(Line::styled(m.to_string(), message_style(m, theme)));
    }
    frame.render_widget(Paragraph::new(lines).wrap(Wrap { trim: true }), area);
}

/// The message log, full screen: every message whole, newest last, scrolled.
fn log_screen(frame: &mut Frame, area: Rect, console: &Console, keymap: &Keymap, theme: &Theme) {
    let first = |a: Action| keymap.keys_for(a).first().map_or("unbound".to_string(), |k| k.to_string());
    let title = if console.replay.is_some() {
        // There the arrows seek: the newest messages at the replay's time.
        format!(" all messages up to here ({}): {} closes ", console.log.len(), first(Action::Messages))
    } else {
        format!(
            " all messages ({}): {}/{} scroll a line, {}/{} ten; {} closes ",
            console.log.len(),
            first(Action::JogYPlus),
            first(Action::JogYMinus),
            first(Action::JogZPlus),
            first(Action::JogZMinus),
            first(Action::Messages)
        )
    };
    let block = block(title, false, theme);
    let inner = block.inner(area);
    let width = usize::from(inner.width).max(12);
    // Each message wrapped under its time; the newest `offset` lines scrolled off.
    let mut lines: Vec<Line> = console.log.iter().flat_map(|(t, m)| logged(*t, m, width, theme)).collect();
    let offset = console.log_view.unwrap_or(0);
    let rows = usize::from(inner.height);
    let end = lines.len().saturating_sub(offset).max(rows.min(lines.len()));
    let start = end.saturating_sub(rows);
    let shown: Vec<Line> = lines.drain(start..end).collect();
    frame.render_widget(Clear, area);
    frame.render_widget(Paragraph::new(shown).block(block), area);
}

fn message_style(message: &str, theme: &Theme) -> Style {
    if message.starts_with("STOP") || message.contains("fault") || message.contains("lost") {
        theme.fault()
    } else if message.contains("refused") || message.starts_with("cannot") {
        theme.warn()
    } else {
        Style::new()
    }
}

fn axis_text(axis: Vec3) -> String {
    format!("({:6.3} {:6.3} {:6.3})", axis.x, axis.y, axis.z)
}

fn tip_panel(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    let i = console.selected;
    let arm = &console.profile.arms[i];
    let state = &console.arms[i];
    let target = state.target;
    let mut lines = vec![Line::styled("          x mm      y mm      z mm    tool axis", theme.dim())];
    let row = |label: &str, p: Vec3, axis: Vec3| {
        Line::raw(format!("{label:<8}{:9.2} {:9.2} {:9.2}  {}", p.x, p.y, p.z, axis_text(axis)))
    };
    lines.push(row("target", target.position, target.axis()));
    match state.measured {
        Some((shape, fit)) => {
            let pose = tool_pose(arm, &shape);
            let measured = pose.translation.vector;
            let axis = pose.rotation * Vec3::z();
            lines.push(row("measured", measured, axis));
            let mm = (measured - target.position).norm();
            let angle = match state.mode {
                Mode::Pose => deg((target.rotation.inverse() * pose.rotation).angle()),
                _ => deg(crate::math::angle_between(&axis, &target.axis())),
            };
            let style = if mm > 1.0 || fit > 0.5 { theme.warn() } else { Style::new() };
            lines.push(Line::styled(format!("error   {mm:8.3} mm {angle:7.3} deg   cables fit to {fit:.3} mm"), style));
        }
        None => lines.push(Line::styled("measured  (no telemetry yet)", theme.dim())),
    }
    match console.solve.filter(|s| s.arm == i) {
        Some(s) => {
            let word = if s.reached {
                "reached"
            } else if s.partial {
                "SHORT"
            } else {
                "REFUSED"
            };
            let style = if s.reached { Style::new() } else { theme.warn() };
            lines.push(Line::styled(
                format!(
                    "IK      {word} {:.1e} mm {:.4} deg, {} it, {} us",
                    s.position_error,
                    deg(s.rotation_error),
                    s.iterations,
                    s.elapsed.as_micros()
                ),
                style,
            ));
        }
        None => lines.push(Line::styled("IK      (no jog yet)", theme.dim())),
    }
    lines.push(Line::styled("section   theta   of its limit         phi", theme.dim()));
    for (s, name) in SECTION_NAMES.iter().enumerate() {
        let theta = state.shape.theta(s);
        let limit = arm.sections[s].theta_max;
        let used = theta / limit;
        let style = theme.usage(used);
        lines.push(Line::from(vec![
            Span::raw(format!("{name:<8}{:6.1} deg ", deg(theta))),
            Span::styled(format!("{} {:3.0}%", gauge(used, 10), 100.0 * used), style),
            // Shown within (-180, 180]; a straight section has no bending plane.
            Span::raw(if deg(theta) < 0.05 {
                "        -".to_string()
            } else {
                format!("  {:7.1} deg", -(180.0 - deg(state.phi[s]).rem_euclid(360.0)).rem_euclid(360.0) + 180.0)
            }),
        ]));
    }
    let width = usize::from(area.width.saturating_sub(if boxed { 2 } else { 0 }));
    lines.extend(tools_lines(console, theme, width));
    lines.push(limit_line(console, theme, width));
    let title = folded_title(console, &format!("{} tip ({})", arm.name, arm.tool.name()), boxed);
    frame.render_widget(Paragraph::new(lines).block(block(title, boxed, theme)), area);
}

/// The selected tip's speed, the spindle and the gripper as the pack measures
/// them: one line where it fits, else as many as it takes, none cut.
fn tools_lines(console: &Console, theme: &Theme, width: usize) -> Vec<Line<'static>> {
    let speed = console.arms[console.selected].tip_speed.mm_s().map_or("-".to_string(), |v| format!("{v:.1}"));
    let mut items = vec![Span::raw(format!("tip {speed} mm/s"))];
    if let Some(spindle) = spindle_state(console) {
        let style = match spindle {
            SpindleState::On(..) => theme.good().add_modifier(Modifier::BOLD),
            SpindleState::SpinningDown(_) | SpindleState::Unknown => theme.warn(),
            SpindleState::Off => Style::new(),
        };
        items.push(Span::styled(spindle.text(), style));
    }
    if let Some((state, ma)) = gripper_state(console) {
        let (text, style) = match state {
            GripperState::Unknown => (format!("gripper {}", state.name()), theme.warn()),
            GripperState::Gripping => (format!("gripper {} {ma} mA", state.name()), theme.title()),
            _ => (format!("gripper {} {ma} mA", state.name()), Style::new()),
        };
        items.push(Span::styled(text, style));
    }
    let mut lines: Vec<Line<'static>> = Vec::new();
    let mut line = vec![Span::raw("tools   ")];
    let mut used = 8;
    for item in items {
        let len = item.content.chars().count();
        if line.len() > 1 && used + 2 + len > width {
            lines.push(Line::from(std::mem::replace(&mut line, vec![Span::raw("        ")])));
            used = 8;
        } else if line.len() > 1 {
            line.push(Span::raw("  "));
            used += 2;
        }
        used += len;
        line.push(item);
    }
    lines.push(Line::from(line));
    lines
}

fn spindle_state(console: &Console) -> Option<SpindleState> {
    let commanded = if console.spindle_on && console.blocked().is_none() { console.spindle_rpm } else { 0.0 };
    crate::console::tools::spindle_state(&console.profile, commanded, console.pack.as_ref().map(|t| t.spindle_rpm))
}

fn gripper_state(console: &Console) -> Option<(GripperState, i16)> {
    let report = console.profile.gripper.as_ref().and_then(|g| {
        let index = usize::from(g.motor).checked_sub(1)?;
        console.pack.as_ref().and_then(|t| t.motors.get(index))
    });
    crate::console::tools::gripper_state(&console.profile, console.gripper_closed, report)
}

/// The quantity closest to its limit, within `width` columns.
fn limit_line(console: &Console, theme: &Theme, width: usize) -> Line<'static> {
    let readings = watch::readings(&watch::Inputs::of(console));
    let Some(r) = watch::closest(&readings).filter(|r| r.used >= 0.005) else {
        return Line::styled("limit   nothing used of any limit (0%)", theme.dim());
    };
    let name = |id: u8| motor_label(&console.profile, id);
    let (symbol, style) = level_mark(r.level, theme);
    let full = format!("limit {symbol} {}", watch::describe(r, &console.profile, name, true));
    let text = if full.chars().count() <= width {
        full
    } else {
        format!("limit {symbol} {}", watch::describe(r, &console.profile, name, false))
    };
    Line::styled(text, style)
}

/// The symbol that tells a level without colour, and its style.
fn level_mark(level: Level, theme: &Theme) -> (&'static str, Style) {
    match level {
        Level::Normal => (" ", Style::new()),
        Level::Warning => ("!", theme.warn()),
        Level::Fault => ("X", theme.fault()),
    }
}

/// `[#####.....]`: a fraction of a limit, clamped to the bar.
fn gauge(fraction: f64, width: usize) -> String {
    let filled = ((fraction.clamp(0.0, 1.0) * width as f64).round() as usize).min(width);
    format!("[{}{}]", "#".repeat(filled), ".".repeat(width - filled))
}

/// The robot's extent, mm: the reach of the longest arm beyond its base.
fn reach(profile: &Profile) -> (f64, f64) {
    let length = |a: &crate::profile::Arm| {
        a.sections.iter().map(|s| s.length).sum::<f64>() + a.t_tip_tool.translation.vector.norm()
    };
    let reach = profile.arms.iter().map(length).fold(0.0, f64::max);
    let offset = profile.arms.iter().map(|a| a.t_robot_base.translation.vector.amax()).fold(0.0, f64::max);
    (reach, offset)
}

/// The backbone, disk centre by disk centre, then the tool point.
fn backbone(arm: &crate::profile::Arm, shape: &ArmShape) -> Vec<Point> {
    let mut points: Vec<Point> = vec![Point::from(arm.t_robot_base.translation.vector)];
    points.extend(disks(arm, shape).iter().map(|d| d.centre()));
    points.push(Point::from(tool_pose(arm, shape).translation.vector));
    points
}

/// Two projections of both arms: the side (x across, z up) and the top (x
/// across, y up). Lines are the commanded shapes, dots the measured ones, `+` the
/// selected arm's target.
fn arm_views(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    // On a small terminal the tip panel above already says what comes next.
    let title = " arms: side x-z | top x-y ";
    let outer = block(title, boxed, theme);
    let inner = outer.inner(area);
    frame.render_widget(outer, area);
    if inner.width < 8 || inner.height < 3 {
        return;
    }
    let [side, top] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(inner);
    let (reach, offset) = reach(&console.profile);
    // A continuum arm bends sideways to well under its length.
    let half = offset + 0.75 * reach;
    let shapes: Vec<(Vec<Point>, Option<Vec<Point>>)> = console
        .profile
        .arms
        .iter()
        .zip(&console.arms)
        .map(|(arm, s)| (backbone(arm, &s.shape), s.measured.map(|(m, _)| backbone(arm, &m))))
        .collect();
    let target = console.arms[console.selected].target.position;
    let views: [(Rect, Projection, [f64; 2], &str); 2] =
        [(side, |p| (p.x, p.z), [-0.05 * reach, 1.05 * reach], "z"), (top, |p| (p.x, p.y), [-half, half], "y")];
    for (rect, project, vertical, name) in views {
        // Square dots: a braille dot is half a cell wide and a quarter cell high,
        // and a cell is about twice as high as wide.
        let (x_bounds, y_bounds) = fit_bounds([-half, half], vertical, rect);
        let canvas = Canvas::default().marker(Marker::Braille).x_bounds(x_bounds).y_bounds(y_bounds).paint(|ctx| {
            for (i, (commanded, measured)) in shapes.iter().enumerate() {
                let color = theme.arm(i);
                for pair in commanded.windows(2) {
                    let (x1, y1) = project(&pair[0]);
                    let (x2, y2) = project(&pair[1]);
                    ctx.draw(&Segment { x1, y1, x2, y2, color });
                }
                if let Some(measured) = measured {
                    let coords: Vec<(f64, f64)> = measured.iter().map(project).collect();
                    let dots = if theme.color { Color::White } else { Color::Reset };
                    ctx.draw(&Points { coords: &coords, color: dots });
                }
            }
            ctx.layer();
            let (x, y) = project(&Point::from(target));
            ctx.print(x, y, Span::styled("+", theme.title()));
            ctx.print(x_bounds[0], y_bounds[1], Span::styled(format!("{name}^ x>"), theme.dim()));
        });
        frame.render_widget(canvas, rect);
    }
}

/// A view's plane: the robot-frame point to (across, up).
type Projection = fn(&Point) -> (f64, f64);

/// Widen one pair of bounds so that a dot covers as many mm across as up.
fn fit_bounds(x: [f64; 2], y: [f64; 2], rect: Rect) -> ([f64; 2], [f64; 2]) {
    let dots_x = f64::from(rect.width.max(1)) * 2.0;
    let dots_y = f64::from(rect.height.max(1)) * 4.0;
    let scale = ((x[1] - x[0]) / dots_x).max((y[1] - y[0]) / dots_y);
    let widen = |b: [f64; 2], dots: f64| {
        let middle = 0.5 * (b[0] + b[1]);
        [middle - 0.5 * scale * dots, middle + 0.5 * scale * dots]
    };
    (widen(x, dots_x), widen(y, dots_y))
}

fn cable_table(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    let header = Row::new(["cable", "motor", "cmd mm", "meas mm", "change", "of travel"]).style(theme.dim());
    let mut rows = Vec::new();
    for (i, arm) in console.profile.arms.iter().enumerate() {
        let Some(motors) = arm_motors(&console.profile, arm) else { continue };
        let commanded = console.commanded_lengths(i);
        let measured = console.measured_lengths(i);
        let straight = crate::cables::straight_lengths(arm);
        for c in 0..arm.cables.len() {
            let m = motors[c];
            let change = commanded.map_or(0.0, |l| l[c] - straight[c]);
            let limit = if change < 0.0 { -m.travel[0] } else { m.travel[1] };
            let used = change.abs() / limit;
            let style = theme.usage(used);
            let name = cable_name(arm, c);
            let number = |l: Option<crate::cables::CableLengths>| l.map_or("-".to_string(), |l| format!("{:.2}", l[c]));
            rows.push(Row::new(vec![
                Cell::from(name).style(Style::new().fg(theme.arm(i))),
                Cell::from(m.id.to_string()),
                Cell::from(number(commanded)),
                Cell::from(number(measured)),
                Cell::from(format!("{change:+.2}")),
                Cell::from(format!("{} {:3.0}%", gauge(used, 8), 100.0 * used)).style(style),
            ]));
        }
    }
    let title = folded_title(console, "cables: commanded and measured", boxed);
    let table = Table::new(rows, columns(&[14, 5, 8, 8, 7, 15])).header(header);
    frame.render_widget(table.block(block(title, boxed, theme)), area);
}

/// Fixed column widths, the last one taking what is left.
fn columns(widths: &[u16]) -> Vec<Constraint> {
    let last = widths.len().saturating_sub(1);
    widths
        .iter()
        .enumerate()
        .map(|(i, &w)| if i == last { Constraint::Min(w) } else { Constraint::Length(w) })
        .collect()
}

/// A cable by arm, section and number within its section: "left tip 2".
fn cable_name(arm: &crate::profile::Arm, c: usize) -> String {
    format!("{} {} {}", arm.name, SECTION_NAMES[arm.cables[c].section], c % CABLES_PER_SECTION + 1)
}

/// What each motor drives, by id.
pub fn motor_label(profile: &Profile, id: u8) -> String {
    for arm in &profile.arms {
        if let Some(c) = arm.cables.iter().position(|c| c.motor == id) {
            return cable_name(arm, c);
        }
    }
    if profile.gripper.as_ref().is_some_and(|g| g.motor == id) {
        return "gripper".into();
    }
    if profile.spindle.as_ref().is_some_and(|s| s.motor == id) {
        return "spindle".into();
    }
    "(unused)".into()
}

/// Error bits by their short names, `-` for none.
pub fn error_names(bits: u16) -> String {
    let names = [
        (errors::FOLLOWING, "FOLLOW"),
        (errors::OVER_CURRENT, "CURRENT"),
        (errors::OVER_TEMPERATURE, "TEMP"),
        (errors::ENCODER, "ENCODER"),
        (errors::TRAVEL_LIMIT, "TRAVEL"),
        (errors::WATCHDOG, "WATCHDOG"),
        (errors::SETPOINT_OUT_OF_RANGE, "RANGE"),
        (errors::SUPPLY, "SUPPLY"),
        (errors::BUS, "BUS"),
    ];
    let set: Vec<&str> = names.iter().filter(|(bit, _)| bits & bit != 0).map(|(_, n)| *n).collect();
    if set.is_empty() { "-".into() } else { set.join(" ") }
}

fn motor_state(state: MotorState) -> &'static str {
    match state {
        MotorState::Disabled => "off",
        MotorState::Ready => "ready",
        MotorState::Enabled => "on",
        MotorState::QuickStop => "QSTOP",
        MotorState::Fault => "FAULT",
    }
}

fn motor_table(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    let header =
        Row::new([" ", "id", "drives", "cmd", "meas", "error", "mA", "degC", "state", "errors"]).style(theme.dim());
    let readings = watch::readings(&watch::Inputs::of(console));
    let mut rows = Vec::new();
    for (m, &commanded) in console.commanded.iter().enumerate() {
        let id = (m + 1) as u8;
        let report: Option<&MotorReport> = console.pack.as_ref().map(|t| &t.motors[m]);
        let level = watch::motor_level(&readings, id, report);
        let (symbol, style) = level_mark(level, theme);
        // The quantity in warning or fault carries the symbol too, so that the
        // row says which it is without colour.
        let marked = |text: String, quantity: Quantity| {
            let level = watch::level_of(&readings, id, quantity).unwrap_or(Level::Normal);
            let (symbol, style) = level_mark(level, theme);
            if level == Level::Normal { Cell::from(text) } else { Cell::from(format!("{text}{symbol}")).style(style) }
        };
        let mut cells = vec![
            Cell::from(symbol),
            Cell::from(id.to_string()),
            Cell::from(motor_label(&console.profile, id)),
            marked(commanded.to_string(), Quantity::Travel),
        ];
        match report {
            Some(r) => cells.extend([
                Cell::from(r.position.to_string()),
                marked((i64::from(commanded) - i64::from(r.position)).to_string(), Quantity::Following),
                marked(r.current_ma.to_string(), Quantity::Current),
                marked(format!("{:.1}", f64::from(r.temperature_decidegrees) / 10.0), Quantity::Temperature),
                Cell::from(motor_state(r.state)),
                Cell::from(error_names(r.errors)),
            ]),
            None => cells.extend((0..6).map(|_| Cell::from("-"))),
        }
        let row = Row::new(cells);
        // Always in sight: a motor in warning or fault, and the gripper's.
        let keep = level != Level::Normal || console.profile.gripper.as_ref().is_some_and(|g| g.motor == id);
        rows.push((keep, if level == Level::Normal { row } else { row.style(style) }));
    }
    if let Some(spindle) = &console.profile.spindle {
        let commanded = if console.spindle_on && console.blocked().is_none() { console.spindle_rpm } else { 0.0 };
        let measured = console.pack.as_ref().map_or("-".to_string(), |t| format!("{} rpm", t.spindle_rpm));
        rows.push((
            true,
            Row::new(vec![
                Cell::from(" "),
                Cell::from(spindle.motor.to_string()),
                Cell::from("spindle"),
                Cell::from(format!("{commanded:.0} rpm")),
                Cell::from(measured),
            ]),
        ));
    }
    // Too many rows for the panel: the normal cable motors give way (in id
    // order, the last first), and a line says how many are not shown.
    let room = usize::from(area.height.saturating_sub(if boxed { 3 } else { 2 }));
    let mut hidden = 0;
    if rows.len() > room {
        let mut drop = rows.len() - room + 1;
        for i in (0..rows.len()).rev() {
            if drop > 0 && !rows[i].0 {
                rows.remove(i);
                drop -= 1;
                hidden += 1;
            }
        }
    }
    let rows: Vec<Row> = rows.into_iter().map(|(_, row)| row).collect();
    let title = folded_title(console, "motors (counts)", boxed);
    let block = block(title, boxed, theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let [table_area, note] =
        Layout::vertical([Constraint::Min(0), Constraint::Length(u16::from(hidden > 0))]).areas(inner);
    let table = Table::new(rows, columns(&[1, 2, 14, 9, 9, 7, 6, 6, 5, 6])).header(header);
    frame.render_widget(table, table_area);
    if hidden > 0 {
        let text = format!("  {hidden} normal cable motors not shown here; a bigger terminal shows every one");
        frame.render_widget(Paragraph::new(text).style(theme.dim()), note);
    }
}

fn link_panel(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    let link = &console.link;
    let stats = &link.stats;
    let ms = |s: Option<f64>| s.map_or("-".to_string(), |s| format!("{:.2} ms", s * 1e3));
    let state = if console.link_lost {
        Span::styled("LOST: no telemetry; the pack's watchdog stops it", theme.fault())
    } else if console.pack.is_some() {
        Span::styled("ok", theme.good())
    } else {
        Span::styled("waiting for the pack", theme.warn())
    };
    let errors = stats.error_total();
    let detail: Vec<String> = stats.errors.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let error_style = if errors > 0 { theme.warn() } else { Style::new() };
    let last = link.since_last.map_or("never".to_string(), |d| format!("{:.0} ms ago", d.as_secs_f64() * 1e3));
    let commanded = if console.gripper_closed { "closed" } else { "open" };
    let gripper = match gripper_state(console) {
        None => "none in this profile".to_string(),
        Some((GripperState::Unknown, _)) => format!("unknown: no telemetry (set {commanded})"),
        Some((state, ma)) => format!("{} {ma} mA (set {commanded})", state.name()),
    };
    let lines = vec![
        Line::raw(format!("address  {}", link.address)),
        Line::from(vec![Span::raw("link     "), state]),
        auth_line(link, theme),
        Line::raw(format!("round    {} (mean {})", ms(stats.round_trip), ms(stats.round_trip_mean))),
        Line::raw(format!("frames   sent {} received {}", stats.sent, stats.received)),
        Line::raw(format!(
            "loss     {:.2}% ({} lost, {} stale, {} sessions)",
            100.0 * stats.loss(),
            stats.lost,
            stats.stale,
            stats.sessions
        )),
        Line::styled(format!("errors   {errors} {}", detail.join(" ")), error_style),
        Line::raw(format!("last     {last}")),
        Line::raw(format!("state    {}", console.arming_line())),
        Line::raw(format!("gripper  {gripper}")),
        match &console.recording {
            None => Line::styled("record   off", theme.dim()),
            Some(r) => match &r.failed {
                Some(why) => Line::styled(format!("record   STOPPED: {why}"), theme.fault()),
                None if r.dropped > 0 => {
                    Line::styled(format!("record   {} DROPPED (disk too slow?) {}", r.dropped, r.path), theme.warn())
                }
                None => Line::raw(format!("record   {}", r.path)),
            },
        },
        view_line(console, theme),
    ];
    let title = folded_title(console, "link", boxed);
    frame.render_widget(Paragraph::new(lines).block(block(title, boxed, theme)).wrap(Wrap { trim: false }), area);
}

/// The scene for Foxglove: recorded, served live (to how many viewers), and
/// whether samples were skipped because the viewer's thread fell behind.
fn view_line(console: &Console, theme: &Theme) -> Line<'static> {
    let Some(v) = &console.viewer else {
        return Line::styled("view     off", theme.dim());
    };
    let live = match &v.address {
        Some(a) => format!("live on {a}, {} viewer{}", v.viewers, if v.viewers == 1 { "" } else { "s" }),
        None => "recorded only (live: --foxglove)".to_string(),
    };
    if v.skipped > 0 {
        Line::styled(format!("view     {live}; {} samples SKIPPED (viewer thread behind)", v.skipped), theme.warn())
    } else {
        Line::raw(format!("view     {live}"))
    }
}

/// How the link is signed, and whether the pack's limits are this profile's.
fn auth_line(link: &super::state::LinkView, theme: &Theme) -> Line<'static> {
    let session = link.session.map_or("no session yet".to_string(), |s| format!("session {:04x}", s >> 48));
    if link.limits_differ {
        return Line::styled(
            "auth     PACK LIMITS DIFFER from this profile: arming refused; give both the same profile",
            theme.fault(),
        );
    }
    if link.unauthenticated {
        Line::styled(format!("auth     UNAUTHENTICATED (no --key), {session}"), theme.warn())
    } else {
        Line::raw(format!("auth     signed with --key, {session}"))
    }
}

fn log_panel(frame: &mut Frame, area: Rect, console: &Console, theme: &Theme, boxed: bool) {
    let block = block(format!(" messages ({}: all) ", console.key(Action::Messages)), boxed, theme);
    let inner = block.inner(area);
    let rows = usize::from(inner.height);
    // The newest messages, each whole (wrapped under its time), as many as fit.
    let mut lines: Vec<Line> = Vec::new();
    for (t, m) in console.log.iter().rev() {
        if lines.len() >= rows {
            break;
        }
        lines.splice(0..0, logged(*t, m, usize::from(inner.width).max(12), theme));
    }
    let skip = lines.len().saturating_sub(rows);
    frame.render_widget(Paragraph::new(lines.split_off(skip)).block(block), area);
}

fn help_overlay(frame: &mut Frame, area: Rect, keymap: &Keymap, console: &Console, theme: &Theme) {
    let entries: Vec<(String, &str)> = Action::ALL
        .iter()
        .map(|&a| {
            let keys: Vec<String> = keymap.keys_for(a).iter().map(|k| k.to_string()).collect();
            (if keys.is_empty() { "(unbound)".into() } else { keys.join(" ") }, a.help())
        })
        .collect();
    let log = console.log_path.as_deref().map_or("diagnostics: not written".into(), |p| format!("diagnostics: {p}"));
    let close = keymap.keys_for(Action::Help).first().map_or(String::new(), |k| format!(" ({k} closes)"));
    let title = format!(" keys: {}{close} ", keymap.name);
    help_box(frame, area, &entries, title, &log, theme);
}

/// Keys and what they do, in one or two columns, over the middle of the screen.
fn help_box(frame: &mut Frame, area: Rect, entries: &[(String, &str)], title: String, footer: &str, theme: &Theme) {
    // Full width on a small terminal, so that nothing behind shows at the edges.
    let width = area.width.min(100);
    // Between the status line and the bottom line, which stay in sight.
    let usable = usize::from(area.height.saturating_sub(4));
    let columns = if entries.len() <= usable { 1 } else { 2 };
    let per_column = entries.len().div_ceil(columns);
    let column_width = usize::from(width.saturating_sub(2)) / columns;
    let key_width = entries.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0).min(column_width / 3);
    let lines: Vec<Line> = (0..per_column)
        .map(|r| {
            let spans: Vec<Span> = (0..columns)
                .filter_map(|c| entries.get(c * per_column + r))
                .map(|(keys, help)| {
                    let text = format!("{keys:>key_width$}  {help}");
                    Span::raw(format!("{:<column_width$}", truncate(&text, column_width.saturating_sub(1))))
                })
                .collect();
            Line::from(spans)
        })
        .collect();
    let footer = Line::styled(format!(" {} ", truncate(footer, usize::from(width.saturating_sub(4)))), theme.dim());
    let height = (lines.len() as u16 + 2).min(area.height.saturating_sub(2));
    let y = area.y + 1 + (area.height.saturating_sub(2) - height) / 2;
    let rect = Rect { x: area.x + (area.width - width) / 2, y, width, height };
    frame.render_widget(Clear, rect);
    frame.render_widget(Paragraph::new(lines).block(block(title, true, theme).title_bottom(footer)), rect);
}

/// One message of the log, whole: wrapped under its time.
fn logged(t: f64, message: &str, width: usize, theme: &Theme) -> Vec<Line<'static>> {
    let style = message_style(message, theme);
    let options = wrapping(width).subsequent_indent("            ");
    textwrap::wrap(&format!("{t:8.1} s  {message}"), options)
        .into_iter()
        .map(|row| Line::styled(row.into_owned(), style))
        .collect()
}

/// Words wrapped at spaces only: "quick-stopped" and file paths stay whole
/// (a path longer than the line is broken, not cut).
fn wrapping(width: usize) -> textwrap::Options<'static> {
    textwrap::Options::new(width.max(1)).word_splitter(textwrap::WordSplitter::NoHyphenation)
}

/// The first `width` characters, whole.
fn truncate_plain(text: &str, width: usize) -> String {
    text.chars().take(width).collect()
}

fn truncate(text: &str, width: usize) -> String {
    if text.chars().count() <= width {
        text.to_string()
    } else {
        let mut cut: String = text.chars().take(width.saturating_sub(1)).collect();
        cut.push('~');
        cut
    }
}
