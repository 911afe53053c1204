//! A seeded mutation fuzzer for the input readers: the MSH reader (4.1 and 2.2), the
//! lumped-model parameter and bounds TOML readers, the response and signal CSV readers, the
//! multibody model files (read, built, settled by statics, linearised and their modes
//! solved), the hand parameter file and the `.mfb` body file (its JSON header as text, and
//! its bytes) must answer every mutated input with `Ok` or a named error — never a panic.
//!
//! Seeds: the shipped Gmsh meshes, a small generated mesh written by our writer, the shipped
//! lumped-model TOML files, small response/signal CSV texts in the documented formats, the
//! shipped rigid multibody models and small models that once panicked (one DOF with
//! `[modal]`, a pendulum held by gravity alone), the shipped hand parameter file, and the
//! `.mfb` file of a small reduced tube (its header with the checksum of format version 2 and
//! as a version 1 header without one, so that mutations reach the value checks). Each case
//! applies 1–4 random mutations (byte flips, deletions, duplicated or dropped lines, numbers
//! replaced by extremes such as `nan`, `-1`, `1e308`, `18446744073709551616`, truncation);
//! the `.mfb` bytes get byte flips, truncation and a changed header length.
//!
//! CI: 3000 cases (seconds). A long run: `MODALFLEX_FUZZ_CASES=200000 cargo test --release
//! --test fuzz_readers -- --nocapture` (and `MODALFLEX_FUZZ_SEED` to vary the stream). The
//! test prints the number of executions per reader and fails on any panic, printing the
//! input that caused it.

use modalflex::biodyn::csvio::{parse_response_csv, parse_signals_csv};
use modalflex::biodyn::phalanx::{Bounds, PhalanxParams};
use modalflex::biodyn::response::ResponseKind;
use modalflex::hand::params::HandParams;
use modalflex::mbs::model::{FileFlexSource, parse_model};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, gmsh};
use modalflex::modal::mfb;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

/// splitmix64: a small, reproducible generator (no dependence on rand's stream).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const EXTREMES: [&str; 14] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "1e-320",
    "18446744073709551616",
    "4294967296",
    "99999999999",
    "",
    "x",
    "\"",
];

/// Applies one random mutation to `text`.
fn mutate_once(text: &str, rng: &mut Rng) -> String {
    let lines: Vec<&str> = text.lines().collect();
    match rng.below(8) {
        // Replace one number-like token by an extreme value.
        0 | 1 => {
            let tokens: Vec<(usize, usize)> = token_spans(text);
            if tokens.is_empty() {
                return text.to_string();
            }
            let (a, b) = tokens[rng.below(tokens.len())];
            format!(
                "{}{}{}",
                &text[..a],
                EXTREMES[rng.below(EXTREMES.len())],
                &text[b..]
            )
        }
        // Delete a line.
        2 if !lines.is_empty() => {
            let k = rng.below(lines.len());
            join_except(&lines, k, None)
        }
        // Duplicate a line.
        3 if !lines.is_empty() => {
            let k = rng.below(lines.len());
            join_except(&lines, usize::MAX, Some((k, lines[k])))
        }
        // Truncate.
        4 => {
            let mut cut = rng.below(text.len() + 1);
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text[..cut].to_string()
        }
        // Flip a byte to a random printable one.
        5 => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let k = rng.below(bytes.len());
                bytes[k] = b" 0123456789-.,e$=[]#\n"[rng.below(21)];
            }
            String::from_utf8_lossy(&bytes).into_owned()
        }
        // Swap two lines.
        6 if lines.len() > 1 => {
            let (i, j) = (rng.below(lines.len()), rng.below(lines.len()));
            let mut v = lines.clone();
            v.swap(i, j);
            v.join("\n")
        }
        // Delete a token.
        _ => {
            let tokens = token_spans(text);
            if tokens.is_empty() {
                return text.to_string();
            }
            let (a, b) = tokens[rng.below(tokens.len())];
            format!("{}{}", &text[..a], &text[b..])
        }
    }
}

