//! The report's figures, as SVG files (`tendon report FILE --plot DIR`): per
//! stage of each run the planned against the measured tip path from above and
//! from the side (the seed's Fig. 16b), the tip error over each run, the
//! following error per motor, and the link. Each reads in black and white:
//! lines differ by dash and marker, and the one colour scale (the error along
//! the measured path) is viridis, whose luminance rises monotonically.

use super::Report;
use super::series::{LinkSample, Sample, Series, StageSeries};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A figure written.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Figure {
    pub file: String,
    pub what: String,
}

/// A figure the recording could not give, and why.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NotDrawn {
    pub what: String,
    pub why: String,
}

#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct Figures {
    pub written: Vec<Figure>,
    pub not_drawn: Vec<NotDrawn>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    #[error("cannot create the figure directory {path}: {reason}; give --plot a directory you may write to")]
    CreateDir { path: String, reason: String },
    #[error("cannot write figure {path}: {reason}; check that the directory is writable, or give --plot another")]
    Write { path: String, reason: String },
    #[error("cannot draw figure {path}: {reason}")]
    Draw { path: String, reason: String },
}

/// Fonts by family name only: the SVG viewer picks the face (no font files here).
const FONT: &str = "sans-serif";
/// The path figure: two views side by side, then the colour scale.
pub const PATH_SIZE: (u32, u32) = (1300, 640);
const VIEW_WIDTH: u32 = 560;
const MARGIN: u32 = 12;
const X_LABELS: u32 = 45;
const Y_LABELS: u32 = 70;
/// Levels the error colour is drawn in along the measured path.
const LEVELS: usize = 32;

/// Viridis (matplotlib's default), eight stops evenly spaced, interpolated:
/// its luminance rises from end to end, so it reads printed in grey.
const VIRIDIS: [(f64, f64, f64); 8] = [
    (68.0, 1.0, 84.0),
    (70.0, 50.0, 127.0),
    (54.0, 92.0, 141.0),
    (39.0, 127.0, 143.0),
    (31.0, 162.0, 136.0),
    (74.0, 194.0, 110.0),
    (160.0, 219.0, 57.0),
    (254.0, 232.0, 37.0),
];

/// The colour of `v` in [0, 1] (clamped).
pub fn viridis(v: f64) -> RGBColor {
    let x = v.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A scale's top: `max` rounded up to 1, 2 or 5 times a power of ten.
fn nice_ceiling(max: f64) -> f64 {
    if max.is_nan() || max <= 0.0 || max.is_infinite() {
        return 1.0;
    }
    let p = 10f64.powf(max.log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * p).find(|v| *v >= max * (1.0 - 1e-12)).unwrap_or(10.0 * p)
}

/// Ranges around `a` and `b` spans with equal scales on a plot `px` pixels
/// wide and high: the span that needs fewer pixels per mm grows about its centre.
pub fn equal_ranges(a: (f64, f64), b: (f64, f64), px: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let pad = |(lo, hi): (f64, f64)| {
        let p = ((hi - lo) * 0.05).max(1.0);
        (lo - p, hi + p)
    };
    let (a, b) = (pad(a), pad(b));
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let mm_per_px = ((a.1 - a.0) / w).max((b.1 - b.0) / h);
    let around = |(lo, hi): (f64, f64), pixels: f64| {
        let (c, half) = ((lo + hi) / 2.0, mm_per_px * pixels / 2.0);
        (c - half, c + half)
    };
    (around(a, w), around(b, h))
}

fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |s, v| Some(s.map_or((v, v), |(lo, hi): (f64, f64)| (lo.min(v), hi.max(v)))))
}

