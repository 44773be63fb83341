//! Figures like the paper's, as PNG files (plotters, bitmap backend).
//!
//! - Figure 4, `fig4_paths.png`: the vehicles' paths in 3-D at three moments (a third, two
//!   thirds and the end of the flight), waypoints marked, each plan dashed, the flown path
//!   solid, each vehicle's position at that moment as a dot.
//! - Figure 5, `fig5_position_uav{id}.png`: x, y, z against mission time, planned and flown.
//! - Figure 6, `fig6_velocity_uav{id}.png`: the velocity the same way.
//!
//! The time plots mark θ* (and each vehicle's arrival θ* + offset when it has one). A log
//! without samples is a plan only (`ground plan --plots DIR`): the figures then draw the
//! plans, the path "so far" in Figure 4 being the planned one.
//!
//! Text is drawn by ab_glyph with DejaVu Sans embedded in the binary
//! (`ground/assets/fonts`), so neither the build nor a run needs fontconfig, freetype or a
//! system font.

use crate::mission::flight_log::{FlightLog, TrackSample, VehicleLog};
use nalgebra::Vector3;
use plotters::coord::{CoordTranslate, Shift};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Figure 4's size in pixels (width, height).
pub const PATHS_SIZE_PX: (u32, u32) = (1800, 760);
/// Figures 5 and 6's size in pixels (width, height).
pub const TIME_SERIES_SIZE_PX: (u32, u32) = (1200, 1100);

/// DejaVu Sans (Bitstream Vera licence, DejaVu changes public domain: see
/// `ground/assets/fonts/LICENSE-DejaVu.txt`).
const FONT_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// The family plotters asks for by default (mesh labels, captions).
const FONT_FAMILY: &str = "sans-serif";

/// Why the figures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: cannot create the figure directory: {source}", .path.display())]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot draw the figure: {reason}", .path.display())]
    Draw { path: PathBuf, reason: String },
    #[error("{}: cannot write the PNG: {reason}", .path.display())]
    Write { path: PathBuf, reason: String },
    #[error("the embedded plot font (DejaVu Sans) is not a valid font")]
    Font,
    #[error("the flight log has no vehicles: there is nothing to plot")]
    NoVehicles,
}

/// Writes Figures 4, 5 and 6 for `log` into `dir` (created if missing) and returns the
/// files written, Figure 4 first, then per vehicle (in log order) its Figures 5 and 6.
pub fn write_figures(log: &FlightLog, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    write_figures_inspected(log, dir, |_, _| ())
}

/// [`write_figures`], showing each figure's pixels (RGB) to `inspect` before writing it.
fn write_figures_inspected(
    log: &FlightLog,
    dir: &Path,
    mut inspect: impl FnMut(Figure, &[u8]),
) -> Result<Vec<PathBuf>, PlotError> {
    if log.vehicles.is_empty() {
        return Err(PlotError::NoVehicles);
    }
    register_font()?;
    std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir { path: dir.to_owned(), source })?;
    let mut written = Vec::new();
    for figure in figures(log) {
        let path = dir.join(figure.file_name(log));
        let size = figure.size_px();
        let pixels = render(log, figure).map_err(|reason| PlotError::Draw { path: path.clone(), reason })?;
        inspect(figure, &pixels);
        save_png(&path, size, &pixels)?;
        written.push(path);
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------
// Figures and rendering.

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Drawn = Result<(), Box<dyn std::error::Error>>;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    Position,
    Velocity,
}

/// One figure file; vehicles by their index in the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Figure {
    Paths,
    TimeSeries { vehicle: usize, quantity: Quantity },
}

impl Figure {
    fn file_name(self, log: &FlightLog) -> String {
        match self {
            Figure::Paths => "fig4_paths.png".into(),
            Figure::TimeSeries { vehicle, quantity } => {
                let id = log.vehicles[vehicle].vehicle_id;
                match quantity {
                    Quantity::Position => format!("fig5_position_uav{id}.png"),
                    Quantity::Velocity => format!("fig6_velocity_uav{id}.png"),
                }
            }
        }
    }

    fn size_px(self) -> (u32, u32) {
        match self {
            Figure::Paths => PATHS_SIZE_PX,
            Figure::TimeSeries { .. } => TIME_SERIES_SIZE_PX,
        }
    }
}

fn figures(log: &FlightLog) -> Vec<Figure> {
    let mut out = vec![Figure::Paths];
    for vehicle in 0..log.vehicles.len() {
        out.push(Figure::TimeSeries { vehicle, quantity: Quantity::Position });
        out.push(Figure::TimeSeries { vehicle, quantity: Quantity::Velocity });
    }
    out
}

/// Registers the embedded font with plotters (once per process).
fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Draws a figure into an RGB buffer (row-major, 3 bytes a pixel).
fn render(log: &FlightLog, figure: Figure) -> Result<Vec<u8>, String> {
    let (w, h) = figure.size_px();
    let mut pixels = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        let drawn = root.fill(&WHITE).map_err(Into::into).and_then(|()| match figure {
            Figure::Paths => draw_paths(&root, log),
            Figure::TimeSeries { vehicle, quantity } => draw_time_series(&root, log, vehicle, quantity),
        });
        drawn.map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(pixels)
}