fn join_except(lines: &[&str], drop: usize, dup: Option<(usize, &str)>) -> String {
    let mut out = String::new();
    for (i, l) in lines.iter().enumerate() {
        if i == drop {
            continue;
        }
        out.push_str(l);
        out.push('\n');
        if let Some((k, d)) = dup
            && k == i
        {
            out.push_str(d);
            out.push('\n');
        }
    }
    out
}

/// Byte spans of whitespace/comma/bracket-separated tokens (at most the first 20 000).
fn token_spans(text: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, c) in text.char_indices() {
        let sep = c.is_whitespace() || matches!(c, ',' | '[' | ']' | '=');
        match (sep, start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
                if spans.len() >= 20_000 {
                    return spans;
                }
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, text.len()));
    }
    spans
}

type Reader = Box<dyn Fn(&str) -> bool>;

#[test]
fn mutated_inputs_never_panic_the_readers() {
    let cases: usize = std::env::var("MODALFLEX_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3000);
    let seed: u64 = std::env::var("MODALFLEX_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x6675_7a7a);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();

    // A small generated Tet10 mesh through our own writer (MSH 4.1).
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small.msh");
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.01,
        size: 0.006,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    gmsh::write_msh41(&mesh, &small).unwrap();

    let msh: Reader = Box::new(|t: &str| gmsh::parse_msh(t, "fuzz.msh").is_ok());
    let params: Reader =
        Box::new(|t: &str| PhalanxParams::from_toml_str(t, Path::new("fuzz.toml")).is_ok());
    let bounds: Reader =
        Box::new(|t: &str| Bounds::from_toml_str(t, Path::new("fuzz.toml")).is_ok());
    let response: Reader = Box::new(|t: &str| {
        parse_response_csv(t, Path::new("fuzz.csv"), ResponseKind::ApparentMass).is_ok()
    });
    let signals: Reader = Box::new(|t: &str| parse_signals_csv(t, Path::new("fuzz.csv")).is_ok());
    let model: Reader = Box::new(|t: &str| model_analyses(t));
    let hand: Reader = Box::new(|t: &str| HandParams::from_toml_str(t, "fuzz.toml").is_ok());
    let (mfb_bytes, mfb_header, mfb_data) = small_mfb();
    let mfb_v1 = as_version_1(&mfb_header);
    let data = mfb_data.clone();
    let header: Reader = Box::new(move |t: &str| {
        mfb::from_bytes(
            &join_mfb(t, &data),
            "fuzz.mfb",
            &mfb::ReadOptions::default(),
        )
        .is_ok()
    });
    let response_csv = "# modalflex frequency response: kind=apparent_mass\n\
        freq_hz [Hz],re [kg],im [kg]\n5,0.0712,-0.0031\n10,0.0701,-0.0052\n20,0.065,-0.01\n";
    let magphase_csv = "freq_hz,mag,phase_deg,coherence\n5,0.07,-3,0.99\n10,0.07,-5,0.98\n";
    let signals_csv = "t [s],force [N],accel [m/s^2]\n0,0.1,1\n0.001,0.2,2\n0.002,0.1,1.5\n\
        0.003,0,0.2\n";
    // (name, seed text, reader, share of the cases).
    let seeds: Vec<(&str, String, &Reader, usize)> = vec![
        (
            "gmsh-tube-o2-v41.msh",
            read("meshes/gmsh-tube-o2-v41.msh"),
            &msh,
            2,
        ),
        (
            "gmsh-tube-o2-v22.msh",
            read("meshes/gmsh-tube-o2-v22.msh"),
            &msh,
            2,
        ),
        (
            "generated small.msh",
            std::fs::read_to_string(&small).unwrap(),
            &msh,
            3,
        ),
        (
            "1-phalanx.toml",
            read("models/index-finger/1-phalanx.toml"),
            &params,
            2,
        ),
        (
            "3-phalanx.toml",
            read("models/index-finger/3-phalanx.toml"),
            &params,
            2,
        ),
        (
            "bounds.toml",
            read("models/index-finger/bounds.toml"),
            &bounds,
            2,
        ),
        ("response.csv", response_csv.to_string(), &response, 2),
        ("magphase.csv", magphase_csv.to_string(), &response, 1),
        ("signals.csv", signals_csv.to_string(), &signals, 2),
        (
            "two-dof.toml",
            read("models/examples/two-dof.toml"),
            &model,
            1,
        ),
        (
            "finger-rigid.toml",
            read("models/examples/finger-rigid.toml"),
            &model,
            1,
        ),
        ("one-dof modal.toml", ONE_DOF.to_string(), &model, 2),
        ("hanging pendulum.toml", HANGING.to_string(), &model, 1),
        (
            "hand default.toml",
            read("models/hand/default.toml"),
            &hand,
            1,
        ),
        ("mfb header v2", mfb_header.clone(), &header, 1),
        ("mfb header v1", mfb_v1, &header, 2),
    ];
    // Every seed is valid as shipped: the fuzzer starts from inputs the readers accept.
    for (name, text, reader, _) in &seeds {
        assert!(reader(text), "seed {name} is not accepted");
    }
    let total_share: usize = seeds.iter().map(|s| s.3).sum();
    let mut rng = Rng(seed);
    let mut panics = Vec::new();
    let t0 = std::time::Instant::now();
    // The panic hook would print every caught panic; keep the output to the summary.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for (name, text, reader, share) in &seeds {
        let n = (cases * share).div_ceil(total_share);
        let (mut ok, mut err) = (0usize, 0usize);
        for _ in 0..n {
            let mut t = text.clone();
            for _ in 0..1 + rng.below(4) {
                t = mutate_once(&t, &mut rng);
            }
            match catch_unwind(AssertUnwindSafe(|| reader(&t))) {
                Ok(true) => ok += 1,
                Ok(false) => err += 1,
                Err(_) => panics.push((name.to_string(), t)),
            }
        }
        eprintln!("fuzz {name}: {n} executions, {ok} accepted, {err} named errors");
    }
    // The `.mfb` bytes: flips anywhere (the header checksum and the array checksums must
    // catch them), truncation, and a changed header length.
    let n = cases.div_ceil(10);
    let (mut ok, mut err) = (0usize, 0usize);
    for _ in 0..n {
        let mut b = mfb_bytes.clone();
        for _ in 0..1 + rng.below(3) {
            match rng.below(4) {
                0 | 1 => {
                    let k = rng.below(b.len());
                    b[k] ^= 1 << rng.below(8);
                }
                2 => b.truncate(rng.below(b.len() + 1)),
                _ if b.len() >= 16 => {
                    let h = u64::from_le_bytes(b[8..16].try_into().unwrap());
                    let h = match rng.below(3) {
                        0 => h.wrapping_add(1 + rng.below(64) as u64),
                        1 => h.saturating_sub(1 + rng.below(64) as u64),
                        _ => rng.next(),
                    };
                    b[8..16].copy_from_slice(&h.to_le_bytes());
                }
                _ => {}
            }
        }
        match catch_unwind(AssertUnwindSafe(|| {
            mfb::from_bytes(&b, "fuzz.mfb", &mfb::ReadOptions::default()).is_ok()
        })) {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(_) => panics.push(("mfb bytes".to_string(), format!("{} bytes", b.len()))),
        }
    }
    eprintln!("fuzz mfb bytes: {n} executions, {ok} accepted, {err} named errors");
    std::panic::set_hook(hook);
    eprintln!(
        "fuzz: {cases} cases requested, {} panics, {:.1} s",
        panics.len(),
        t0.elapsed().as_secs_f64()
    );
    if let Some((name, t)) = panics.first() {
        panic!(
            "{} mutated inputs panicked a reader; first (from {name}):\n{}",
            panics.len(),
            &t[..t.len().min(4000)]
        );
    }
}

/// A 2 kg mass on a rail with a spring-damper and `[modal]`: one independent DOF (its modes
/// once panicked the QZ).
const ONE_DOF: &str = r#"
[model]
name = "rail"

[[bodies]]
name = "m"
mass = 2.0
inertia = [1e-3, 1e-3, 1e-3]
position = [0.1, 0.0, 0.0]

[[markers]]
name = "rail"
body = "ground"
position = [0.1, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[markers]]
name = "rail"
body = "m"
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[markers]]
name = "anchor"
body = "ground"

