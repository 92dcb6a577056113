//! Figures of `rcons sweep` (and `rcons merge`), drawn when a folder holds
//! the whole sweep, in SVG and PNG:
//!
//! * one axis: `sweep.{svg,png}`, three panels against the axis — the exact
//!   spectral radius ρ with the line ρ = 1; the exact critical variance
//!   `s*·σ²_max` beside the theorem's certified `σ²_max` and the scenario's
//!   `σ²_max`; the theorem's left-hand side against its bound `1/M(A)²`;
//! * two axes: `stability_map.{svg,png}`, a heat map of ρ over the grid
//!   (first axis across, second up; blue stable, red unstable, white at
//!   ρ = 1) with the exact boundary ρ = 1 and two theorem boundaries drawn
//!   over it: where the theorem certifies this very K (`LHS = δ̆²`, solid)
//!   and where its condition holds for some K (`LHS = 1/M(A)²`, dashed);
//!   marching squares on the grid values, linear interpolation. The gap
//!   between the black and the solid green line is the theorem's
//!   conservatism for the design;
//! * three or more axes: no figure (the summary says so).
//!
//! A `protocol.gain` axis (words: `"mare"`, `"exact-optimal"`) is not drawn
//! as a coordinate: the figure of the other one or two axes gets one curve,
//! or one exact boundary ρ = 1, per gain (the MARE gain's in black, the
//! exact-optimal gain's in magenta), the heat map showing the first gain's
//! ρ, and the theorem's lines those of the MARE gain (the theorems certify
//! no other gain). So `channel.variance × protocol.alpha × protocol.gain`
//! draws the exact boundary of the optimal design beside the MARE design's
//! and the theorem's.
//!
//! An axis whose values are log-spaced is drawn as `log10(value)`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::plot::{Res, err, register};

/// What was drawn.
pub struct Figures {
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Why a figure was not drawn.
    pub note: Option<String>,
}

/// Numeric columns of the rows: "" and text are NaN, booleans 0/1; the
/// cells as written beside them (for word axes).
#[derive(Clone)]
pub struct Columns {
    names: Vec<String>,
    values: Vec<Vec<f64>>,
    cells: Vec<Vec<String>>,
}

impl Columns {
    /// Parses the rows under their header.
    pub fn parse(header: &str, rows: &BTreeMap<usize, String>) -> Self {
        let names: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut values = vec![Vec::with_capacity(rows.len()); names.len()];
        let mut cells = vec![Vec::with_capacity(rows.len()); names.len()];
        for row in rows.values() {
            for (k, f) in row.split(',').enumerate().take(names.len()) {
                values[k].push(match f {
                    "true" => 1.0,
                    "false" => 0.0,
                    _ => f.parse().unwrap_or(f64::NAN),
                });
                cells[k].push(f.to_string());
            }
        }
        Columns { names, values, cells }
    }

    fn get(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(&self.values[i])
    }

    /// The distinct words of a column of words (a `protocol.gain` axis), in
    /// order of appearance; empty for a numeric column.
    fn words(&self, name: &str) -> Vec<String> {
        let Some(i) = self.names.iter().position(|n| n == name) else {
            return Vec::new();
        };
        let mut out: Vec<String> = Vec::new();
        for (v, c) in self.values[i].iter().zip(&self.cells[i]) {
            if !v.is_nan() || c.is_empty() {
                return Vec::new();
            }
            if !out.contains(c) {
                out.push(c.clone());
            }
        }
        out
    }

    /// The rows whose column `name` holds `word`.
    fn subset(&self, name: &str, word: &str) -> Columns {
        let i = self.names.iter().position(|n| n == name).unwrap_or(0);
        let keep: Vec<bool> = self.cells[i].iter().map(|c| c == word).collect();
        let pick = |col: &Vec<f64>| col.iter().zip(&keep).filter(|p| *p.1).map(|p| *p.0).collect();
        let pick_cells = |col: &Vec<String>| {
            col.iter()
                .zip(&keep)
                .filter(|p| *p.1)
                .map(|p| p.0.clone())
                .collect()
        };
        Columns {
            names: self.names.clone(),
            values: self.values.iter().map(pick).collect(),
            cells: self.cells.iter().map(pick_cells).collect(),
        }
    }
}

