//! SVG plots of frequency responses (magnitude and phase over frequency), e.g. measured data
//! against a fitted model. Written atomically.

use super::response::FrequencyResponse;
use super::{BiodynError, Result};
use plotters::prelude::*;
use std::path::Path;

/// Draws magnitude (top, in the unit of the kind) and phase (bottom, degrees) of each named
/// curve over frequency (Hz) into an SVG file at `path`.
pub fn plot_responses_svg(
    path: &Path,
    title: &str,
    curves: &[(&str, &FrequencyResponse)],
) -> Result<()> {
    let svg = render_svg(title, curves).map_err(|message| BiodynError::Plot {
        path: path.to_path_buf(),
        message,
    })?;
    crate::io::write_string_atomic(path, &svg)?;
    Ok(())
}

fn render_svg(
    title: &str,
    curves: &[(&str, &FrequencyResponse)],
) -> std::result::Result<String, String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let nonempty: Vec<_> = curves.iter().filter(|c| !c.1.is_empty()).collect();
    let first = nonempty.first().ok_or("nothing to plot")?;
    let unit = first.1.kind().unit();
    let (mut f0, mut f1, mut mmax) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for (_, r) in &nonempty {
        f0 = f0.min(r.freqs_hz()[0]);
        f1 = f1.max(*r.freqs_hz().last().unwrap_or(&f0));
        mmax = mmax.max(r.magnitude().iter().cloned().fold(0.0, f64::max));
    }
    if f1 <= f0 {
        f1 = f0 + 1.0;
    }
    if mmax <= 0.0 {
        mmax = 1.0;
    }
    let colors = [BLUE, RED, BLACK, GREEN, MAGENTA, CYAN];
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(|x| e(&x))?;
        let (top, bottom) = root.split_vertically(360);
        let mut mag = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(f0..f1, 0.0..mmax * 1.05)
            .map_err(|x| e(&x))?;
        mag.configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc(format!("magnitude [{unit}]"))
            .draw()
            .map_err(|x| e(&x))?;
        let mut ph = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(f0..f1, -180.0..180.0)
            .map_err(|x| e(&x))?;
        ph.configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc("phase [deg]")
            .draw()
            .map_err(|x| e(&x))?;
        for (i, (name, r)) in nonempty.iter().enumerate() {
            let c = colors[i % colors.len()];
            let f = r.freqs_hz();
            mag.draw_series(LineSeries::new(
                f.iter().cloned().zip(r.magnitude()),
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            ph.draw_series(LineSeries::new(
                f.iter().cloned().zip(r.phase_deg()),
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?;
        }
        mag.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(out)
}
