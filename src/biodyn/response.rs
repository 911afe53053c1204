//! Frequency responses: impedance Z = F/v (N·s/m), apparent mass AM = F/a (kg) and apparent
//! stiffness AS = F/x (N/m), with exact conversions, magnitude/phase and envelopes.

use super::{BiodynError, Result, c64};
use std::f64::consts::PI;

/// Which driving-point quantity a [`FrequencyResponse`] holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ResponseKind {
    /// Mechanical impedance Z = F/v, unit N·s/m.
    Impedance,
    /// Apparent mass AM = F/a, unit kg.
    ApparentMass,
    /// Apparent stiffness AS = F/x, unit N/m.
    ApparentStiffness,
}

impl ResponseKind {
    /// SI unit of the quantity, as written in CSV headers.
    pub fn unit(self) -> &'static str {
        match self {
            ResponseKind::Impedance => "N*s/m",
            ResponseKind::ApparentMass => "kg",
            ResponseKind::ApparentStiffness => "N/m",
        }
    }

    /// Stable lower-case name used in files (`impedance`, `apparent_mass`, `apparent_stiffness`).
    pub fn name(self) -> &'static str {
        match self {
            ResponseKind::Impedance => "impedance",
            ResponseKind::ApparentMass => "apparent_mass",
            ResponseKind::ApparentStiffness => "apparent_stiffness",
        }
    }

    /// Parses [`ResponseKind::name`] (also accepts `Z`, `AM`, `AS`, case-insensitive).
    pub fn from_name(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "impedance" | "z" | "mechanical_impedance" => Some(ResponseKind::Impedance),
            "apparent_mass" | "am" => Some(ResponseKind::ApparentMass),
            "apparent_stiffness" | "as" => Some(ResponseKind::ApparentStiffness),
            _ => None,
        }
    }

    /// Power n of jω with value = (jω)ⁿ · AM: AM = F/a (n = 0), Z = F/v = jω AM (n = 1),
    /// AS = F/x = (jω)² AM = −ω² AM (n = 2), since v = jω x and a = jω v.
    fn power_of_jw(self) -> i32 {
        match self {
            ResponseKind::ApparentMass => 0,
            ResponseKind::Impedance => 1,
            ResponseKind::ApparentStiffness => 2,
        }
    }
}

/// Phase of `v` in degrees in (−180, 180] (a negative real number with a −0 imaginary part
/// gives +180, not −180).
pub fn phase_deg_of(v: c64) -> f64 {
    let p = v.arg().to_degrees();
    if p <= -180.0 { p + 360.0 } else { p }
}

/// Multiplies `v` by (jω)ⁿ for n ∈ {−2, …, 2} component-wise, so that each real and
/// imaginary part is one product or quotient (n = ±1) or two (n = ±2) of exact inputs.
fn times_jw_pow(v: c64, omega: f64, n: i32) -> c64 {
    match n {
        0 => v,
        1 => c64::new(-v.im * omega, v.re * omega),
        -1 => c64::new(v.im / omega, -v.re / omega),
        2 => c64::new(-v.re * omega * omega, -v.im * omega * omega),
        -2 => c64::new(-v.re / omega / omega, -v.im / omega / omega),
        _ => unreachable!("conversion powers lie in -2..=2"),
    }
}

/// A driving-point frequency response: strictly increasing frequencies (Hz) with one complex
/// value each, of a given [`ResponseKind`].
#[derive(Clone, Debug, PartialEq)]
pub struct FrequencyResponse {
    kind: ResponseKind,
    freqs_hz: Vec<f64>,
    values: Vec<c64>,
}

