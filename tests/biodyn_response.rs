//! Frequency responses: exact Z ↔ AM ↔ AS conversions, magnitude/phase, CSV round trips in
//! both layouts with units in the header, header detection, bad data files, envelopes and
//! device-mass cancellation (finger paper eq. 4).

use modalflex::biodyn::csvio::{
    CsvLayout, format_response_csv, parse_response_csv, read_response_csv, write_response_csv,
};
use modalflex::biodyn::{Envelope, FrequencyResponse, ResponseKind, c64};
use std::f64::consts::PI;
use std::path::Path;

const EPS: f64 = f64::EPSILON;
const KINDS: [ResponseKind; 3] = [
    ResponseKind::ApparentMass,
    ResponseKind::Impedance,
    ResponseKind::ApparentStiffness,
];

/// An apparent mass with varied signs and magnitudes on an irregular grid (Hz).
fn sample_am() -> FrequencyResponse {
    let f: Vec<f64> = (1..=80)
        .map(|i| 0.37 * i as f64 * (1.0 + 0.01 * i as f64))
        .collect();
    let v = f
        .iter()
        .enumerate()
        .map(|(i, x)| {
            c64::new(
                (x * 0.7).sin() * 0.05 + 1e-3 * i as f64,
                -(x * 0.3).cos() * 0.02,
            )
        })
        .collect();
    FrequencyResponse::new(ResponseKind::ApparentMass, f, v).unwrap()
}

fn close(a: c64, b: c64, ulps: f64) -> bool {
    (a - b).norm() <= ulps * EPS * b.norm()
}

#[test]
fn conversions_are_the_definitions_to_rounding() {
    let am = sample_am();
    let z = am.to_kind(ResponseKind::Impedance).unwrap();
    let st = am.to_kind(ResponseKind::ApparentStiffness).unwrap();
    assert_eq!(z.kind(), ResponseKind::Impedance);
    assert_eq!(z.freqs_hz(), am.freqs_hz());
    for i in 0..am.len() {
        let w = 2.0 * PI * am.freqs_hz()[i];
        let a = am.values()[i];
        // v = jω x and a = jω v, so Z = F/v = jω·F/a and AS = F/x = (jω)²·F/a.
        let jw = c64::new(0.0, w);
        assert!(close(z.values()[i], a * jw, 1.0), "Z at {i}");
        assert!(close(st.values()[i], a * jw * jw, 2.0), "AS at {i}");
        // AS = jω Z as well.
        assert!(close(st.values()[i], z.values()[i] * jw, 2.0));
    }
    // Every conversion path back to AM returns the values to within a few roundings.
    for from in KINDS {
        for via in KINDS {
            let back = am
                .to_kind(from)
                .unwrap()
                .to_kind(via)
                .unwrap()
                .to_kind(ResponseKind::ApparentMass)
                .unwrap();
            for (x, y) in back.values().iter().zip(am.values()) {
                assert!(close(*x, *y, 6.0), "{from:?} -> {via:?}: {x} vs {y}");
            }
        }
    }
    // A pure mass m has AM = m, Z = jωm (purely imaginary, exactly) and AS = −ω²m.
    let m = 0.0125;
    let pure = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        vec![5.0, 100.0, 500.0],
        vec![c64::new(m, 0.0); 3],
    )
    .unwrap();
    let z = pure.to_kind(ResponseKind::Impedance).unwrap();
    let st = pure.to_kind(ResponseKind::ApparentStiffness).unwrap();
    for (i, f) in pure.freqs_hz().iter().enumerate() {
        let w = 2.0 * PI * f;
        assert_eq!(z.values()[i].re, 0.0);
        assert_eq!(z.values()[i].im, w * m);
        assert_eq!(st.values()[i].im, 0.0);
        assert!((st.values()[i].re + w * w * m).abs() <= EPS * w * w * m);
        assert!((pure.phase_deg()[i]).abs() < 1e-12);
        assert!((z.phase_deg()[i] - 90.0).abs() < 1e-12);
        assert!((st.phase_deg()[i] - 180.0).abs() < 1e-12);
        assert!((st.magnitude()[i] - w * w * m).abs() <= 2.0 * EPS * w * w * m);
    }
    // 0 Hz cannot be converted.
    let dc = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        vec![0.0, 1.0],
        vec![c64::new(1.0, 0.0); 2],
    )
    .unwrap();
    let e = dc.to_kind(ResponseKind::Impedance).unwrap_err().to_string();
    assert!(e.contains("0 Hz"), "{e}");
}