/// Write every figure the report and its series allow into `dir` (created if
/// missing); say which could not be drawn and why.
pub fn write_figures(report: &Report, series: &Series, dir: &Path) -> Result<Figures, PlotError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| PlotError::CreateDir { path: dir.display().to_string(), reason: e.to_string() })?;
    let mut figures = Figures::default();
    let mut write = |name: String, what: String, draw: &dyn Fn(&Area) -> Result<(), String>, size: (u32, u32)| {
        let path = dir.join(&name);
        let svg = render(size, draw).map_err(|reason| PlotError::Draw { path: path.display().to_string(), reason })?;
        std::fs::write(&path, svg)
            .map_err(|e| PlotError::Write { path: path.display().to_string(), reason: e.to_string() })?;
        figures.written.push(Figure { file: shown(&path), what });
        Ok::<(), PlotError>(())
    };
    let mut not_drawn = Vec::new();
    if report.runs.is_empty() {
        not_drawn.push(NotDrawn {
            what: "planned against measured tip path, tip error over time".into(),
            why: "the recording holds no run of a sequence".into(),
        });
    }
    for (run, stages) in report.runs.iter().zip(&series.runs) {
        if stages.iter().all(|s| s.measured.is_empty()) {
            not_drawn.push(NotDrawn {
                what: format!("run {}: tip path and error", run.run),
                why: "it reached no stage with the arm measured".into(),
            });
            continue;
        }
        for (stage, path) in run.stages.iter().zip(stages) {
            let title = format!(
                "run {} of {}, stage {} {}: planned against measured tip",
                run.run, run.sequence, stage.stage, stage.name
            );
            write(
                format!("run{}-stage{:02}-path.svg", run.run, stage.stage),
                format!(
                    "run {} stage {} ({}): planned against measured tip path, top and side views",
                    run.run, stage.stage, stage.name
                ),
                &|area| draw_path(area, &title, path),
                PATH_SIZE,
            )?;
        }
        let title = format!("run {} of {}: tip error (measured - planned) over time", run.run, run.sequence);
        let marks: Vec<(usize, &str, &[Sample])> =
            run.stages.iter().zip(stages).map(|(s, p)| (s.stage, s.name.as_str(), &p.measured[..])).collect();
        write(
            format!("run{}-tip-error.svg", run.run),
            format!("run {}: tip error over time, stages marked", run.run),
            &|area| draw_tip_error(area, &title, &marks),
            (1200, 520),
        )?;
    }
    if series.following.bins.iter().any(|b| b.iter().any(Option::is_some)) {
        write(
            "following-error.svg".into(),
            "following error per motor over time, while armed".into(),
            &|area| draw_following(area, series),
            (1400, 1150),
        )?;
    } else {
        not_drawn.push(NotDrawn {
            what: "following error per motor".into(),
            why: "the pack never reported itself armed in the recording".into(),
        });
    }
    if series.link.iter().any(|l| l.event == "stats") {
        write(
            "link.svg".into(),
            "link round trip and loss over time".into(),
            &|area| draw_link(area, &series.link),
            (1200, 720),
        )?;
    } else {
        not_drawn.push(NotDrawn {
            what: "link round trip and loss".into(),
            why: "the recording holds no link statistics".into(),
        });
    }
    figures.not_drawn = not_drawn;
    Ok(figures)
}

fn shown(path: &Path) -> String {
    PathBuf::from(path).display().to_string()
}

/// Draw into a new SVG document of `size` pixels.
fn render(size: (u32, u32), draw: &dyn Fn(&Area) -> Result<(), String>) -> Result<String, String> {
    let mut svg = String::new();
    {
        let area = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        area.fill(&WHITE).map_err(|e| e.to_string())?;
        draw(&area)?;
        area.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A legend entry's line, solid.
fn solid(x: i32, y: i32, style: ShapeStyle) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(x, y), (x + 24, y)], style)
}

/// A legend entry's line, in dashes.
fn dashed(x: i32, y: i32, style: ShapeStyle) -> DashedPathElement<std::array::IntoIter<(i32, i32), 2>, i32> {
    DashedPathElement::new([(x, y), (x + 24, y)], 6, 3, style)
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart on `area` over `x` by `y`, with room for tick labels.
fn chart<'a, 'b>(area: &'a Area<'b>, x: (f64, f64), y: (f64, f64)) -> Result<Chart<'a, 'b>, String> {
    ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(e2s)
}

/// Axes with ticks, a faint grid and the axes' names.
fn axes(chart: &mut Chart, x: &str, y: &str) -> Result<(), String> {
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .bold_line_style(BLACK.mix(0.12))
        .x_desc(x)
        .y_desc(y)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e2s)
}