impl FrequencyResponse {
    /// Builds a response, checking equal lengths, finite values and strictly increasing,
    /// non-negative frequencies (Hz).
    pub fn new(kind: ResponseKind, freqs_hz: Vec<f64>, values: Vec<c64>) -> Result<Self> {
        if freqs_hz.len() != values.len() {
            return Err(BiodynError::InvalidInput(format!(
                "{} frequencies but {} values",
                freqs_hz.len(),
                values.len()
            )));
        }
        for (i, f) in freqs_hz.iter().enumerate() {
            if !f.is_finite() || *f < 0.0 {
                return Err(BiodynError::InvalidInput(format!(
                    "frequency #{i} = {f} Hz is not a finite non-negative number"
                )));
            }
            if i > 0 && *f <= freqs_hz[i - 1] {
                return Err(BiodynError::InvalidInput(format!(
                    "frequencies must increase strictly: #{} = {} Hz follows {} Hz",
                    i,
                    f,
                    freqs_hz[i - 1]
                )));
            }
        }
        if let Some(i) = values
            .iter()
            .position(|v| !v.re.is_finite() || !v.im.is_finite())
        {
            return Err(BiodynError::InvalidInput(format!(
                "value #{i} at {} Hz is not finite",
                freqs_hz[i]
            )));
        }
        Ok(Self {
            kind,
            freqs_hz,
            values,
        })
    }

    /// Builds a response from magnitudes and phases in degrees (see [`Self::new`]).
    pub fn from_mag_phase(
        kind: ResponseKind,
        freqs_hz: Vec<f64>,
        mag: &[f64],
        phase_deg: &[f64],
    ) -> Result<Self> {
        if mag.len() != phase_deg.len() {
            return Err(BiodynError::InvalidInput(format!(
                "{} magnitudes but {} phases",
                mag.len(),
                phase_deg.len()
            )));
        }
        let values = mag
            .iter()
            .zip(phase_deg)
            .map(|(m, p)| c64::from_polar(*m, p.to_radians()))
            .collect();
        Self::new(kind, freqs_hz, values)
    }

    /// Kind of quantity held.
    pub fn kind(&self) -> ResponseKind {
        self.kind
    }
    /// Frequencies, Hz.
    pub fn freqs_hz(&self) -> &[f64] {
        &self.freqs_hz
    }
    /// Complex values in the unit of [`Self::kind`].
    pub fn values(&self) -> &[c64] {
        &self.values
    }
    /// Number of frequency points.
    pub fn len(&self) -> usize {
        self.freqs_hz.len()
    }
    /// True if there are no frequency points.
    pub fn is_empty(&self) -> bool {
        self.freqs_hz.is_empty()
    }

    /// Magnitudes |value| in the unit of [`Self::kind`].
    pub fn magnitude(&self) -> Vec<f64> {
        self.values.iter().map(|v| v.norm()).collect()
    }

    /// Phases in degrees, in (−180, 180].
    pub fn phase_deg(&self) -> Vec<f64> {
        self.values.iter().map(|v| phase_deg_of(*v)).collect()
    }

    /// Converts to another kind through the exact relations Z = jω AM and AS = jω Z = −ω² AM
    /// (ω = 2πf rad/s), applied component-wise (at most two roundings per part). Fails if a
    /// frequency is 0 Hz, where the relations are singular.
    pub fn to_kind(&self, kind: ResponseKind) -> Result<Self> {
        if kind == self.kind {
            return Ok(self.clone());
        }
        let n = kind.power_of_jw() - self.kind.power_of_jw();
        let mut values = Vec::with_capacity(self.len());
        for (f, v) in self.freqs_hz.iter().zip(&self.values) {
            if *f == 0.0 {
                return Err(BiodynError::InvalidInput(format!(
                    "cannot convert {} to {} at 0 Hz",
                    self.kind.name(),
                    kind.name()
                )));
            }
            values.push(times_jw_pow(*v, 2.0 * PI * f, n));
        }
        Ok(Self {
            kind,
            freqs_hz: self.freqs_hz.clone(),
            values,
        })
    }

    /// Restricts to the frequencies in `[lo_hz, hi_hz]` (inclusive).
    pub fn band(&self, lo_hz: f64, hi_hz: f64) -> Self {
        let (f, v): (Vec<f64>, Vec<c64>) = self
            .freqs_hz
            .iter()
            .zip(&self.values)
            .filter(|(f, _)| **f >= lo_hz && **f <= hi_hz)
            .map(|(f, v)| (*f, *v))
            .unzip();
        Self {
            kind: self.kind,
            freqs_hz: f,
            values: v,
        }
    }

