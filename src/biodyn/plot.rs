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
    ensure_fonts();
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

/// Registers the embedded DejaVu Sans as plotters' `sans-serif` font (once per process): text
/// in SVG and PNG plots is laid out with it, so no system font is needed.
pub fn ensure_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TTF; a failure would only lose text, never crash.
        let _ = plotters::style::register_font(
            "sans-serif",
            plotters::style::FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// A measured min/mean/max band to draw behind the model curves (the layout of the hand
/// paper's Fig. 6): magnitudes in the unit of the response kind, phases in degrees.
#[derive(Clone, Debug)]
pub struct MeasuredBand {
    /// Frequencies (Hz).
    pub freqs_hz: Vec<f64>,
    /// Pointwise minimum, mean and maximum magnitude.
    pub mag: [Vec<f64>; 3],
    /// Pointwise minimum, mean and maximum phase (deg).
    pub phase_deg: [Vec<f64>; 3],
}

/// A labelled min–max band drawn shaded, with its mean as a line.
pub struct Band<'a> {
    /// Legend label ("measured", "rigid", …): the legend reads "LABEL min-max", "LABEL mean".
    pub label: &'a str,
    /// The pointwise minimum, mean and maximum.
    pub band: &'a MeasuredBand,
    /// RGB of the shading (drawn at 30 % opacity) and of the mean line.
    pub shade: (u8, u8, u8),
    /// RGB of the mean line.
    pub line: (u8, u8, u8),
    /// Unit of the magnitudes (labels the axis when no curve is drawn).
    pub unit: &'a str,
}

/// Draws magnitude (top) and phase (bottom, degrees) of the named curves over a logarithmic
/// frequency axis, with an optional measured min/mean/max band, into an SVG file and a PNG
/// file (either path may be `None`). Both are written atomically.
pub fn plot_comparison(
    svg: Option<&Path>,
    png: Option<&Path>,
    title: &str,
    curves: &[(&str, &FrequencyResponse)],
    band: Option<&MeasuredBand>,
) -> Result<()> {
    let unit = curves.first().map_or("", |c| c.1.kind().unit());
    let bands: Vec<Band<'_>> = band
        .map(|b| Band {
            label: "measured",
            band: b,
            shade: (150, 150, 150),
            line: (0, 0, 0),
            unit,
        })
        .into_iter()
        .collect();
    plot_bands(svg, png, title, curves, &bands)
}

/// [`plot_comparison`] with any number of labelled bands (e.g. the min/mean/max of each
/// variant over a population, beside the measured band) under the curves.
pub fn plot_bands(
    svg: Option<&Path>,
    png: Option<&Path>,
    title: &str,
    curves: &[(&str, &FrequencyResponse)],
    band: &[Band<'_>],
) -> Result<()> {
    ensure_fonts();
    let (w, h) = (1000u32, 800u32);
    if let Some(path) = svg {
        let mut out = String::new();
        {
            let root = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
            draw_comparison(root, title, curves, band).map_err(|message| BiodynError::Plot {
                path: path.to_path_buf(),
                message,
            })?;
        }
        crate::io::write_string_atomic(path, &out)?;
    }
    if let Some(path) = png {
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            draw_comparison(root, title, curves, band).map_err(|message| BiodynError::Plot {
                path: path.to_path_buf(),
                message,
            })?;
        }
        let encoded = encode_png(&rgb, w, h).map_err(|message| BiodynError::Plot {
            path: path.to_path_buf(),
            message,
        })?;
        crate::io::write_atomic(path, |f| f.write_all(&encoded))?;
    }
    Ok(())
}

/// Writes an RGB8 row-major buffer of `w` × `h` pixels as a PNG file (atomically).
pub fn write_png(path: &Path, rgb: &[u8], w: u32, h: u32) -> std::result::Result<(), String> {
    let encoded = encode_png(rgb, w, h)?;
    crate::io::write_atomic(path, |f| f.write_all(&encoded)).map_err(|e| e.to_string())
}