/// Encodes an RGB buffer as PNG at `path`.
fn save_png(path: &Path, size: (u32, u32), pixels: &[u8]) -> Result<(), PlotError> {
    let fail = |reason: String| PlotError::Write { path: path.to_owned(), reason };
    let mut backend = BitMapBackend::new(path, size);
    backend.blit_bitmap((0, 0), size, pixels).map_err(|e| fail(e.to_string()))?;
    backend.present().map_err(|e| fail(e.to_string()))
}

// ---------------------------------------------------------------------------------------
// Styling.

/// Vehicle colours (the "tab10" palette), by index in the log.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
/// Dash and gap of planned lines, of the θ* line, of arrival lines. [px]
const PLAN_DASH: (i32, i32) = (8, 5);
const THETA_DASH: (i32, i32) = (6, 4);
const ARRIVAL_DASH: (i32, i32) = (2, 4);
const INK: RGBColor = RGBColor(30, 30, 30);
const GREY: RGBColor = RGBColor(110, 110, 110);

fn colour(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// A darker shade of a colour (for the dashed plan drawn over the flown line).
fn darker(c: RGBColor) -> RGBColor {
    RGBColor((c.0 as f64 * 0.55) as u8, (c.1 as f64 * 0.55) as u8, (c.2 as f64 * 0.55) as u8)
}

fn font(size: u32) -> TextStyle<'static> {
    (FONT_FAMILY, size).into_font().color(&INK)
}

fn font_at(size: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    font(size).pos(Pos::new(h, v))
}

// ---------------------------------------------------------------------------------------
// Data.

/// The moment the flight ends: the latest plan end (θ* plus the largest arrival offset),
/// or θ* if that is later. [s]
fn flight_end_s(log: &FlightLog) -> f64 {
    let plans = log.vehicles.iter().map(|v| v.plan.total_time_s()).filter(|t| t.is_finite());
    let end = plans.chain(theta_star(log)).fold(0.0, f64::max);
    if end > 0.0 { end } else { 1.0 }
}

fn theta_star(log: &FlightLog) -> Option<f64> {
    log.theta_star_s.filter(|t| t.is_finite() && *t > 0.0)
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn finite_samples(vehicle: &VehicleLog) -> impl Iterator<Item = &TrackSample> {
    vehicle
        .samples
        .iter()
        .filter(|s| s.mission_time_s.is_finite() && finite(&s.position_m) && finite(&s.velocity_mps))
}

/// The plan every `n`-th of `[t0, t1]`. (time, position, velocity)
fn planned_states(
    vehicle: &VehicleLog,
    t0: f64,
    t1: f64,
    n: usize,
) -> Vec<(f64, Vector3<f64>, Vector3<f64>)> {
    (0..=n)
        .map(|k| t0 + (t1 - t0) * k as f64 / n as f64)
        .map(|t| {
            let s = vehicle.planned(t);
            (t, s.position_m, s.velocity_mps)
        })
        .filter(|(_, p, v)| finite(p) && finite(v))
        .collect()
}

/// The flown position at `t`, interpolated between samples (held outside them).
fn flown_position_at(vehicle: &VehicleLog, t: f64) -> Option<Vector3<f64>> {
    let samples: Vec<&TrackSample> = finite_samples(vehicle).collect();
    let after = samples.partition_point(|s| s.mission_time_s <= t);
    match (after.checked_sub(1).map(|k| samples[k]), samples.get(after)) {
        (Some(a), Some(b)) if b.mission_time_s > a.mission_time_s => {
            let f = (t - a.mission_time_s) / (b.mission_time_s - a.mission_time_s);
            Some(a.position_m + (b.position_m - a.position_m) * f)
        }
        (Some(a), _) => Some(a.position_m),
        (None, Some(b)) => Some(b.position_m),
        (None, None) => None,
    }
}

/// `[lo, hi]` around the values, padded by 8 %, at least `min_span` wide; a fallback
/// without finite values.
fn padded_range(values: impl Iterator<Item = f64>, min_span: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return (-min_span / 2.0, min_span / 2.0);
    }
    let span = (hi - lo).max(min_span);
    let mid = (lo + hi) / 2.0;
    let (lo, hi) = (mid - 0.54 * span, mid + 0.54 * span);
    if lo.is_finite() && hi.is_finite() && hi > lo { (lo, hi) } else { (-min_span / 2.0, min_span / 2.0) }
}

/// Draws a centred title in a band at the top and returns the area below it. (Glyphs
/// drawn by ab_glyph reach above plotters' layout box, so the text sits a little low.)
fn titled<'a>(area: &Area<'a>, title: &str, size: u32) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    let band = size as i32 * 2;
    let (w, _) = area.dim_in_pixel();
    area.draw(&Text::new(
        title.to_owned(),
        (w as i32 / 2, band / 2 + size as i32 / 4),
        font_at(size, HPos::Center, VPos::Center),
    ))?;
    Ok(area.split_vertically(band).1)
}