    /// Linear interpolation of real and imaginary parts onto `freqs_hz`; every target must lie
    /// inside this response's frequency range (no extrapolation).
    pub fn interpolate(&self, freqs_hz: &[f64]) -> Result<Self> {
        let (Some(&first), Some(&last)) = (self.freqs_hz.first(), self.freqs_hz.last()) else {
            return Err(BiodynError::InvalidInput(
                "cannot interpolate an empty response".into(),
            ));
        };
        let mut values = Vec::with_capacity(freqs_hz.len());
        for &f in freqs_hz {
            if !(f >= first && f <= last) {
                return Err(BiodynError::InvalidInput(format!(
                    "{f} Hz lies outside the response range {first}–{last} Hz"
                )));
            }
            // Index of the first frequency >= f.
            let i = self.freqs_hz.partition_point(|x| *x < f);
            let v = if self.freqs_hz[i] == f {
                self.values[i]
            } else {
                let (f0, f1) = (self.freqs_hz[i - 1], self.freqs_hz[i]);
                let t = (f - f0) / (f1 - f0);
                self.values[i - 1] * (1.0 - t) + self.values[i] * t
            };
            values.push(v);
        }
        Self::new(self.kind, freqs_hz.to_vec(), values)
    }

    /// Device-mass cancellation (finger paper eq. 4): `self − device`, with the device response
    /// converted to this kind and interpolated onto this response's frequencies.
    pub fn subtract(&self, device: &FrequencyResponse) -> Result<Self> {
        let dev = device.to_kind(self.kind)?.interpolate(&self.freqs_hz)?;
        let values = self
            .values
            .iter()
            .zip(&dev.values)
            .map(|(a, b)| a - b)
            .collect();
        Self::new(self.kind, self.freqs_hz.clone(), values)
    }
}

/// Min/mean/max envelope of repeated measurements on a common frequency grid.
#[derive(Clone, Debug)]
pub struct Envelope {
    /// Frequencies, Hz.
    pub freqs_hz: Vec<f64>,
    /// Pointwise minimum magnitude.
    pub min_mag: Vec<f64>,
    /// Pointwise maximum magnitude.
    pub max_mag: Vec<f64>,
    /// Pointwise complex mean (the average the finger paper uses over its four repeats).
    pub mean: FrequencyResponse,
    /// Pointwise minimum phase, degrees.
    pub min_phase_deg: Vec<f64>,
    /// Pointwise maximum phase, degrees.
    pub max_phase_deg: Vec<f64>,
}