/// The rows split by the words of a word axis (one group without one).
type Groups = Vec<(String, Columns)>;

/// Points where the exact analysis says stable, and all points.
pub fn stable_count(c: &Columns) -> (Option<usize>, usize) {
    let stable = c.get("mean_square_stable").and_then(|v| {
        let known = v.iter().filter(|x| !x.is_nan()).count();
        (known > 0).then(|| v.iter().filter(|&&x| x == 1.0).count())
    });
    (stable, c.values.first().map_or(0, Vec::len))
}

fn log_spaced(v: &[f64]) -> bool {
    if v.len() < 3 || v.iter().any(|&x| x <= 0.0) {
        return false;
    }
    let r = v[1] / v[0];
    let d = v[1] - v[0];
    let ratios = v.windows(2).all(|w| ((w[1] / w[0]) / r - 1.0).abs() < 1e-9);
    let linear = v.windows(2).all(|w| ((w[1] - w[0]) / d - 1.0).abs() < 1e-9);
    ratios && !linear && (r - 1.0).abs() > 1e-12
}

/// Axis values as drawn, and the label.
fn coordinate(name: &str, values: &[f64]) -> (Vec<f64>, String) {
    if log_spaced(values) {
        (
            values.iter().map(|v| v.log10()).collect(),
            format!("log10({name})"),
        )
    } else {
        (values.to_vec(), name.to_string())
    }
}

fn range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return None;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * hi.abs().max(1.0));
    Some((lo - pad, hi + pad))
}

/// Draws the figures of a whole sweep into `dir`.
pub fn figures(dir: &Path, axes: &[(String, Vec<f64>)], c: &Columns) -> Result<Figures, String> {
    register();
    let mut files = Vec::new();
    let words: Vec<(usize, Vec<String>)> = axes
        .iter()
        .enumerate()
        .map(|(i, (name, _))| (i, c.words(name)))
        .filter(|(_, w)| !w.is_empty())
        .collect();
    let groups: Groups = match words.as_slice() {
        [] => vec![(String::new(), c.clone())],
        [(i, w)] => w
            .iter()
            .map(|word| (word.clone(), c.subset(&axes[*i].0, word)))
            .collect(),
        _ => {
            return Ok(Figures {
                files,
                note: Some("more than one axis of words: no figure (see results.csv)".into()),
            });
        }
    };
    let numeric: Vec<&(String, Vec<f64>)> = axes
        .iter()
        .enumerate()
        .filter(|(i, _)| !words.iter().any(|(j, _)| j == i))
        .map(|(_, a)| a)
        .collect();
    match numeric.as_slice() {
        [(name, values)] => {
            let (x, label) = coordinate(name, values);
            for ext in ["svg", "png"] {
                let p = dir.join(format!("sweep.{ext}"));
                if ext == "svg" {
                    one_axis(
                        SVGBackend::new(&p, (1000, 1100)).into_drawing_area(),
                        &x,
                        &label,
                        &groups,
                    )?;
                } else {
                    one_axis(
                        BitMapBackend::new(&p, (1000, 1100)).into_drawing_area(),
                        &x,
                        &label,
                        &groups,
                    )?;
                }
                files.push(p);
            }
            Ok(Figures { files, note: None })
        }
        [(n1, v1), (n2, v2)] => {
            let rho = c.get("spectral_radius").unwrap_or(&[]);
            if rho.iter().all(|v| !v.is_finite()) {
                return Ok(Figures {
                    files,
                    note: Some("no exact spectral radius in the results (sweep.exact = false or skipped): no stability map".into()),
                });
            }
            let (x, lx) = coordinate(n1, v1);
            let (y, ly) = coordinate(n2, v2);
            for ext in ["svg", "png"] {
                let p = dir.join(format!("stability_map.{ext}"));
                if ext == "svg" {
                    map(
                        SVGBackend::new(&p, (1100, 850)).into_drawing_area(),
                        (&x, &lx),
                        (&y, &ly),
                        &groups,
                    )?;
                } else {
                    map(
                        BitMapBackend::new(&p, (1100, 850)).into_drawing_area(),
                        (&x, &lx),
                        (&y, &ly),
                        &groups,
                    )?;
                }
                files.push(p);
            }
            Ok(Figures { files, note: None })
        }
        _ => Ok(Figures {
            files,
            note: Some(format!(
                "{} axes: no figure is drawn beyond two axes (see results.csv)",
                axes.len()
            )),
        }),
    }
}