/// Decimals for tick labels over `span` with at most `max_ticks`. Plotters steps by 1, 2
/// or 5 × 10^k, the finest step that keeps the count within `max_ticks`; the count depends
/// on where the range starts, so this takes the finest step plotters may choose (a label
/// may get a decimal more than it needs, never one less).
fn tick_decimals(span: f64, max_ticks: usize) -> usize {
    if !(span.is_finite() && span > 0.0) {
        return 1;
    }
    let mut k = (span / max_ticks.max(1) as f64).log10().floor() as i32 - 1;
    while k < 300 {
        for m in [1.0, 2.0, 5.0] {
            let step = m * 10f64.powi(k);
            if (span / step).floor() <= max_ticks as f64 {
                return (-step.log10().floor()).clamp(0.0, 3.0) as usize;
            }
        }
        k += 1;
    }
    0
}

/// A tick label with `decimals` decimals, never "-0.0".
fn tick_label(value: f64, decimals: usize) -> String {
    let value = if value.abs() < 0.5 * 10f64.powi(-(decimals as i32)) { 0.0 } else { value };
    format!("{value:.decimals$}")
}

/// Draws a solid line `2 radius + 1` pixels wide as 1-pixel polylines under a round brush
/// (plotters draws wide lines as one polygon per segment, which turns spiky where many
/// short segments bend).
fn draw_brushed<CT: CoordTranslate>(
    area: &DrawingArea<BitMapBackend<'_>, CT>,
    points: impl IntoIterator<Item = CT::From>,
    colour: RGBColor,
    radius: i32,
) -> Drawn {
    let coord = area.as_coord_spec();
    let (bx, by) = area.get_base_pixel();
    let mut pixels: Vec<(i32, i32)> = Vec::new();
    for p in points {
        let (x, y) = coord.translate(&p);
        let q = (x - bx, y - by);
        if pixels.last() != Some(&q) {
            pixels.push(q);
        }
    }
    let flat = area.strip_coord_spec();
    for dx in -radius..=radius {
        for dy in -radius..=radius {
            if dx * dx + dy * dy <= radius * radius + radius {
                let shifted: Vec<(i32, i32)> = pixels.iter().map(|&(x, y)| (x + dx, y + dy)).collect();
                flat.draw(&PathElement::new(shifted, colour.stroke_width(1)))?;
            }
        }
    }
    Ok(())
}

/// Drops points closer than `min_step` to the last one kept (wide lines of many tiny
/// segments draw spiky in plotters); keeps the last point.
fn thinned(points: Vec<(f64, f64, f64)>, min_step: f64) -> Vec<(f64, f64, f64)> {
    let mut out: Vec<(f64, f64, f64)> = Vec::with_capacity(points.len());
    let last = points.last().copied();
    for p in points {
        let far = out.last().is_none_or(|q| {
            let d = ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2) + (p.2 - q.2).powi(2)).sqrt();
            d >= min_step
        });
        if far {
            out.push(p);
        }
    }
    if let (Some(l), Some(q)) = (last, out.last())
        && l != *q
    {
        out.push(l);
    }
    out
}

// ---------------------------------------------------------------------------------------
// Legends (drawn beside the plots, never over the data).

#[derive(Debug, Clone, Copy)]
enum Swatch {
    /// `dash`: dash and gap lengths [px]; solid without.
    Line {
        colour: RGBColor,
        width: u32,
        dash: Option<(i32, i32)>,
    },
    Dot {
        colour: RGBColor,
    },
    Square {
        colour: RGBColor,
    },
    Ring {
        colour: RGBColor,
    },
}

struct Entry {
    swatch: Swatch,
    label: String,
}

fn entry(swatch: Swatch, label: impl Into<String>) -> Entry {
    Entry { swatch, label: label.into() }
}

const LEGEND_FONT_PX: u32 = 17;
const LEGEND_ROW_PX: i32 = 28;
/// Swatch, gap, label: the label starts this far right of the entry's left. [px]
const LEGEND_LABEL_X: i32 = 54;
/// Between columns. [px]
const LEGEND_GAP_PX: i32 = 40;

/// A legend laid out in a grid, centred in its area's width.
struct LegendLayout {
    columns: usize,
    column_px: Vec<i32>,
    left: i32,
}