impl Envelope {
    /// Envelope of measurements that share kind and frequencies exactly (fails otherwise).
    pub fn of(measurements: &[FrequencyResponse]) -> Result<Self> {
        let first = measurements
            .first()
            .ok_or_else(|| BiodynError::InvalidInput("envelope of zero measurements".into()))?;
        for (i, m) in measurements.iter().enumerate() {
            if m.kind != first.kind || m.freqs_hz != first.freqs_hz {
                return Err(BiodynError::InvalidInput(format!(
                    "measurement #{i} differs in kind or frequencies from measurement #0"
                )));
            }
        }
        let n = first.len();
        let count = measurements.len() as f64;
        let mut env = Envelope {
            freqs_hz: first.freqs_hz.clone(),
            min_mag: vec![f64::INFINITY; n],
            max_mag: vec![f64::NEG_INFINITY; n],
            mean: first.clone(),
            min_phase_deg: vec![f64::INFINITY; n],
            max_phase_deg: vec![f64::NEG_INFINITY; n],
        };
        let mut sum = vec![c64::new(0.0, 0.0); n];
        for m in measurements {
            for (i, &v) in m.values.iter().enumerate() {
                let (mag, ph) = (v.norm(), phase_deg_of(v));
                env.min_mag[i] = env.min_mag[i].min(mag);
                env.max_mag[i] = env.max_mag[i].max(mag);
                env.min_phase_deg[i] = env.min_phase_deg[i].min(ph);
                env.max_phase_deg[i] = env.max_phase_deg[i].max(ph);
                sum[i] += v;
            }
        }
        env.mean.values = sum.into_iter().map(|s| s / count).collect();
        Ok(env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> FrequencyResponse {
        let f: Vec<f64> = (1..=50).map(|i| i as f64 * 7.3).collect();
        let v = f
            .iter()
            .map(|x| c64::new(0.02 + 1.0 / x, -0.3 * x.sqrt() / 100.0))
            .collect();
        FrequencyResponse::new(ResponseKind::ApparentMass, f, v).unwrap()
    }

    #[test]
    fn conversions_match_definitions_and_round_trip() {
        let am = sample();
        let z = am.to_kind(ResponseKind::Impedance).unwrap();
        let st = am.to_kind(ResponseKind::ApparentStiffness).unwrap();
        for i in 0..am.len() {
            let omega = 2.0 * PI * am.freqs_hz()[i];
            let jw = c64::new(0.0, omega);
            // Independent definitions: v = jω x, a = jω v.
            let ez = am.values()[i] * jw;
            let es = am.values()[i] * (-omega * omega);
            assert!((z.values()[i] - ez).norm() <= 1e-14 * ez.norm());
            assert!((st.values()[i] - es).norm() <= 1e-14 * es.norm());
        }
        for (a, b) in [
            (ResponseKind::Impedance, ResponseKind::ApparentStiffness),
            (ResponseKind::ApparentStiffness, ResponseKind::ApparentMass),
            (ResponseKind::Impedance, ResponseKind::ApparentMass),
        ] {
            let back = am
                .to_kind(a)
                .unwrap()
                .to_kind(b)
                .unwrap()
                .to_kind(ResponseKind::ApparentMass);
            let back = back.unwrap();
            for (x, y) in back.values().iter().zip(am.values()) {
                assert!((x - y).norm() <= 4e-16 * y.norm() * 4.0);
            }
        }
    }

    #[test]
    fn rejects_duplicates_and_nan() {
        let r = FrequencyResponse::new(
            ResponseKind::ApparentMass,
            vec![1.0, 2.0, 2.0],
            vec![c64::new(1.0, 0.0); 3],
        );
        assert!(r.unwrap_err().to_string().contains("increase strictly"));
        let r = FrequencyResponse::new(
            ResponseKind::ApparentMass,
            vec![1.0, 2.0],
            vec![c64::new(1.0, 0.0), c64::new(f64::NAN, 0.0)],
        );
        assert!(r.unwrap_err().to_string().contains("not finite"));
    }

    #[test]
    fn envelope_and_subtract() {
        let a = sample();
        let mut b = a.clone();
        for v in &mut b.values {
            *v *= 2.0;
        }
        let e = Envelope::of(&[a.clone(), b.clone()]).unwrap();
        for i in 0..a.len() {
            assert!((e.min_mag[i] - a.values()[i].norm()).abs() < 1e-15);
            assert!((e.max_mag[i] - 2.0 * a.values()[i].norm()).abs() < 1e-15);
            assert!((e.mean.values()[i] - a.values()[i] * 1.5).norm() < 1e-15);
        }
        let d = b.subtract(&a).unwrap();
        for i in 0..a.len() {
            assert!((d.values()[i] - a.values()[i]).norm() < 1e-15);
        }
        // Interpolation is exact for data linear in f.
        let lin = FrequencyResponse::new(
            ResponseKind::ApparentMass,
            vec![10.0, 20.0],
            vec![c64::new(1.0, 2.0), c64::new(3.0, -2.0)],
        )
        .unwrap();
        let i = lin.interpolate(&[12.5]).unwrap();
        assert!((i.values()[0] - c64::new(1.5, 1.0)).norm() < 1e-15);
        assert!(lin.interpolate(&[25.0]).is_err());
    }
}
