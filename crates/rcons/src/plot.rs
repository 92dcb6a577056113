//! Figures of `rcons simulate`, drawn with plotters into SVG and PNG.
//!
//! * `trajectories.{svg,png}` — the paper's Fig. 5: the averaged relative
//!   states `E[x_i(k) − x_1(k)]`, one panel per state component, one line per
//!   agent `i = 2..N` (at most [`MAX_AGENT_LINES`] agents, evenly chosen, the
//!   title says so when thinned).
//! * `mean_square.{svg,png}` — `D(k)` on a logarithmic axis with the
//!   batch-means interval as a band and, when computed, the exact `D(k)`;
//!   for a Markov-switching network the steps shaded by the dominant mode
//!   (the mode that most of the runs alive are in at that step, from
//!   `SimulationResult::mode_occupancy`), one light colour per mode.
//!
//! Text uses DejaVu Sans, embedded (assets/, Bitstream Vera licence), so no
//! system font library is needed.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use robust_consensus::simulation::SimulationResult;

/// The most agents drawn in the trajectory figure.
pub const MAX_AGENT_LINES: usize = 30;
/// The most points drawn per line (longer series are thinned evenly).
const MAX_POINTS: usize = 2000;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

pub(crate) fn register() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

pub(crate) type Res = Result<(), String>;

pub(crate) fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws both figures in SVG and PNG into `dir`; returns the files written.
/// `modes` names the modes of a switching network (empty otherwise).
pub fn figures(
    dir: &Path,
    r: &SimulationResult,
    agents: usize,
    n: usize,
    exact: Option<&[f64]>,
    modes: &[String],
) -> Result<Vec<PathBuf>, String> {
    register();
    let mut files = Vec::new();
    for ext in ["svg", "png"] {
        let p = dir.join(format!("trajectories.{ext}"));
        let h = 300 * n as u32 + 80;
        if ext == "svg" {
            trajectories(SVGBackend::new(&p, (1000, h)).into_drawing_area(), r, agents, n)?;
        } else {
            trajectories(
                BitMapBackend::new(&p, (1000, h)).into_drawing_area(),
                r,
                agents,
                n,
            )?;
        }
        files.push(p);
        let p = dir.join(format!("mean_square.{ext}"));
        if ext == "svg" {
            mean_square(
                SVGBackend::new(&p, (1000, 600)).into_drawing_area(),
                r,
                exact,
                modes,
            )?;
        } else {
            mean_square(
                BitMapBackend::new(&p, (1000, 600)).into_drawing_area(),
                r,
                exact,
                modes,
            )?;
        }
        files.push(p);
    }
    Ok(files)
}

fn thin(len: usize) -> usize {
    len.div_ceil(MAX_POINTS).max(1)
}