[[joints]]
name = "slide"
type = "prismatic"
i = "ground.rail"
j = "m.rail"

[[forces]]
name = "k"
type = "spring_damper"
i = "ground.anchor"
j = "m.cm"
stiffness = 800.0
damping = 4.0

[[forces]]
name = "push"
type = "force"
marker = "m.cm"
direction = [1.0, 0.0, 0.0]
signal = { type = "constant", value = 1.0 }

[statics]
tolerance = 1e-10

[modal]
"#;

/// A compound pendulum hanging under gravity (statics once refused it as unrestrained).
const HANGING: &str = r#"
[model]
name = "hanging"
gravity = [0.0, 0.0, -9.81]

[[bodies]]
name = "bone"
mass = 0.3
com = [0.0, 0.0, -0.12]
inertia = [4.0e-4, 4.0e-4, 1.0e-5]

[[markers]]
name = "pivot"
body = "ground"
rotation = { z_axis = [0.0, 1.0, 0.0] }

[[markers]]
name = "pivot"
body = "bone"
rotation = { z_axis = [0.0, 1.0, 0.0] }

[[joints]]
name = "hinge"
type = "revolute"
i = "ground.pivot"
j = "bone.pivot"

[modal]
"#;

/// Reads a model, builds it, settles it, linearises it and solves its modes (no frequency
/// sweep or transient: a mutated grid or step could make those arbitrarily long). `true`
/// if every stage succeeds.
fn model_analyses(text: &str) -> bool {
    use modalflex::mbs::linearise::linearise;
    use modalflex::mbs::modes::modes;
    use modalflex::mbs::statics::{StaticOptions, solve_statics};
    let Ok(model) = parse_model(text, Path::new("fuzz.toml")) else {
        return false;
    };
    // Flexible bodies would read or reduce files: not this reader's business.
    if model.bodies.iter().any(|b| b.kind == "flexible") {
        return false;
    }
    let Ok(sys) = model.build(Path::new("."), &mut FileFlexSource::default()) else {
        return false;
    };
    let opts = match &model.statics {
        Some(s) => StaticOptions {
            tolerance: s.tolerance,
            max_iterations: s.max_iterations.min(60),
        },
        None => StaticOptions::default(),
    };
    let Ok(eq) = solve_statics(&sys, &opts) else {
        return false;
    };
    let Ok(lin) = linearise(&sys, &eq) else {
        return false;
    };
    modes(&sys, &lin).is_ok()
}