impl LegendLayout {
    /// The most columns (at most `max_columns`) whose widths fit `area`'s width.
    fn new(area: &Area, entries: &[Entry], max_columns: usize) -> Self {
        let (w, _) = area.dim_in_pixel();
        let style = font(LEGEND_FONT_PX);
        let widths: Vec<i32> = entries
            .iter()
            .map(|e| {
                LEGEND_LABEL_X + area.estimate_text_size(&e.label, &style).map_or(150, |(tw, _)| tw as i32)
            })
            .collect();
        let mut layout = LegendLayout { columns: 1, column_px: vec![0], left: 10 };
        for columns in (1..=max_columns.clamp(1, entries.len().max(1))).rev() {
            let column_px: Vec<i32> = (0..columns)
                .map(|c| widths.iter().skip(c).step_by(columns).copied().max().unwrap_or(0) + LEGEND_GAP_PX)
                .collect();
            let total = column_px.iter().sum::<i32>() - LEGEND_GAP_PX;
            layout = LegendLayout { columns, column_px, left: ((w as i32 - total) / 2).max(10) };
            if total <= w as i32 - 20 {
                break;
            }
        }
        layout
    }

    fn rows(&self, entries: usize) -> i32 {
        entries.div_ceil(self.columns) as i32
    }
}

