//! PNG line plots for `vibrosim sweep` and `ground-station report`. Text needs a TrueType
//! font: the first of a few common system fonts (or `VIBROBOT_FONT`) is used; without one
//! the curves are drawn without labels.

use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A plot that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {}: {reason}", path.display())]
pub struct PlotError {
    pub path: PathBuf,
    /// What the drawing library said (its error type is generic over the backend).
    pub reason: String,
}

fn failed(out: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError {
        path: out.to_owned(),
        reason: e.to_string(),
    }
}

const FONT_CANDIDATES: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a font under "sans-serif" (once); false when none could be loaded.
fn register_font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(load_font)
}

fn load_font() -> bool {
    let from_env = std::env::var("VIBROBOT_FONT").ok();
    let candidates = from_env.iter().map(String::as_str).chain(FONT_CANDIDATES);
    for path in candidates {
        if let Ok(bytes) = std::fs::read(path) {
            // The registry wants 'static bytes; this runs once per process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

/// Draws `points` as one curve with axis titles into `out`.
pub fn line_plot(
    out: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    points: &[(f64, f64)],
) -> Result<(), PlotError> {
    let fail = failed(out);
    let has_font = register_font();
    if !has_font {
        eprintln!("warning: no TrueType font found (set VIBROBOT_FONT); plotting without labels");
    }
    let (x_min, x_max) = bounds(points.iter().map(|p| p.0));
    let (y_min, y_max) = bounds(points.iter().map(|p| p.1));
    let root = BitMapBackend::new(out, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(20);
    if has_font {
        builder
            .caption(title, ("sans-serif", 26))
            .x_label_area_size(50)
            .y_label_area_size(80);
    }
    let mut chart = builder
        .build_cartesian_2d(x_min..x_max, y_min..y_max)
        .map_err(|e| fail(&e))?;
    let mut mesh = chart.configure_mesh();
    if has_font {
        mesh.x_desc(x_label).y_desc(y_label);
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| fail(&e))?;
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

/// Range of the values with a little headroom; never empty.
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(hi.abs().max(1e-9) * 1e-3);
    (lo - pad, hi + pad)
}

/// One panel of a multi-panel plot.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    pub y_label: &'a str,
    pub points: &'a [(f64, f64)],
}

/// Panels stacked vertically over a shared x axis, into `out`.
pub fn stacked_plot(
    out: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel<'_>],
) -> Result<(), PlotError> {
    let fail = failed(out);
    let has_font = register_font();
    let height = 80 + 260 * panels.len().max(1) as u32;
    let root = BitMapBackend::new(out, (1000, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let root = if has_font {
        root.titled(title, ("sans-serif", 26))
            .map_err(|e| fail(&e))?
    } else {
        root
    };
    let areas = root.split_evenly((panels.len().max(1), 1));
    let (x_min, x_max) = bounds(panels.iter().flat_map(|p| p.points.iter().map(|q| q.0)));
    for (area, panel) in areas.iter().zip(panels) {
        let (y_min, y_max) = bounds(panel.points.iter().map(|p| p.1));
        let mut builder = ChartBuilder::on(area);
        builder.margin(15);
        if has_font {
            builder.x_label_area_size(40).y_label_area_size(80);
        }
        let mut chart = builder
            .build_cartesian_2d(x_min..x_max, y_min..y_max)
            .map_err(|e| fail(&e))?;
        let mut mesh = chart.configure_mesh();
        if has_font {
            mesh.x_desc(x_label).y_desc(panel.y_label);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| fail(&e))?;
        chart
            .draw_series(LineSeries::new(
                panel.points.iter().copied(),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}