/// The colour of the `g`-th gain's curves and boundaries.
fn group_color(g: usize, first: RGBColor) -> RGBColor {
    match g {
        0 => first,
        1 => RGBColor(200, 0, 160),
        _ => RGBColor(140, 86, 75),
    }
}

/// A label with its gain, where the figure has several.
fn with_word(label: &str, word: &str) -> String {
    if word.is_empty() {
        label.to_string()
    } else {
        format!("{label} (gain {word})")
    }
}

/// The group the theorem's lines come from: the MARE gain's, or the only one.
fn theorem_group(groups: &Groups) -> &Columns {
    groups
        .iter()
        .find(|(w, _)| w == "mare")
        .map_or(&groups[0].1, |g| &g.1)
}

type Series<'a> = (&'a str, Option<&'a [f64]>, RGBColor, bool);

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    x: &[f64],
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    reference: Option<(f64, &str)>,
) -> Res
where
    DB::ErrorType: 'static,
{
    let (x0, x1) = range(x.iter().copied()).unwrap_or((0.0, 1.0));
    let ys = series
        .iter()
        .filter_map(|s| s.1)
        .flat_map(|v| v.iter().copied())
        .chain(reference.map(|r| r.0));
    let (y0, y1) = range(ys).unwrap_or((0.0, 1.0));
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    if let Some((level, label)) = reference {
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, level), (x1, level)],
                8,
                5,
                BLACK.stroke_width(1),
            ))
            .map_err(err)?
            .label(label)
            .legend(|(a, b)| PathElement::new(vec![(a, b), (a + 20, b)], BLACK.stroke_width(1)));
    }
    for &(label, values, color, markers) in series {
        let Some(v) = values else { continue };
        if v.iter().all(|y| !y.is_finite()) {
            continue;
        }
        let pts: Vec<(f64, f64)> = x
            .iter()
            .copied()
            .zip(v.iter().copied())
            .filter(|p| p.1.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(err)?
            .label(label)
            .legend(move |(a, b)| PathElement::new(vec![(a, b), (a + 20, b)], color.stroke_width(2)));
        if markers {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)
}

fn one_axis<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, x: &[f64], xlabel: &str, groups: &Groups) -> Res
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            &format!("Sweep over {xlabel}: exact analysis and the paper's theorem"),
            ("sans-serif", 22),
        )
        .map_err(err)?;
    let panels = root.split_evenly((3, 1));
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    let green = RGBColor(44, 160, 44);
    let c = theorem_group(groups);
    let delta2: Option<Vec<f64>> = c.get("delta").map(|d| d.iter().map(|v| v * v).collect());
    let rho_labels: Vec<String> = groups
        .iter()
        .map(|(w, _)| with_word("exact ρ of the second-moment operator", w))
        .collect();
    let rho: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(g, (_, cg))| {
            (
                rho_labels[g].as_str(),
                cg.get("spectral_radius"),
                group_color(g, blue),
                true,
            )
        })
        .collect();
    panel(
        &panels[0],
        x,
        xlabel,
        "spectral radius ρ",
        &rho,
        Some((1.0, "ρ = 1 (mean-square stability boundary)")),
    )?;
    let crit_labels: Vec<String> = groups
        .iter()
        .map(|(w, _)| with_word("exact critical s*·σ²_max", w))
        .collect();
    let mut variance: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(g, (_, cg))| {
            (
                crit_labels[g].as_str(),
                cg.get("critical_sigma2_max"),
                group_color(g, blue),
                true,
            )
        })
        .collect();
    variance.push((
        "theorem: certified σ²_max",
        c.get("certified_sigma2_max"),
        orange,
        true,
    ));
    variance.push(("scenario σ²_max", c.get("sigma2_max"), green, false));
    panel(&panels[1], x, xlabel, "channel variance", &variance, None)?;
    panel(
        &panels[2],
        x,
        xlabel,
        "theorem condition",
        &[
            ("LHS (max over the spectrum)", c.get("lhs"), orange, true),
            (
                "bound 1/M(A)²: the condition holds below",
                c.get("rhs"),
                BLACK,
                false,
            ),
            (
                "δ̆²: this K is certified below",
                delta2.as_deref(),
                RGBColor(148, 103, 189),
                false,
            ),
        ],
        None,
    )?;
    root.present().map_err(err)
}