/// Draws the entries, the first row's middle at `top` (in `area`'s pixels).
fn draw_legend(area: &Area, entries: &[Entry], layout: &LegendLayout, top: i32) -> Drawn {
    for (k, e) in entries.iter().enumerate() {
        let column = k % layout.columns;
        let x = layout.left + layout.column_px[..column].iter().sum::<i32>();
        let y = top + (k / layout.columns) as i32 * LEGEND_ROW_PX;
        match e.swatch {
            Swatch::Line { colour, width, dash: None } => {
                area.draw(&PathElement::new(vec![(x, y), (x + 44, y)], colour.stroke_width(width)))?
            }
            Swatch::Line { colour, width, dash: Some((dash, gap)) } => area.draw(&DashedPathElement::new(
                vec![(x, y), (x + 44, y)],
                dash,
                gap,
                colour.stroke_width(width),
            ))?,
            Swatch::Dot { colour } => {
                area.draw(&Circle::new((x + 22, y), 7, colour.filled()))?;
                area.draw(&Circle::new((x + 22, y), 7, INK.stroke_width(1)))?;
            }
            Swatch::Ring { colour } => {
                area.draw(&Circle::new((x + 22, y), 5, WHITE.filled()))?;
                area.draw(&Circle::new((x + 22, y), 5, colour.stroke_width(2)))?;
            }
            Swatch::Square { colour } => {
                area.draw(&Rectangle::new([(x + 16, y - 6), (x + 28, y + 6)], colour.stroke_width(2)))?
            }
        }
        let style = font_at(LEGEND_FONT_PX, HPos::Left, VPos::Center);
        area.draw(&Text::new(e.label.clone(), (x + LEGEND_LABEL_X, y), style))?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Figure 4: paths in 3-D at three moments.

fn draw_paths(root: &Area, log: &FlightLog) -> Drawn {
    let flown = log.vehicles.iter().any(|v| !v.samples.is_empty());
    let title = if flown {
        format!("Figure 4: paths at three moments, planned (dashed) and flown (solid) — {}", log.scenario)
    } else {
        format!("Figure 4: planned paths at three moments — {}", log.scenario)
    };
    let body = titled(root, &title, 26)?;
    let entries = paths_legend(log, flown);
    let layout = LegendLayout::new(&body, &entries, 4);
    let (_, h) = body.dim_in_pixel();
    let (panels_area, legend_area) =
        body.split_vertically(h as i32 - 20 - LEGEND_ROW_PX * layout.rows(entries.len()));
    let panels = panels_area.split_evenly((1, 3));

    // One cube around everything, so the three axes share a scale.
    let mut points: Vec<Vector3<f64>> = Vec::new();
    let end_s = flight_end_s(log);
    for vehicle in &log.vehicles {
        points.extend(vehicle.waypoints_m.iter().copied().filter(finite));
        points.extend(planned_states(vehicle, 0.0, end_s, 200).into_iter().map(|(_, p, _)| p));
        points.extend(finite_samples(vehicle).map(|s| s.position_m));
    }
    let ranges: Vec<(f64, f64)> = (0..3).map(|i| padded_range(points.iter().map(|p| p[i]), 0.5)).collect();
    let half = ranges.iter().map(|(lo, hi)| (hi - lo) / 2.0).fold(0.0, f64::max);
    let cube: Vec<std::ops::Range<f64>> = ranges
        .iter()
        .map(|(lo, hi)| {
            let mid = (lo + hi) / 2.0;
            mid - half..mid + half
        })
        .collect();

    const CUBE_TICKS: usize = 5;
    let cube_decimals = tick_decimals(2.0 * half, CUBE_TICKS);
    // Wide lines are drawn from points at least this far apart (about 1.5 px).
    let min_step = 2.0 * half / 350.0;
    let theta = theta_star(log);
    let moments = [end_s / 3.0, 2.0 * end_s / 3.0, end_s];
    let fractions = ["θ*/3", "2θ*/3", "θ*"];
    for ((panel, &t), fraction) in panels.iter().zip(&moments).zip(fractions) {
        let caption = match theta {
            Some(th) if (th - end_s).abs() < 1e-6 * end_s.max(1.0) => format!("t = {t:.2} s = {fraction}"),
            _ if t == end_s => format!("t = {t:.2} s (end of the plans)"),
            _ => format!("t = {t:.2} s ({} of the flight)", if 2.0 * t < end_s { "1/3" } else { "2/3" }),
        };
        // Plotters' 3-D y axis is the vertical: (east, up, north).
        let mut chart = ChartBuilder::on(panel).caption(caption, font(22)).margin(18).build_cartesian_3d(
            cube[0].clone(),
            cube[2].clone(),
            cube[1].clone(),
        )?;
        chart.with_projection(|mut pb| {
            pb.yaw = 0.65;
            pb.pitch = 0.35;
            pb.scale = 0.78;
            pb.into_matrix()
        });
        let format = |v: &f64| tick_label(*v, cube_decimals);
        chart
            .configure_axes()
            .label_style(font(14))
            .x_labels(CUBE_TICKS)
            .y_labels(CUBE_TICKS)
            .z_labels(CUBE_TICKS)
            .x_formatter(&format)
            .y_formatter(&format)
            .z_formatter(&format)
            .max_light_lines(2)
            .light_grid_style(BLACK.mix(0.06))
            .bold_grid_style(BLACK.mix(0.18))
            .draw()?;
        let enu = |p: &Vector3<f64>| (p.x, p.z, p.y);
        for (index, vehicle) in log.vehicles.iter().enumerate() {
            let c = colour(index);
            let plan_end = vehicle.plan.total_time_s();
            let planned_path = |from: f64, to: f64| -> Vec<(f64, f64, f64)> {
                let states = planned_states(vehicle, from, to, 400);
                thinned(states.iter().map(|(_, p, _)| enu(p)).collect(), min_step)
            };
            // Flown: the whole plan dashed over the path flown so far. Planned only: the
            // plan so far solid, the rest dashed.
            let (so_far, plan) = if vehicle.samples.is_empty() {
                (planned_path(0.0, t.min(plan_end)), planned_path(t.min(plan_end), plan_end))
            } else {
                let flown =
                    finite_samples(vehicle).filter(|s| s.mission_time_s <= t).map(|s| enu(&s.position_m));
                (thinned(flown.collect(), min_step), planned_path(0.0, plan_end))
            };
            draw_brushed(chart.plotting_area(), so_far, c, 1)?;
            chart.draw_series(DashedLineSeries::new(
                plan,
                PLAN_DASH.0,
                PLAN_DASH.1,
                darker(c).stroke_width(2),
            ))?;
            for p in vehicle.waypoints_m.iter().filter(|p| finite(p)) {
                chart.plotting_area().draw(
                    &(EmptyElement::at(enu(p)) + Rectangle::new([(-6, -6), (6, 6)], c.stroke_width(2))),
                )?;
            }
            let now = if vehicle.samples.is_empty() {
                Some(vehicle.planned(t).position_m).filter(finite)
            } else {
                flown_position_at(vehicle, t)
            };
            if let Some(p) = now {
                chart.plotting_area().draw(
                    &(EmptyElement::at(enu(&p))
                        + Circle::new((0, 0), 8, c.filled())
                        + Circle::new((0, 0), 8, INK.stroke_width(1))),
                )?;
            }
        }
        // Axis names, beside the edges plotters labels with this projection.
        let (x0, x1) = (cube[0].start, cube[0].end);
        let (y0, y1) = (cube[1].start, cube[1].end);
        let (z0, z1) = (cube[2].start, cube[2].end);
        let area = chart.plotting_area();
        area.draw(
            &(EmptyElement::at(((x0 + x1) / 2.0, z0, y1))
                + Text::new("x east [m]", (0, 34), font_at(16, HPos::Center, VPos::Top))),
        )?;
        area.draw(
            &(EmptyElement::at((x1, z0, (y0 + y1) / 2.0))
                + Text::new("y north [m]", (30, 30), font_at(16, HPos::Left, VPos::Top))),
        )?;
        area.draw(
            &(EmptyElement::at((x0, z1, y1))
                + Text::new("z up [m]", (0, -16), font_at(16, HPos::Center, VPos::Bottom))),
        )?;
    }

    draw_legend(&legend_area, &entries, &layout, 20)?;
    Ok(())
}

/// Figure 4's legend: per vehicle (a row each) its plan, its path so far, its position,
/// its waypoints.
fn paths_legend(log: &FlightLog, flown: bool) -> Vec<Entry> {
    let mut entries = Vec::new();
    for (index, vehicle) in log.vehicles.iter().enumerate() {
        let c = colour(index);
        let id = vehicle.vehicle_id;
        let (plan, so_far) = if flown {
            (format!("UAV {id} plan"), format!("UAV {id} flown so far"))
        } else {
            (format!("UAV {id} plan ahead"), format!("UAV {id} plan so far"))
        };
        entries.push(entry(Swatch::Line { colour: darker(c), width: 2, dash: Some(PLAN_DASH) }, plan));
        entries.push(entry(Swatch::Line { colour: c, width: 3, dash: None }, so_far));
        entries.push(entry(Swatch::Dot { colour: c }, format!("UAV {id} at t")));
        entries.push(entry(Swatch::Square { colour: c }, format!("UAV {id} waypoints")));
    }
    entries
}

// ---------------------------------------------------------------------------------------
// Figures 5 and 6: position and velocity against time.

fn draw_time_series(root: &Area, log: &FlightLog, index: usize, quantity: Quantity) -> Drawn {
    let vehicle = &log.vehicles[index];
    let c = colour(index);
    let flown = !vehicle.samples.is_empty();
    let (number, what, unit, names, min_span) = match quantity {
        Quantity::Position => ("5", "position", "m", ["x (east)", "y (north)", "z (up)"], 0.2),
        Quantity::Velocity => ("6", "velocity", "m/s", ["vx (east)", "vy (north)", "vz (up)"], 0.2),
    };
    let mode = if flown { "planned and flown" } else { "planned" };
    let title = format!("Figure {number}: UAV {} {what}, {mode} — {}", vehicle.vehicle_id, log.scenario);
    let body = titled(root, &title, 26)?;
    let theta = theta_star(log);
    let arrival = theta
        .map(|th| th + vehicle.arrival_offset_s)
        .filter(|t| t.is_finite() && vehicle.arrival_offset_s.abs() > 1e-9);
    // Samples after it are the landing.
    let landing = Some(vehicle.measured_until_s).filter(|t| flown && t.is_finite());
    // Dashed black over the flown line; solid in the vehicle's colour when drawn alone.
    let plan_colour = if flown { INK } else { c };
    let mut entries = vec![entry(
        Swatch::Line {
            colour: plan_colour,
            width: if flown { 2 } else { 3 },
            dash: flown.then_some(PLAN_DASH),
        },
        "planned",
    )];
    if flown {
        entries.push(entry(Swatch::Line { colour: c, width: 5, dash: None }, "flown"));
    }
    entries.push(entry(Swatch::Ring { colour: plan_colour }, "waypoint (planned)"));
    if let Some(th) = theta {
        entries.push(entry(
            Swatch::Line { colour: GREY, width: 2, dash: Some(THETA_DASH) },
            format!("θ* = {th:.2} s"),
        ));
    }
    if let Some(ta) = arrival {
        entries.push(entry(
            Swatch::Line { colour: c, width: 2, dash: Some(ARRIVAL_DASH) },
            format!("arrival θ* {:+.2} s = {ta:.2} s", vehicle.arrival_offset_s),
        ));
    }
    if let Some(tl) = landing {
        entries.push(entry(
            Swatch::Line { colour: GREY, width: 2, dash: Some(ARRIVAL_DASH) },
            format!("landing from {tl:.2} s"),
        ));
    }
    let layout = LegendLayout::new(&body, &entries, entries.len());
    let (legend_area, plots) = body.split_vertically(16 + LEGEND_ROW_PX * layout.rows(entries.len()));
    let panels = plots.split_evenly((3, 1));

    // Time window: the mission from 0 (or the first sample) to the end (or the last sample).
    let samples: Vec<&TrackSample> = finite_samples(vehicle).collect();
    let plan_end = vehicle.plan.total_time_s();
    let first = samples.first().map_or(0.0, |s| s.mission_time_s.min(0.0));
    let last = samples.last().map_or(0.0, |s| s.mission_time_s);
    let t0 = first;
    let t1 = [plan_end, last, theta_star(log).unwrap_or(0.0)]
        .into_iter()
        .filter(|t| t.is_finite())
        .fold(0.0, f64::max);
    let t1 = if t1 > t0 { t1 + 0.04 * (t1 - t0) } else { t0 + 1.0 };
    let planned = planned_states(vehicle, t0.max(0.0), t1, 800);
    let waypoint_times: Vec<f64> = vehicle.plan.waypoint_times_s();
    let pick = |p: &Vector3<f64>, v: &Vector3<f64>| match quantity {
        Quantity::Position => *p,
        Quantity::Velocity => *v,
    };

    const T_TICKS: usize = 12;
    const VALUE_TICKS: usize = 6;
    let t_decimals = tick_decimals(t1 - t0, T_TICKS);
    for (axis, panel) in panels.iter().enumerate() {
        let values = planned
            .iter()
            .map(|(_, p, v)| pick(p, v)[axis])
            .chain(samples.iter().map(|s| pick(&s.position_m, &s.velocity_mps)[axis]));
        let (lo, hi) = padded_range(values, min_span);
        let bottom = axis == 2;
        let mut chart = ChartBuilder::on(panel)
            .margin_top(14)
            .margin_bottom(if bottom { 6 } else { 10 })
            .margin_left(14)
            .margin_right(24)
            .x_label_area_size(if bottom { 58 } else { 30 })
            .y_label_area_size(96)
            .build_cartesian_2d(t0..t1, lo..hi)?;
        let y_decimals = tick_decimals(hi - lo, VALUE_TICKS);
        let x_format = |t: &f64| tick_label(*t, t_decimals);
        let y_format = |v: &f64| tick_label(*v, y_decimals);
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(format!("{} [{unit}]", names[axis]))
            .label_style(font(16))
            .axis_desc_style(font(18))
            .bold_line_style(BLACK.mix(0.12))
            .light_line_style(BLACK.mix(0.04))
            .x_labels(T_TICKS)
            .y_labels(VALUE_TICKS)
            .x_label_formatter(&x_format)
            .y_label_formatter(&y_format);
        if bottom {
            mesh.x_desc("mission time t [s]");
        }
        mesh.draw()?;

        if let Some(th) = theta {
            chart.draw_series(DashedLineSeries::new(
                [(th, lo), (th, hi)],
                THETA_DASH.0,
                THETA_DASH.1,
                GREY.stroke_width(2),
            ))?;
            // Beside the line, on the side with room.
            let label = if th > t0 + 0.92 * (t1 - t0) {
                Text::new("θ*", (-6, 4), font_at(17, HPos::Right, VPos::Top))
            } else {
                Text::new("θ*", (6, 4), font_at(17, HPos::Left, VPos::Top))
            };
            chart.plotting_area().draw(&(EmptyElement::at((th, hi)) + label))?;
        }
        if let Some(tl) = landing {
            let style = GREY.stroke_width(2);
            chart.draw_series(DashedLineSeries::new(
                [(tl, lo), (tl, hi)],
                ARRIVAL_DASH.0,
                ARRIVAL_DASH.1,
                style,
            ))?;
        }
        if let Some(ta) = arrival {
            chart.draw_series(DashedLineSeries::new(
                [(ta, lo), (ta, hi)],
                ARRIVAL_DASH.0,
                ARRIVAL_DASH.1,
                c.stroke_width(2),
            ))?;
        }
        if flown {
            draw_brushed(
                chart.plotting_area(),
                samples.iter().map(|s| (s.mission_time_s, pick(&s.position_m, &s.velocity_mps)[axis])),
                c,
                2,
            )?;
        }
        let plan_points = planned.iter().map(|(t, p, v)| (*t, pick(p, v)[axis]));
        if flown {
            chart.draw_series(DashedLineSeries::new(
                plan_points,
                PLAN_DASH.0,
                PLAN_DASH.1,
                plan_colour.stroke_width(2),
            ))?;
        } else {
            draw_brushed(chart.plotting_area(), plan_points, plan_colour, 1)?;
        }
        chart.draw_series(waypoint_times.iter().filter(|t| t.is_finite()).map(|&t| {
            let s = vehicle.planned(t);
            let value = pick(&s.position_m, &s.velocity_mps)[axis];
            EmptyElement::at((t, value))
                + Circle::new((0, 0), 5, WHITE.filled())
                + Circle::new((0, 0), 5, plan_colour.stroke_width(2))
        }))?;
    }

    draw_legend(&legend_area, &entries, &layout, 22)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::flight_log::VehicleOutcome;
    use crate::planning::team::plan_team;
    use crate::scenario::Scenario;

    fn paper_log() -> FlightLog {
        let scenario = Scenario::paper();
        let team = plan_team(&scenario).expect("the paper scenario plans");
        FlightLog::of_team(&scenario.name, &team)
    }

    /// The paper log flown: samples at 50 Hz that lag the plan a little and wobble, a
    /// second's hover at the end, then a landing at 1 m/s.
    fn flown_log() -> FlightLog {
        let mut log = paper_log();
        for (k, vehicle) in log.vehicles.iter_mut().enumerate() {
            let land_s = vehicle.plan.total_time_s() + 1.0;
            let end_s = land_s + 3.0;
            vehicle.samples = (0..=(end_s * 50.0) as usize)
                .map(|i| {
                    let t = i as f64 / 50.0;
                    let lagged = vehicle.planned(t - 0.15);
                    let wobble =
                        Vector3::new((3.0 * t).sin(), (2.0 * t + k as f64).cos(), (5.0 * t).sin()) * 0.03;
                    let mut position_m = lagged.position_m + wobble;
                    let mut velocity_mps = lagged.velocity_mps + wobble * 2.0;
                    if t > land_s {
                        position_m.z = (position_m.z - (t - land_s)).max(0.0);
                        velocity_mps.z = if position_m.z > 0.0 { -1.0 } else { 0.0 };
                    }
                    TrackSample { mission_time_s: t, position_m, velocity_mps, attitude: None }
                })
                .collect();
            vehicle.measured_until_s = land_s;
            vehicle.outcome = VehicleOutcome::Completed;
        }
        log
    }

    /// Width and height from a PNG's signature and IHDR chunk.
    fn png_size(bytes: &[u8]) -> (u32, u32) {
        assert!(bytes.len() > 33, "too short for a PNG: {} bytes", bytes.len());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR", "first chunk");
        let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        (be(16), be(20))
    }

    fn distinct_colours(pixels: &[u8]) -> usize {
        let mut colours: Vec<[u8; 3]> = pixels.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        colours.sort_unstable();
        colours.dedup();
        colours.len()
    }

    /// Mostly white paper, but a fair share drawn, in many colours (lines in each
    /// vehicle's colour, antialiased text, grids), each vehicle's colour where its lines are.
    fn check_pixels(log: &FlightLog, figure: Figure, pixels: &[u8]) {
        let (w, h) = figure.size_px();
        assert_eq!(pixels.len(), w as usize * h as usize * 3);
        let total = (w * h) as usize;
        let white = pixels.chunks_exact(3).filter(|c| c == &[255, 255, 255]).count();
        assert!(white < total * 97 / 100, "{figure:?}: {white} of {total} pixels white");
        assert!(white > total / 2, "{figure:?}: only {white} of {total} pixels white");
        let colours = distinct_colours(pixels);
        assert!(colours > 50, "{figure:?}: {colours} colours");
        let vehicles: Vec<usize> = match figure {
            Figure::Paths => (0..log.vehicles.len()).collect(),
            Figure::TimeSeries { vehicle, .. } => vec![vehicle],
        };
        for index in vehicles {
            let RGBColor(r, g, b) = colour(index);
            let n = pixels.chunks_exact(3).filter(|c| c == &[r, g, b]).count();
            assert!(n > 500, "{figure:?}: vehicle {index}'s colour in only {n} pixels");
        }
    }

    /// Writes the figures, checks each one's pixels, then the files: names, PNG size.
    fn check_written(log: &FlightLog, dir: &Path) {
        let mut inspected = 0;
        let written = write_figures_inspected(log, dir, |figure, pixels| {
            check_pixels(log, figure, pixels);
            inspected += 1;
        })
        .unwrap();
        assert_eq!(inspected, written.len());
        let names: Vec<String> =
            written.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(
            names,
            [
                "fig4_paths.png",
                "fig5_position_uav1.png",
                "fig6_velocity_uav1.png",
                "fig5_position_uav2.png",
                "fig6_velocity_uav2.png"
            ]
        );
        for path in &written {
            assert!(path.starts_with(dir));
            let bytes = std::fs::read(path).unwrap();
            let expected = if path.ends_with("fig4_paths.png") { PATHS_SIZE_PX } else { TIME_SERIES_SIZE_PX };
            assert_eq!(png_size(&bytes), expected, "{}", path.display());
            // Compressed, but a drawing does not compress to nothing.
            assert!(bytes.len() > 20_000, "{}: {} bytes", path.display(), bytes.len());
        }
    }

    fn scratch_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rendezvous-plots-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_planned_only_paper_log_gives_the_five_figures() {
        let dir = scratch_dir("planned").join("nested");
        check_written(&paper_log(), &dir);
        std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_flown_log_gives_the_five_figures() {
        let dir = scratch_dir("flown");
        check_written(&flown_log(), &dir);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn errors_name_the_path() {
        // A file where the directory should be.
        let file = scratch_dir("not-a-dir");
        std::fs::write(&file, b"x").unwrap();
        let err = write_figures(&paper_log(), &file.join("figs")).unwrap_err();
        assert!(matches!(err, PlotError::CreateDir { .. }), "{err:?}");
        assert!(err.to_string().contains(&file.display().to_string()), "{err}");
        std::fs::remove_file(&file).unwrap();

        let empty = FlightLog { scenario: "empty".into(), theta_star_s: None, vehicles: vec![] };
        assert!(matches!(write_figures(&empty, Path::new("unused")), Err(PlotError::NoVehicles)));
    }

    #[test]
    fn odd_values_do_not_panic() {
        let mut log = flown_log();
        log.theta_star_s = Some(f64::NAN);
        log.vehicles[0].samples[3].position_m.x = f64::INFINITY;
        log.vehicles[0].samples[4].mission_time_s = f64::NAN;
        log.vehicles[0].samples[5].velocity_mps.z = 1e300;
        log.vehicles[1].samples.truncate(1);
        log.vehicles[1].arrival_offset_s = 1.5;
        log.vehicles[1].waypoints_m.push(Vector3::new(f64::NAN, 0.0, 0.0));
        register_font().unwrap();
        for figure in figures(&log) {
            render(&log, figure).unwrap();
        }
    }

    #[test]
    fn tick_decimals_follow_plotters_steps() {
        // Steps of 1 s over 11.8 s with 12 ticks; 0.2 m over 1.1 m with 6; 0.05 or 0.1
        // over 0.3 with 6 (7 or 6 points, as the range falls).
        assert_eq!(tick_decimals(11.8, 12), 0);
        assert_eq!(tick_decimals(1.1, 6), 1);
        assert_eq!(tick_decimals(0.3, 6), 2);
        assert_eq!(tick_decimals(30.0, 6), 0);
        assert_eq!(tick_label(-1e-17, 1), "0.0");
        assert_eq!(tick_label(-0.25, 2), "-0.25");
    }
}