/// The legend, boxed, at `at`.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, at: SeriesLabelPosition) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(at)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e2s)
}

/// A legend entry for marks drawn apart (in dashes of `style`).
fn legend_entry(chart: &mut Chart, label: &str, style: ShapeStyle) -> Result<(), String> {
    chart
        .draw_series(std::iter::once(PathElement::new(Vec::<(f64, f64)>::new(), BLACK)))
        .map_err(e2s)?
        .label(label)
        .legend(move |(x, y)| dashed(x, y, style));
    Ok(())
}

/// Figure 1: the stage's planned (dashed) and measured (solid, coloured by
/// error, circles every 2 s) tip path from above (x-y) and the side (x-z), at
/// equal scales, and the error's colour scale.
fn draw_path(area: &Area, title: &str, path: &StageSeries) -> Result<(), String> {
    let area = area.titled(title, (FONT, 22)).map_err(e2s)?;
    let (top, rest) = area.split_horizontally(VIEW_WIDTH);
    let (side, scale) = rest.split_horizontally(VIEW_WIDTH);
    let top_error = path.measured.iter().map(|s| s.error_mm).fold(0.0, f64::max);
    let error_top = nice_ceiling(top_error);
    for (view, (j, name)) in [(&top, (1, "y")), (&side, (2, "z"))] {
        let points = path.planned.iter().copied().chain(path.measured.iter().map(|s| s.tip));
        let xs = span(points.clone().map(|p| p[0])).unwrap_or((0.0, 1.0));
        let ys = span(points.map(|p| p[j])).unwrap_or((0.0, 1.0));
        let view = view
            .titled(&format!("{} view (x-{name})", if j == 1 { "top" } else { "side" }), (FONT, 18))
            .map_err(e2s)?;
        let (w, h) = view.dim_in_pixel();
        let plot = (w.saturating_sub(2 * MARGIN + Y_LABELS), h.saturating_sub(2 * MARGIN + X_LABELS));
        let ((x0, x1), (y0, y1)) = equal_ranges(xs, ys, plot);
        let mut chart = chart(&view, (x0, x1), (y0, y1))?;
        axes(&mut chart, "x (mm)", &format!("{name} (mm)"))?;
        // The measured path in runs of one colour level, each joined to the next.
        let level = |e: f64| ((e / error_top * LEVELS as f64) as usize).min(LEVELS - 1);
        let mut from = 0;
        while from + 1 < path.measured.len() {
            let l = level(path.measured[from].error_mm);
            let mut to = from + 1;
            while to + 1 < path.measured.len() && level(path.measured[to].error_mm) == l {
                to += 1;
            }
            let colour = viridis((l as f64 + 0.5) / LEVELS as f64);
            let run = path.measured[from..=to].iter().map(|s| (s.tip[0], s.tip[j]));
            chart.draw_series(LineSeries::new(run, colour.stroke_width(3))).map_err(e2s)?;
            from = to;
        }
        // The plan over it: the dashes show where the two part.
        let planned = path.planned.iter().map(|p| (p[0], p[j]));
        chart
            .draw_series(DashedLineSeries::new(planned, 8, 5, BLACK.stroke_width(1)))
            .map_err(e2s)?
            .label("planned (dashed)")
            .legend(|(x, y)| dashed(x, y, BLACK.stroke_width(1)));
        // Circles every 2 s of the measured path: shape, not colour, says which it is.
        let mut next = f64::NEG_INFINITY;
        let marks: Vec<(f64, f64)> = path
            .measured
            .iter()
            .filter(|s| {
                let due = s.time_s >= next;
                if due {
                    next = s.time_s + 2.0;
                }
                due
            })
            .map(|s| (s.tip[0], s.tip[j]))
            .collect();
        chart
            .draw_series(marks.iter().map(|&p| Circle::new(p, 4, BLACK.stroke_width(1))))
            .map_err(e2s)?
            .label("measured (solid, coloured by error; o every 2 s)")
            .legend(|(x, y)| {
                EmptyElement::at((x, y))
                    + Rectangle::new([(0, -1), (24, 2)], viridis(0.5).filled())
                    + Circle::new((12, 0), 4, BLACK.stroke_width(1))
            });
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    draw_scale(&scale, error_top)
}

/// The colour scale of the error, 0 at the bottom.
fn draw_scale(area: &Area, top: f64) -> Result<(), String> {
    let area = area.titled("tip error", (FONT, 18)).map_err(e2s)?;
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN)
        .margin_right(90)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(0.0..1.0, 0.0..top)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .disable_y_mesh()
        .y_desc("|measured - planned| (mm)")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e2s)?;
    chart
        .draw_series((0..LEVELS).map(|l| {
            let (lo, hi) = (l as f64 / LEVELS as f64, (l + 1) as f64 / LEVELS as f64);
            Rectangle::new([(0.0, lo * top), (1.0, hi * top)], viridis((l as f64 + 0.5) / LEVELS as f64).filled())
        }))
        .map_err(e2s)?;
    Ok(())
}

