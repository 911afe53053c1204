//! SVG plots of frequency responses (magnitude and phase over frequency), e.g. measured data
//! against a fitted model. Written atomically.

use super::response::{FrequencyResponse, phase_deg_of};
use super::{BiodynError, Result, c64};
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

/// One curve of [`plot_complex_svg`]: name, frequencies (Hz), complex values.
pub type ComplexCurve<'a> = (&'a str, &'a [f64], &'a [c64]);

/// Draws magnitude (in `unit`) and phase (degrees) of complex curves over frequency (Hz) into
/// an SVG file at `path` — the same layout as [`plot_responses_svg`] for any quantity (e.g. a
/// receptance or mobility of the multibody solver).
pub fn plot_complex_svg(
    path: &Path,
    title: &str,
    unit: &str,
    curves: &[ComplexCurve<'_>],
) -> Result<()> {
    let svg = render(title, unit, curves).map_err(|message| BiodynError::Plot {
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
    let unit = curves
        .iter()
        .find(|c| !c.1.is_empty())
        .ok_or("nothing to plot")?
        .1
        .kind()
        .unit();
    let c: Vec<ComplexCurve<'_>> = curves
        .iter()
        .map(|(n, r)| (*n, r.freqs_hz(), r.values()))
        .collect();
    render(title, unit, &c)
}

fn render(
    title: &str,
    unit: &str,
    curves: &[ComplexCurve<'_>],
) -> std::result::Result<String, String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let nonempty: Vec<_> = curves.iter().filter(|c| !c.1.is_empty()).collect();
    if nonempty.is_empty() {
        return Err("nothing to plot".into());
    }
    let mag = |v: &[c64]| v.iter().map(|x| x.norm()).collect::<Vec<f64>>();
    let (mut f0, mut f1, mut mmax) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for (_, f, v) in &nonempty {
        f0 = f0.min(f[0]);
        f1 = f1.max(*f.last().unwrap_or(&f0));
        mmax = mmax.max(mag(v).iter().cloned().fold(0.0, f64::max));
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
        let mut magc = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(f0..f1, 0.0..mmax * 1.05)
            .map_err(|x| e(&x))?;
        magc.configure_mesh()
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
        for (i, (name, f, v)) in nonempty.iter().enumerate() {
            let c = colors[i % colors.len()];
            magc.draw_series(LineSeries::new(
                f.iter().cloned().zip(mag(v)),
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            ph.draw_series(LineSeries::new(
                f.iter().cloned().zip(v.iter().map(|x| phase_deg_of(*x))),
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?;
        }
        magc.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(out)
}