#[test]
fn csv_round_trip_both_layouts_all_kinds_through_files() {
    let dir = tempfile::tempdir().unwrap();
    for kind in KINDS {
        let r = sample_am().to_kind(kind).unwrap();
        for layout in [CsvLayout::ReIm, CsvLayout::MagPhase] {
            let p = dir.path().join(format!("{}-{layout:?}.csv", kind.name()));
            write_response_csv(&p, &r, layout, &[]).unwrap();
            let text = std::fs::read_to_string(&p).unwrap();
            // Units in the header: Hz for frequency, the kind's SI unit for the values.
            let u = kind.unit();
            let header = match layout {
                CsvLayout::ReIm => format!("freq_hz [Hz],re [{u}],im [{u}]"),
                CsvLayout::MagPhase => format!("freq_hz [Hz],mag [{u}],phase_deg [deg]"),
            };
            assert_eq!(text.lines().nth(1).unwrap(), header, "{text}");
            assert!(text.lines().next().unwrap().contains(kind.name()));
            // The default kind is ignored: the file says what it holds.
            let other = if kind == ResponseKind::Impedance {
                ResponseKind::ApparentMass
            } else {
                ResponseKind::Impedance
            };
            let back = read_response_csv(&p, other).unwrap();
            assert_eq!(back.kind(), kind);
            assert_eq!(back.freqs_hz(), r.freqs_hz());
            match layout {
                // Shortest round-trip float formatting: bit-identical.
                CsvLayout::ReIm => assert_eq!(back, r),
                // Polar form: a few roundings in from_polar.
                CsvLayout::MagPhase => {
                    for (a, b) in back.values().iter().zip(r.values()) {
                        assert!(close(*a, *b, 8.0), "{a} vs {b}");
                    }
                }
            }
        }
    }
}

fn parse(text: &str) -> modalflex::biodyn::Result<FrequencyResponse> {
    parse_response_csv(text, Path::new("d.csv"), ResponseKind::ApparentMass)
}

#[test]
fn header_detection_order_case_units_and_extra_columns() {
    let expect = |r: &FrequencyResponse, kind: ResponseKind| {
        assert_eq!(r.kind(), kind);
        assert_eq!(r.freqs_hz(), [5.0, 6.0]);
        assert_eq!(r.values()[0], c64::new(0.25, -0.5));
        assert_eq!(r.values()[1], c64::new(0.125, 1.0));
    };
    // Plain header, default kind.
    let r = parse("freq_hz,re,im\n5,0.25,-0.5\n6,0.125,1\n").unwrap();
    expect(&r, ResponseKind::ApparentMass);
    // Columns in another order, upper case, blanks, blank lines, an extra column.
    let r = parse("\n IM , coherence, Freq_Hz ,RE\n-0.5,0.99,5,0.25\n\n1,1,6,0.125\n").unwrap();
    expect(&r, ResponseKind::ApparentMass);
    // Units select the kind (any spelling of the product sign).
    for (unit, kind) in [
        ("kg", ResponseKind::ApparentMass),
        ("N*s/m", ResponseKind::Impedance),
        ("N·s/m", ResponseKind::Impedance),
        ("Ns/m", ResponseKind::Impedance),
        ("N/m", ResponseKind::ApparentStiffness),
    ] {
        let r = parse(&format!(
            "freq_hz [Hz],re [{unit}],im [{unit}]\n5,0.25,-0.5\n6,0.125,1\n"
        ))
        .unwrap();
        expect(&r, kind);
    }
    // Magnitude/phase layout detected from the names, phase in degrees.
    let r = parse("freq_hz [Hz],mag [kg],phase_deg [deg]\n10,2,90\n20,1,-180\n").unwrap();
    assert!((r.values()[0] - c64::new(0.0, 2.0)).norm() < 1e-15);
    assert!((r.values()[1] - c64::new(-1.0, 0.0)).norm() < 1e-15);
    assert_eq!(r.magnitude(), [2.0, 1.0]);
    // re/im win when both layouts are present.
    let r = parse("freq_hz,mag,phase_deg,re,im\n5,9,9,0.25,-0.5\n6,9,9,0.125,1\n").unwrap();
    expect(&r, ResponseKind::ApparentMass);
    // The kind comment.
    let r = parse("# kind=impedance\nfreq_hz,re,im\n5,0.25,-0.5\n6,0.125,1\n").unwrap();
    expect(&r, ResponseKind::Impedance);
}