/// Figure 2: the run's tip error over time, each stage's span shaded in turn
/// and named at its start.
fn draw_tip_error(area: &Area, title: &str, stages: &[(usize, &str, &[Sample])]) -> Result<(), String> {
    let samples = stages.iter().flat_map(|(_, _, s)| s.iter());
    let (t0, t1) = span(samples.clone().map(|s| s.time_s)).unwrap_or((0.0, 1.0));
    let top = nice_ceiling(samples.map(|s| s.error_mm).fold(0.0, f64::max) * 1.15);
    let area = area.titled(title, (FONT, 22)).map_err(e2s)?;
    let mut chart = chart(&area, (t0, t1.max(t0 + 1.0)), (0.0, top))?;
    axes(&mut chart, "time from the recording's start (s)", "tip error (mm)")?;
    for (k, (stage, name, s)) in stages.iter().enumerate() {
        let (Some(first), Some(last)) = (s.first(), s.last()) else { continue };
        if k % 2 == 0 {
            chart
                .draw_series([Rectangle::new([(first.time_s, 0.0), (last.time_s, top)], BLACK.mix(0.07).filled())])
                .map_err(e2s)?;
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(first.time_s, 0.0), (first.time_s, top)],
                4,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(e2s)?;
        let short = name.split(" (").next().unwrap_or(name);
        chart
            .draw_series([Text::new(
                format!("{stage} {short}"),
                (first.time_s, top * (0.97 - 0.05 * (k % 2) as f64)),
                (FONT, 12),
            )])
            .map_err(e2s)?;
    }
    for (k, (_, _, s)) in stages.iter().enumerate() {
        let line = chart
            .draw_series(LineSeries::new(s.iter().map(|p| (p.time_s, p.error_mm)), BLACK.stroke_width(2)))
            .map_err(e2s)?;
        if k == 0 {
            line.label("tip error, |measured - planned| (solid)").legend(|(x, y)| solid(x, y, BLACK.stroke_width(2)));
        }
    }
    legend_entry(&mut chart, "stage start (dashed), stages shaded in turn", BLACK.mix(0.6).stroke_width(1))?;
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// Figure 3: per motor, the largest following error in each time bin, one
/// small panel each at one scale.
fn draw_following(area: &Area, series: &Series) -> Result<(), String> {
    let bins = &series.following;
    let title = format!(
        "following error per motor while armed: largest |commanded - measured| in each {} bin",
        seconds(bins.width_s)
    );
    let area = area.titled(&title, (FONT, 22)).map_err(e2s)?;
    let gripper = |m: usize| series.gripper_motor == Some(m + 1);
    let largest = |motors: &dyn Fn(usize) -> bool| {
        let max =
            bins.bins.iter().flat_map(|b| b.iter().enumerate().filter(|(m, _)| motors(*m)).filter_map(|(_, e)| *e));
        nice_ceiling(max.max().unwrap_or(1) as f64 * 1.1)
    };
    // One scale for the cables, so that panels compare at a glance.
    let (cables_top, gripper_top) = (largest(&|m| !gripper(m)), largest(&gripper));
    let t1 = (bins.bins.len() as f64 * bins.width_s).max(series.duration_s).max(1.0);
    let panels = area.split_evenly((5, 4));
    for (m, panel) in panels.iter().enumerate().take(crate::link::protocol::MOTORS) {
        let (caption, top) = if gripper(m) {
            (format!("motor {} (gripper: a scale of its own)", m + 1), gripper_top)
        } else {
            (format!("motor {}", m + 1), cables_top)
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(caption, (FONT, 14))
            .margin(6)
            .x_label_area_size(34)
            .y_label_area_size(54)
            .build_cartesian_2d(0.0..t1, 0.0..top)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.12))
            .x_labels(4)
            .y_labels(4)
            .x_desc("time (s)")
            .y_desc("counts")
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 12))
            .draw()
            .map_err(e2s)?;
        // A gap where the pack was not armed: the line breaks there.
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut last = None;
        for (t, e) in bins.motor(m) {
            if last.is_some_and(|l: f64| t - l > bins.width_s * 1.5) {
                chart.draw_series(LineSeries::new(std::mem::take(&mut run), BLACK.stroke_width(1))).map_err(e2s)?;
            }
            run.push((t + bins.width_s / 2.0, e as f64));
            last = Some(t);
        }
        let single = run.len() == 1;
        let points = run.clone();
        chart.draw_series(LineSeries::new(run, BLACK.stroke_width(1))).map_err(e2s)?;
        if single {
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 2, BLACK.filled()))).map_err(e2s)?;
        }
    }
    // The legend in the last cell.
    if let Some(cell) = panels.last() {
        let (w, h) = cell.dim_in_pixel();
        let (x, y) = (20, i32::try_from(h / 3).unwrap_or(60));
        cell.draw(&solid(x, y, BLACK.stroke_width(1))).map_err(e2s)?;
        let lines = [
            format!("largest |error| in a {} bin,", seconds(bins.width_s)),
            "counts, frames while armed".to_string(),
            "(a gap: not armed then)".to_string(),
        ];
        for (k, text) in lines.iter().enumerate() {
            cell.draw(&Text::new(text.clone(), (x + 32, y - 6 + 18 * k as i32), (FONT, 13))).map_err(e2s)?;
        }
        cell.draw(&Rectangle::new([(8, y - 20), (i32::try_from(w).unwrap_or(300) - 8, y + 50)], BLACK.stroke_width(1)))
            .map_err(e2s)?;
    }
    Ok(())
}