/// The `.mfb` file of a small free-free reduced tube (8 mm Tet10, 2 kHz, bone interface):
/// its bytes, header JSON and data section.
fn small_mfb() -> (Vec<u8>, String, Vec<u8>) {
    use modalflex::fe::Material;
    use modalflex::modal::build::{ReduceOptions, reduce_mesh};
    use modalflex::modal::interface::InterfaceSpec;
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.008,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let itf: InterfaceSpec = serde_json::from_str(r#"{"name": "bone", "set": "bore"}"#).unwrap();
    let opts = ReduceOptions {
        max_freq_hz: 2000.0,
        keep_shapes: true,
        invariants: false,
        ..Default::default()
    };
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let body = reduce_mesh(&mesh, &mat, &[], &[itf], &opts).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.mfb");
    mfb::write(&body, &p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let hlen = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[16..16 + hlen].to_vec()).unwrap();
    let data = bytes[16 + hlen..].to_vec();
    (bytes, header, data)
}

fn join_mfb(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = mfb::MAGIC.to_vec();
    out.extend((header.len() as u64).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

/// The header as a version 1 file has it: `format_version` 1, no checksum.
fn as_version_1(header: &str) -> String {
    let v = format!("\"format_version\":{}", mfb::FORMAT_VERSION);
    let h = header.replacen(&v, "\"format_version\":1", 1);
    let cut = h.rfind(",\"header_sha256\":").expect("a sealed header");
    format!("{}}}", &h[..cut])
}
