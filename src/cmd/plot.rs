//! Plots of evaluation results, written as SVG with `plotters`.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

/// One range measurement: mode, distance, bit error rate, detection rate, time to first id.
pub type RangePoint = (String, f64, f64, f64, Option<f64>);

/// Writes the range plot: bit error rate (%), detection rate (%) and time to first
/// identification (s) against distance, one line per mode.
pub fn range_plot(path: &Path, rows: &[RangePoint], seconds: f64) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, 3));
    let dmin = rows.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
    let dmax = rows.iter().map(|r| r.1).fold(f64::NEG_INFINITY, f64::max);
    let (dmin, dmax) = if dmin.is_finite() {
        (dmin, dmax.max(dmin + 1.0))
    } else {
        (0.0, 1.0)
    };
    let mut modes: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    modes.sort();
    modes.dedup();
    let colors = [
        RGBColor(200, 60, 40),
        RGBColor(30, 100, 200),
        RGBColor(40, 160, 60),
    ];
    type Getter = fn(&RangePoint) -> Option<f64>;
    let series: [(&str, f64, Getter); 3] = [
        ("bit error rate (%)", 50.0, |r| {
            r.2.is_finite().then_some(100.0 * r.2)
        }),
        ("detection rate (%)", 105.0, |r| Some(100.0 * r.3)),
        ("time to first identification (s)", seconds, |r| r.4),
    ];
    for (panel, (title, ymax, get)) in panels.iter().zip(series) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(dmin..dmax, 0.0..ymax)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("distance (m)")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        for (k, m) in modes.iter().enumerate() {
            let c = colors[k % colors.len()];
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.0 == *m)
                .filter_map(|r| get(r).map(|y| (r.1, y.min(ymax))))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(|e| err(&e))?
                .label(*m)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| err(&e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