fn trajectories<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    r: &SimulationResult,
    agents: usize,
    n: usize,
) -> Res
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let shown: Vec<usize> = if agents - 1 <= MAX_AGENT_LINES {
        (1..agents).collect()
    } else {
        (0..MAX_AGENT_LINES)
            .map(|j| 1 + j * (agents - 1) / MAX_AGENT_LINES)
            .collect()
    };
    let title = if shown.len() < agents - 1 {
        format!(
            "Averaged relative states E[xᵢ(k) − x₁(k)] over {} runs ({} of {} agents shown)",
            r.runs,
            shown.len(),
            agents - 1
        )
    } else {
        format!("Averaged relative states E[xᵢ(k) − x₁(k)] over {} runs", r.runs)
    };
    let root = root.titled(&title, ("sans-serif", 22)).map_err(err)?;
    let panels = root.split_evenly((n, 1));
    let steps = &r.recorded_steps;
    let every = thin(steps.len());
    let t_max = *steps.last().unwrap_or(&1) as f64;
    for (c, panel) in panels.iter().enumerate() {
        let value = |ri: usize, i: usize| r.mean_relative[(ri * agents + i) * n + c];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for ri in 0..steps.len() {
            for &i in &shown {
                let v = value(ri, i);
                if v.is_finite() {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            (lo, hi) = (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.05).max(1e-12);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_max.max(1.0), (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("step k")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_desc(format!("component {}", c + 1))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(err)?;
        for (li, &i) in shown.iter().enumerate() {
            let color = Palette99::pick(li).to_rgba();
            let pts = (0..steps.len())
                .step_by(every)
                .map(|ri| (steps[ri] as f64, value(ri, i)))
                .filter(|p| p.1.is_finite());
            let s = chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?;
            if c == 0 && shown.len() <= 12 {
                s.label(format!("agent {}", i + 1))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            }
        }
        if c == 0 && shown.len() <= 12 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

/// The steps `[k₀, k₁)` of each stretch with one dominant mode (the
/// largest occupancy, the first on a tie), in step order.
fn dominant_stretches(occupancy: &[Vec<f64>]) -> Vec<(usize, usize, usize)> {
    let dominant = |o: &[f64]| {
        let mut best: Option<usize> = None;
        for (s, &v) in o.iter().enumerate() {
            if v > best.map_or(0.0, |b| o[b]) {
                best = Some(s);
            }
        }
        best
    };
    let mut out: Vec<(usize, usize, usize)> = Vec::new();
    for (k, o) in occupancy.iter().enumerate() {
        let Some(s) = dominant(o) else { continue };
        match out.last_mut() {
            Some(last) if last.2 == s && last.1 == k => last.1 = k + 1,
            _ => out.push((k, k + 1, s)),
        }
    }
    out
}

/// Light colours of the modes' shading, in mode order (cycled).
const MODE_COLORS: [RGBColor; 4] = [
    RGBColor(255, 236, 179),
    RGBColor(200, 230, 201),
    RGBColor(225, 190, 231),
    RGBColor(255, 205, 210),
];

fn mean_square<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    r: &SimulationResult,
    exact: Option<&[f64]>,
    modes: &[String],
) -> Res
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let len = r.steps + 1;
    let every = thin(len);
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let mut vals: Vec<f64> = r.mean_square.iter().copied().filter(|&v| positive(v)).collect();
    vals.extend(
        r.interval
            .iter()
            .flat_map(|b| b.iter().copied())
            .filter(|&v| positive(v)),
    );
    if let Some(e) = exact {
        vals.extend(e.iter().copied().filter(|&v| positive(v)));
    }
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().copied().fold(0.0, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > 0.0 {
        (lo / 2.0, hi * 2.0)
    } else {
        (1e-3, 1.0)
    };
    let title = format!("Mean-square disagreement D(k), {} runs", r.runs);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..(r.steps.max(1) as f64), (lo..hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("step k")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc("D(k) = E Σᵢ ‖xᵢ(k) − average‖²")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    // A switching network: each step `[k, k + 1)` shaded by the mode most
    // of the runs alive are in, one legend entry per mode that dominates.
    if modes.len() >= 2 && r.mode_occupancy.len() == len {
        let stretches = dominant_stretches(&r.mode_occupancy);
        for (s, name) in modes.iter().enumerate() {
            let color = MODE_COLORS[s % MODE_COLORS.len()];
            let mine: Vec<(usize, usize)> = stretches
                .iter()
                .filter(|t| t.2 == s)
                .map(|t| (t.0, t.1))
                .collect();
            if mine.is_empty() {
                continue;
            }
            let right = r.steps.max(1) as f64;
            chart
                .draw_series(mine.into_iter().map(|(k0, k1)| {
                    Rectangle::new([(k0 as f64, lo), ((k1 as f64).min(right), hi)], color.filled())
                }))
                .map_err(err)?
                .label(format!("most runs in mode {name}"))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.filled()));
        }
    }
    let band_color = RGBColor(70, 130, 180);
    let upper: Vec<(f64, f64)> = (0..len)
        .step_by(every)
        .filter(|&k| positive(r.interval[k][1]))
        .map(|k| (k as f64, r.interval[k][1]))
        .collect();
    let lower: Vec<(f64, f64)> = (0..len)
        .step_by(every)
        .filter(|&k| positive(r.interval[k][1]))
        .map(|k| (k as f64, r.interval[k][0].max(lo)))
        .collect();
    if !upper.is_empty() {
        let mut poly = upper.clone();
        poly.extend(lower.iter().rev());
        chart
            .draw_series(std::iter::once(Polygon::new(poly, band_color.mix(0.25).filled())))
            .map_err(err)?
            .label("95 % batch-means interval")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], band_color.mix(0.25).filled())
            });
    }
    let pts = (0..len)
        .step_by(every)
        .filter(|&k| positive(r.mean_square[k]))
        .map(|k| (k as f64, r.mean_square[k]));
    chart
        .draw_series(LineSeries::new(pts, band_color.stroke_width(2)))
        .map_err(err)?
        .label("Monte Carlo mean")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], band_color.stroke_width(2)));
    if let Some(e) = exact {
        let pts = (0..e.len())
            .step_by(every)
            .filter(|&k| positive(e[k]))
            .map(|k| (k as f64, e[k]));
        chart
            .draw_series(DashedLineSeries::new(pts, 8, 5, BLACK.stroke_width(2)))
            .map_err(err)?
            .label("exact (second-moment recursion)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::dominant_stretches;

    #[test]
    fn the_steps_are_cut_into_stretches_of_one_dominant_mode() {
        let occupancy = [
            vec![0.9, 0.1],
            vec![0.6, 0.4],
            vec![0.4, 0.6],
            vec![0.5, 0.5], // a tie: the first mode
            vec![0.0, 0.0], // no run alive: no shading
            vec![0.2, 0.8],
        ];
        let occupancy: Vec<Vec<f64>> = occupancy.to_vec();
        assert_eq!(
            dominant_stretches(&occupancy),
            [(0, 2, 0), (2, 3, 1), (3, 4, 0), (5, 6, 1)]
        );
    }
}