fn err(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn bad_data_files_give_errors_with_line_and_column() {
    // Non-monotonic frequencies: the offending line and the previous one are named.
    let e = err("freq_hz,re,im\n5,0,0\n7,0,0\n6,0,0\n");
    assert!(e.starts_with("d.csv:4:1:") && e.contains("increase"), "{e}");
    assert!(e.contains("6 Hz after 7 Hz on line 3"), "{e}");
    // Duplicate frequency.
    let e = err("freq_hz,re,im\n5,0,0\n6,0,0\n6,1,1\n");
    assert!(
        e.starts_with("d.csv:4:1:") && e.contains("duplicate frequency 6 Hz"),
        "{e}"
    );
    // NaN and infinity, in any spelling Rust parses.
    for bad in ["NaN", "nan", "inf", "-inf"] {
        let e = err(&format!("freq_hz,re,im\n5,0,0\n6,{bad},0\n"));
        assert!(
            e.starts_with("d.csv:3:2:") && e.contains("non-finite"),
            "{e}"
        );
    }
    let e = err("freq_hz,re,im\nNaN,0,0\n");
    assert!(e.starts_with("d.csv:2:1:"), "{e}");
    // Not a number, ragged row, negative frequency.
    let e = err("freq_hz,re,im\n5,0,0\n6,0,abc\n");
    assert!(e.starts_with("d.csv:3:3:") && e.contains("`abc`"), "{e}");
    let e = err("freq_hz,re,im\n5,0,0\n6,0\n");
    assert!(
        e.starts_with("d.csv:3:") && e.contains("expected 3 fields, found 2"),
        "{e}"
    );
    let e = err("freq_hz,re,im\n-5,0,0\n");
    assert!(e.contains("negative frequency"), "{e}");
    // Header problems.
    let e = err("5,0,0\n6,0,0\n");
    assert!(e.contains("header"), "{e}");
    let e = err("f,re,im\n5,0,0\n");
    assert!(e.contains("`freq_hz`"), "{e}");
    let e = err("freq_hz,re\n5,0\n");
    assert!(e.contains("`re,im` or `mag,phase_deg`"), "{e}");
    let e = err("freq_hz,re,re,im\n5,0,0,0\n");
    assert!(e.contains("duplicate column `re`"), "{e}");
    let e = err("freq_hz,re,im\n");
    assert!(e.contains("no data rows"), "{e}");
    let e = err("");
    assert!(e.contains("no header"), "{e}");
    // Units that are wrong or contradictory.
    let e = err("freq_hz [kHz],re,im\n5,0,0\n");
    assert!(e.starts_with("d.csv:1:1:") && e.contains("[Hz]"), "{e}");
    let e = err("freq_hz,mag,phase_deg [rad]\n5,0,0\n");
    assert!(e.starts_with("d.csv:1:3:") && e.contains("[deg]"), "{e}");
    let e = err("freq_hz,re [kg],im [N/m]\n5,0,0\n");
    assert!(
        e.starts_with("d.csv:1:3:") && e.contains("disagrees"),
        "{e}"
    );
    let e = err("freq_hz,re [furlong],im\n5,0,0\n");
    assert!(e.contains("unknown unit [furlong]"), "{e}");
    let e = err("# kind=impedance\nfreq_hz,re [kg],im [kg]\n5,0,0\n");
    assert!(e.contains("contradicts"), "{e}");
    let e = err("# kind=admittance\nfreq_hz,re,im\n5,0,0\n");
    assert!(e.contains("unknown response kind `admittance`"), "{e}");
    // A missing file names the path.
    let e = read_response_csv(Path::new("no/such.csv"), ResponseKind::ApparentMass)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no/such.csv"), "{e}");
}

#[test]
fn api_rejects_nan_duplicates_and_mismatched_lengths() {
    let one = c64::new(1.0, 0.0);
    let new = |f: Vec<f64>, v: Vec<c64>| {
        FrequencyResponse::new(ResponseKind::ApparentMass, f, v)
            .unwrap_err()
            .to_string()
    };
    assert!(new(vec![1.0, 2.0, 2.0], vec![one; 3]).contains("increase strictly"));
    assert!(new(vec![2.0, 1.0], vec![one; 2]).contains("increase strictly"));
    assert!(new(vec![1.0, f64::NAN], vec![one; 2]).contains("not a finite"));
    assert!(new(vec![1.0, 2.0], vec![one, c64::new(0.0, f64::NAN)]).contains("not finite"));
    assert!(new(vec![1.0, 2.0], vec![one]).contains("2 frequencies but 1 values"));
    // Extra columns must match the frequencies.
    let r = sample_am();
    let short = [1.0];
    let e = format_response_csv(&r, CsvLayout::ReIm, &[("coherence", &short)])
        .unwrap_err()
        .to_string();
    assert!(e.contains("coherence"), "{e}");
}

#[test]
fn envelope_of_repeated_measurements() {
    let a = sample_am();
    let scale = |s: f64, ph: f64| {
        let v = a
            .values()
            .iter()
            .map(|x| x * c64::from_polar(s, ph.to_radians()))
            .collect();
        FrequencyResponse::new(a.kind(), a.freqs_hz().to_vec(), v).unwrap()
    };
    let (b, c) = (scale(2.0, 0.0), scale(0.5, 0.0));
    let e = Envelope::of(&[a.clone(), b.clone(), c.clone()]).unwrap();
    assert_eq!(e.freqs_hz, a.freqs_hz());
    for i in 0..a.len() {
        let m = a.values()[i].norm();
        assert!((e.min_mag[i] - 0.5 * m).abs() <= 4.0 * EPS * m);
        assert!((e.max_mag[i] - 2.0 * m).abs() <= 4.0 * EPS * m);
        let mean = (a.values()[i] + b.values()[i] + c.values()[i]) / 3.0;
        assert!((e.mean.values()[i] - mean).norm() <= 4.0 * EPS * mean.norm());
        let ph = a.values()[i].arg().to_degrees();
        assert!((e.min_phase_deg[i] - ph).abs() < 1e-9);
        assert!((e.max_phase_deg[i] - ph).abs() < 1e-9);
    }
    // Phase spread of a rotated copy.
    let d = scale(1.0, 10.0);
    let e = Envelope::of(&[a.clone(), d]).unwrap();
    for i in 0..a.len() {
        let spread = e.max_phase_deg[i] - e.min_phase_deg[i];
        assert!((spread - 10.0).abs() < 1e-9 || (spread - 350.0).abs() < 1e-9);
    }
    // Different grids or kinds are refused.
    let other = a.band(1.0, 10.0);
    assert!(Envelope::of(&[a.clone(), other]).is_err());
    let z = a.to_kind(ResponseKind::Impedance).unwrap();
    assert!(Envelope::of(&[a.clone(), z]).is_err());
    assert!(Envelope::of(&[]).is_err());
}

#[test]
fn device_mass_cancellation_eq4() {
    // AM_total = AM_finger + AM_device; the device is a rigid 12.5 g mass measured on a coarser
    // grid and given as an impedance jω m (converted and interpolated before subtracting).
    let finger = sample_am().band(2.0, 30.0);
    let m_dev = 0.0125;
    let total: Vec<c64> = finger.values().iter().map(|v| v + m_dev).collect();
    let total = FrequencyResponse::new(finger.kind(), finger.freqs_hz().to_vec(), total).unwrap();
    let fd: Vec<f64> = (0..=40).map(|i| 1.0 + i as f64).collect();
    let zd = fd
        .iter()
        .map(|f| c64::new(0.0, 2.0 * PI * f * m_dev))
        .collect();
    let device = FrequencyResponse::new(ResponseKind::Impedance, fd, zd).unwrap();
    let got = total.subtract(&device).unwrap();
    assert_eq!(got.kind(), ResponseKind::ApparentMass);
    for (g, f) in got.values().iter().zip(finger.values()) {
        assert!((g - f).norm() < 1e-15, "{g} vs {f}");
    }
    // A device measurement that does not cover the band is refused (no extrapolation).
    let narrow = device.band(5.0, 20.0);
    let e = total.subtract(&narrow).unwrap_err().to_string();
    assert!(e.contains("outside"), "{e}");
}