/// Diverging colour: blue below 1, white at 1, red above, over `1 ± span`.
fn color(rho: f64, span: f64) -> RGBColor {
    if !rho.is_finite() {
        return RGBColor(160, 160, 160);
    }
    let t = ((rho - 1.0) / span).clamp(-1.0, 1.0);
    let (end, w) = if t < 0.0 {
        ((33.0, 102.0, 172.0), -t)
    } else {
        ((178.0, 24.0, 43.0), t)
    };
    let mix = |a: f64, b: f64| (a + (b - a) * w).round() as u8;
    RGBColor(mix(247.0, end.0), mix(247.0, end.1), mix(247.0, end.2))
}

/// Cell edges around grid coordinates (midpoints, half a spacing outside).
fn edges(v: &[f64]) -> Vec<f64> {
    if v.len() == 1 {
        return vec![v[0] - 0.5, v[0] + 0.5];
    }
    let mut e = vec![v[0] - (v[1] - v[0]) / 2.0];
    e.extend(v.windows(2).map(|w| (w[0] + w[1]) / 2.0));
    e.push(v[v.len() - 1] + (v[v.len() - 1] - v[v.len() - 2]) / 2.0);
    e
}

/// Segments of the zero level of `g` on the grid `x × y` (`g[i·ny + j]`).
fn contour(x: &[f64], y: &[f64], g: &[f64]) -> Vec<[(f64, f64); 2]> {
    let ny = y.len();
    let mut out = Vec::new();
    for i in 0..x.len().saturating_sub(1) {
        for j in 0..ny.saturating_sub(1) {
            let corner = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v: Vec<f64> = corner.iter().map(|&(a, b)| g[a * ny + b]).collect();
            if v.iter().any(|t| !t.is_finite()) {
                continue;
            }
            let at = |k: usize| (x[corner[k].0], y[corner[k].1]);
            let mut cross = [None; 4];
            for (e, slot) in cross.iter_mut().enumerate() {
                let (a, b) = (e, (e + 1) % 4);
                if (v[a] < 0.0) != (v[b] < 0.0) {
                    let t = v[a] / (v[a] - v[b]);
                    let (pa, pb) = (at(a), at(b));
                    *slot = Some((pa.0 + t * (pb.0 - pa.0), pa.1 + t * (pb.1 - pa.1)));
                }
            }
            let found: Vec<(usize, (f64, f64))> = cross
                .iter()
                .enumerate()
                .filter_map(|(e, p)| p.map(|p| (e, p)))
                .collect();
            match found.len() {
                2 => out.push([found[0].1, found[1].1]),
                4 => {
                    let centre = v.iter().sum::<f64>() / 4.0;
                    let p = |e: usize| cross[e].expect("four crossings");
                    if (centre < 0.0) == (v[0] < 0.0) {
                        out.push([p(0), p(1)]);
                        out.push([p(2), p(3)]);
                    } else {
                        out.push([p(3), p(0)]);
                        out.push([p(1), p(2)]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

fn map<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    (x, xlabel): (&[f64], &str),
    (y, ylabel): (&[f64], &str),
    groups: &Groups,
) -> Res
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "Stability map: exact spectral radius ρ, exact and theorem boundaries",
            ("sans-serif", 22),
        )
        .map_err(err)?;
    let (main, bar) = root.split_horizontally(960);
    let ny = y.len();
    let rho = groups[0].1.get("spectral_radius").unwrap_or(&[]);
    let span = rho
        .iter()
        .filter(|v| v.is_finite())
        .fold(1e-3f64, |s, &v| s.max((v - 1.0).abs()))
        .min(1.0);
    let (ex, ey) = (edges(x), edges(y));
    let mut chart = ChartBuilder::on(&main)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(ex[0]..ex[ex.len() - 1], ey[0]..ey[ey.len() - 1])
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    chart
        .draw_series((0..x.len()).flat_map(|i| {
            let (ex, ey) = (&ex, &ey);
            (0..ny).map(move |j| {
                let v = rho.get(i * ny + j).copied().unwrap_or(f64::NAN);
                Rectangle::new([(ex[i], ey[j]), (ex[i + 1], ey[j + 1])], color(v, span).filled())
            })
        }))
        .map_err(err)?;
    for (g, (word, cg)) in groups.iter().enumerate() {
        let exact: Vec<f64> = cg
            .get("spectral_radius")
            .unwrap_or(&[])
            .iter()
            .map(|r| r - 1.0)
            .collect();
        let segments = contour(x, y, &exact);
        let colour = group_color(g, BLACK);
        chart
            .draw_series(
                segments
                    .iter()
                    .map(|s| PathElement::new(s.to_vec(), colour.stroke_width(3))),
            )
            .map_err(err)?
            .label(with_word("exact boundary ρ = 1", word))
            .legend(move |(a, b)| PathElement::new(vec![(a, b), (a + 20, b)], colour.stroke_width(3)));
    }
    let c = theorem_group(groups);
    if let (Some(lhs), Some(rhs), Some(delta)) = (c.get("lhs"), c.get("rhs"), c.get("delta")) {
        let green = RGBColor(0, 140, 60);
        let certified: Vec<f64> = lhs.iter().zip(delta).map(|(l, d)| l / (d * d) - 1.0).collect();
        if certified.iter().any(|v| v.is_finite()) {
            let seg = contour(x, y, &certified);
            chart
                .draw_series(
                    seg.iter()
                        .map(|s| PathElement::new(s.to_vec(), green.stroke_width(3))),
                )
                .map_err(err)?
                .label("theorem certifies this K: LHS = δ̆² (certified inside)")
                .legend(move |(a, b)| PathElement::new(vec![(a, b), (a + 20, b)], green.stroke_width(3)));
        }
        let holds: Vec<f64> = lhs.iter().zip(rhs).map(|(l, r)| l / r - 1.0).collect();
        if holds.iter().any(|v| v.is_finite()) {
            let seg = contour(x, y, &holds);
            chart
                .draw_series(
                    seg.iter()
                        .map(|s| DashedPathElement::new(s.to_vec(), 6, 4, green.stroke_width(2))),
                )
                .map_err(err)?
                .label("theorem's condition: LHS = 1/M(A)² (some K exists on the low-LHS side)")
                .legend(move |(a, b)| {
                    DashedPathElement::new(vec![(a, b), (a + 20, b)], 4, 3, green.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(15)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(60)
        .caption("ρ", ("sans-serif", 18))
        .build_cartesian_2d(0.0..1.0, (1.0 - span)..(1.0 + span))
        .map_err(err)?;
    cb.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    let steps = 100;
    cb.draw_series((0..steps).map(|k| {
        let a = 1.0 - span + 2.0 * span * k as f64 / steps as f64;
        let b = 1.0 - span + 2.0 * span * (k + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, a), (1.0, b)], color((a + b) / 2.0, span).filled())
    }))
    .map_err(err)?;
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_of_a_plane_is_its_zero_line() {
        // g = x + y − 1 on a 5 × 5 grid: the segments lie on x + y = 1.
        let v: Vec<f64> = (0..5).map(|i| i as f64 * 0.25).collect();
        let g: Vec<f64> = v
            .iter()
            .flat_map(|&x| v.iter().map(move |&y| x + y - 1.0))
            .collect();
        let segs = contour(&v, &v, &g);
        assert!(!segs.is_empty());
        for s in segs {
            for (x, y) in s {
                assert!((x + y - 1.0).abs() < 1e-12, "({x}, {y})");
            }
        }
    }

    #[test]
    fn log_spacing_is_recognised() {
        assert!(log_spaced(&[1e-3, 1e-2, 1e-1, 1.0]));
        assert!(!log_spaced(&[0.0, 1.0, 2.0]));
        assert!(!log_spaced(&[1.0, 2.0, 3.0]));
    }
}