fn seconds(s: f64) -> String {
    if s < 1.0 { format!("{:.0} ms", s * 1e3) } else { format!("{s:.2} s") }
}

/// Figure 4: the round trip (solid, circles) above and the share of frames
/// lost in each interval (dashed, crosses) below; link losses marked.
fn draw_link(area: &Area, link: &[LinkSample]) -> Result<(), String> {
    let area = area.titled("the link: round trip and frames lost over time", (FONT, 22)).map_err(e2s)?;
    let (upper, lower) = area.split_vertically(area.dim_in_pixel().1 / 2);
    let stats: Vec<&LinkSample> = link.iter().filter(|l| l.event == "stats").collect();
    let (t0, t1) = span(link.iter().map(|l| l.time_s)).unwrap_or((0.0, 1.0));
    let t1 = t1.max(t0 + 1.0);
    let rtt: Vec<(f64, f64)> = stats.iter().filter_map(|l| Some((l.time_s, l.round_trip_ms?))).collect();
    let loss: Vec<(f64, f64)> = stats
        .windows(2)
        .map(|w| {
            let sent = w[1].sent.saturating_sub(w[0].sent);
            let lost = w[1].lost.saturating_sub(w[0].lost);
            (w[1].time_s, if sent > 0 { 100.0 * lost as f64 / sent as f64 } else { 0.0 })
        })
        .collect();
    let events: Vec<(f64, &str)> =
        link.iter().filter(|l| l.event != "stats").map(|l| (l.time_s, l.event.as_str())).collect();
    // (area, values, axis, legend, dash: 0 solid)
    type Panel<'p, 'b> = (&'p Area<'b>, &'p [(f64, f64)], &'static str, &'static str, i32);
    let panels: [Panel; 2] = [
        (&upper, &rtt, "round trip (ms)", "round trip, once a second (solid, o)", 0),
        (&lower, &loss, "frames lost (% of sent)", "lost in each interval, % of frames sent (dashed, x)", 5),
    ];
    for (panel, values, desc, label, dash) in panels {
        let top = nice_ceiling(values.iter().map(|v| v.1).fold(0.0, f64::max) * 1.15);
        let mut chart = chart(panel, (t0, t1), (0.0, top))?;
        axes(&mut chart, "time from the recording's start (s)", desc)?;
        let style = BLACK.stroke_width(2);
        let drawn = if dash == 0 {
            chart.draw_series(LineSeries::new(values.iter().copied(), style)).map_err(e2s)?
        } else {
            chart.draw_series(DashedLineSeries::new(values.iter().copied(), 6, 4, style)).map_err(e2s)?
        };
        if dash == 0 {
            drawn.label(label).legend(move |(x, y)| solid(x, y, style));
        } else {
            drawn.label(label).legend(move |(x, y)| dashed(x, y, style));
        }
        if dash == 0 {
            chart.draw_series(values.iter().map(|&p| Circle::new(p, 3, BLACK.stroke_width(1)))).map_err(e2s)?;
        } else {
            chart.draw_series(values.iter().map(|&p| Cross::new(p, 3, BLACK.stroke_width(1)))).map_err(e2s)?;
        }
        for &(t, what) in &events {
            chart
                .draw_series(DashedLineSeries::new([(t, 0.0), (t, top)], 3, 3, BLACK.mix(0.7).stroke_width(1)))
                .map_err(e2s)?;
            chart.draw_series([Text::new(format!("link {what}"), (t, top * 0.93), (FONT, 12))]).map_err(e2s)?;
        }
        if !events.is_empty() {
            legend_entry(&mut chart, "link lost / back (dotted)", BLACK.mix(0.7).stroke_width(1))?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative luminance (sRGB, linearised; ITU-R BT.709 weights).
    fn luminance(c: RGBColor) -> f64 {
        let lin = |v: u8| {
            let v = f64::from(v) / 255.0;
            if v <= 0.04045 { v / 12.92 } else { ((v + 0.055) / 1.055).powf(2.4) }
        };
        0.2126 * lin(c.0) + 0.7152 * lin(c.1) + 0.0722 * lin(c.2)
    }

    #[test]
    fn the_error_scale_grows_lighter_from_end_to_end() {
        let l: Vec<f64> = (0..=100).map(|k| luminance(viridis(f64::from(k) / 100.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(viridis(-1.0), viridis(0.0));
        assert_eq!(viridis(2.0), RGBColor(254, 232, 37));
    }

    #[test]
    fn equal_ranges_keep_a_square_square() {
        // A 40 x 10 mm box on a 400 x 300 pixel plot: mm per pixel alike.
        let ((x0, x1), (y0, y1)) = equal_ranges((0.0, 40.0), (0.0, 10.0), (400, 300));
        approx::assert_relative_eq!((x1 - x0) / 400.0, (y1 - y0) / 300.0, epsilon = 1e-12);
        assert!(x0 < 0.0 && x1 > 40.0 && y0 < 0.0 && y1 > 10.0);
        approx::assert_relative_eq!((y0 + y1) / 2.0, 5.0, epsilon = 1e-12);
    }

    #[test]
    fn scale_tops_are_round() {
        for (max, top) in [(0.0, 1.0), (0.07, 0.1), (0.12, 0.2), (3.0, 5.0), (5.0, 5.0), (51.0, 100.0)] {
            approx::assert_relative_eq!(nice_ceiling(max), top, epsilon = 1e-12);
        }
    }
}