/// Encodes an RGB8 row-major buffer as PNG.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // A plot is mostly flat colour: the best deflate with adaptive filtering makes the
        // file several times smaller than the defaults, at a few ms of encoding.
        enc.set_compression(png::Compression::Best);
        enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
        let mut writer = enc.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn draw_comparison<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    curves: &[(&str, &FrequencyResponse)],
    bands: &[Band<'_>],
) -> std::result::Result<(), String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let nonempty: Vec<_> = curves.iter().filter(|c| !c.1.is_empty()).collect();
    let unit = match nonempty.first() {
        Some(first) => first.1.kind().unit(),
        None => match bands.first() {
            Some(b) => b.unit,
            None => return Err("nothing to plot".into()),
        },
    };
    let (mut f0, mut f1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut mmax, mut pmin, mut pmax) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    let mut take = |f: &[f64], m: &[f64], p: &[f64]| {
        for &x in f {
            f0 = f0.min(x);
            f1 = f1.max(x);
        }
        mmax = m
            .iter()
            .cloned()
            .filter(|v| v.is_finite())
            .fold(mmax, f64::max);
        for &v in p.iter().filter(|v| v.is_finite()) {
            pmin = pmin.min(v);
            pmax = pmax.max(v);
        }
    };
    for (_, r) in &nonempty {
        take(r.freqs_hz(), &r.magnitude(), &r.phase_deg());
    }
    for b in bands {
        take(&b.band.freqs_hz, &b.band.mag[2], &b.band.phase_deg[0]);
        take(&b.band.freqs_hz, &b.band.mag[2], &b.band.phase_deg[2]);
    }
    if !(f0 > 0.0 && f1 > f0) {
        return Err(format!(
            "frequency range {f0}..{f1} Hz cannot be drawn on a log axis"
        ));
    }
    if mmax <= 0.0 {
        mmax = 1.0;
    }
    // Phase axis: the data range rounded out to 30° steps.
    let (p0, p1) = if pmin.is_finite() {
        (
            (pmin / 30.0).floor() * 30.0,
            ((pmax / 30.0).ceil() * 30.0).max((pmin / 30.0).floor() * 30.0 + 30.0),
        )
    } else {
        (-90.0, 90.0)
    };
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(|x| e(&x))?;
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    let mut mag = ChartBuilder::on(&top)
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((f0..f1).log_scale(), 0.0..mmax * 1.08)
        .map_err(|x| e(&x))?;
    mag.configure_mesh()
        .x_desc("frequency [Hz]")
        .y_desc(format!("magnitude [{unit}]"))
        .x_labels(30)
        .x_label_formatter(&log_label)
        .draw()
        .map_err(|x| e(&x))?;
    let mut ph = ChartBuilder::on(&bottom)
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((f0..f1).log_scale(), p0..p1)
        .map_err(|x| e(&x))?;
    ph.configure_mesh()
        .x_desc("frequency [Hz]")
        .y_desc("phase [deg]")
        .x_labels(30)
        .x_label_formatter(&log_label)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(|x| e(&x))?;
    for band in bands {
        let b = band.band;
        let shade = RGBColor(band.shade.0, band.shade.1, band.shade.2);
        let line = RGBColor(band.line.0, band.line.1, band.line.2);
        let fill = |lo: &[f64], hi: &[f64]| -> Vec<(f64, f64)> {
            let mut poly: Vec<(f64, f64)> =
                b.freqs_hz.iter().cloned().zip(hi.iter().cloned()).collect();
            poly.extend(b.freqs_hz.iter().cloned().zip(lo.iter().cloned()).rev());
            poly
        };
        mag.draw_series(std::iter::once(Polygon::new(
            fill(&b.mag[0], &b.mag[2]),
            shade.mix(0.3),
        )))
        .map_err(|x| e(&x))?
        .label(format!("{} min-max", band.label))
        .legend(move |(x, y)| {
            Rectangle::new([(x, y - 5), (x + 20, y + 5)], shade.mix(0.3).filled())
        });
        ph.draw_series(std::iter::once(Polygon::new(
            fill(&b.phase_deg[0], &b.phase_deg[2]),
            shade.mix(0.3),
        )))
        .map_err(|x| e(&x))?;
        mag.draw_series(LineSeries::new(
            b.freqs_hz.iter().cloned().zip(b.mag[1].iter().cloned()),
            line.stroke_width(2),
        ))
        .map_err(|x| e(&x))?
        .label(format!("{} mean", band.label))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line.stroke_width(2)));
        ph.draw_series(LineSeries::new(
            b.freqs_hz
                .iter()
                .cloned()
                .zip(b.phase_deg[1].iter().cloned()),
            line.stroke_width(2),
        ))
        .map_err(|x| e(&x))?;
    }
    // Ten distinguishable colours (black is the measured band's): a population or a
    // truncation study draws more curves than the five primaries.
    let colors = [
        BLUE,
        RED,
        GREEN,
        MAGENTA,
        CYAN,
        RGBColor(255, 140, 0),
        RGBColor(128, 0, 128),
        RGBColor(139, 69, 19),
        RGBColor(0, 128, 128),
        RGBColor(128, 128, 0),
    ];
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
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// Tick labels of a log frequency axis: only 1, 2 and 5 times a power of ten are labelled.
fn log_label(x: &f64) -> String {
    if *x <= 0.0 {
        return String::new();
    }
    let p = 10f64.powf(x.log10().floor());
    let m = x / p;
    if [1.0, 2.0, 5.0].iter().any(|&k| (m - k).abs() < 1e-6) {
        format!("{x:.0}")
    } else {
        String::new()
    }
}
