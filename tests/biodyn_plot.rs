//! The comparison plot: valid SVG and PNG, text rendered from the embedded font.

use modalflex::biodyn::plot::{MeasuredBand, plot_comparison};
use modalflex::biodyn::{FrequencyResponse, ResponseKind, c64};

fn z(f: &[f64], m: f64, k: f64, c: f64) -> FrequencyResponse {
    let v = f
        .iter()
        .map(|&f| {
            let w = 2.0 * std::f64::consts::PI * f;
            c64::new(c, w * m - k / w)
        })
        .collect();
    FrequencyResponse::new(ResponseKind::Impedance, f.to_vec(), v).unwrap()
}

#[test]
fn comparison_plot_writes_valid_svg_and_png() {
    let f: Vec<f64> = (10..=500).map(|x| x as f64).collect();
    let (a, b) = (z(&f, 0.02, 2000.0, 3.0), z(&f, 0.025, 2500.0, 4.0));
    let mean: Vec<f64> = a
        .magnitude()
        .iter()
        .zip(b.magnitude())
        .map(|(x, y)| 0.5 * (x + y))
        .collect();
    let pm: Vec<f64> = a.phase_deg();
    let band = MeasuredBand {
        freqs_hz: f.clone(),
        mag: [
            mean.iter().map(|m| 0.8 * m).collect(),
            mean.clone(),
            mean.iter().map(|m| 1.2 * m).collect(),
        ],
        phase_deg: [
            pm.iter().map(|p| p - 10.0).collect(),
            pm.clone(),
            pm.iter().map(|p| p + 10.0).collect(),
        ],
    };
    let dir = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("KEEP_PLOT");
    let (svg, png) = (dir.path().join("z.svg"), dir.path().join("z.png"));
    plot_comparison(
        Some(&svg),
        Some(&png),
        "impedance",
        &[("rigid", &a), ("flexible", &b)],
        Some(&band),
    )
    .unwrap();
    let s = std::fs::read_to_string(&svg).unwrap();
    assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
    for label in [
        "rigid",
        "flexible",
        "measured mean",
        "frequency [Hz]",
        "phase [deg]",
    ] {
        assert!(s.contains(label), "{label} missing");
    }
    let bytes = std::fs::read(&png).unwrap();
    let dec = png::Decoder::new(std::io::Cursor::new(&bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1000, 800));
    // Not blank: many non-white pixels, some of them blue (rigid) and red (flexible) curves.
    let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(3).collect();
    let nonwhite = px
        .iter()
        .filter(|p| p[0] < 250 || p[1] < 250 || p[2] < 250)
        .count();
    assert!(nonwhite > 5000, "{nonwhite}");
    assert!(px.iter().any(|p| p[2] > 200 && p[0] < 60 && p[1] < 60));
    assert!(px.iter().any(|p| p[0] > 200 && p[1] < 60 && p[2] < 60));
    if let Some(k) = keep {
        std::fs::copy(&png, k).unwrap();
    }
}
