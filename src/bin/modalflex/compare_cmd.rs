//! `modalflex compare`: the rigid and the flexible hand model on a single-finger impedance
//! rig (the middle finger's by default) from one parameter file — the main job. A thin layer over
//! `modalflex::hand::compare`.

use anyhow::{Context, Result, bail};
use clap::Args;
use modalflex::hand::HandParams;
use modalflex::hand::build::{Rig, Variant};
use modalflex::hand::compare::{
    CompareReport, FitRequest, default_cache, fit_variant, read_measured, run_variant,
    truncation_study, write_report,
};
use modalflex::hand::grip::{Direction, run_grip_variant};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `modalflex compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// Hand parameter file (TOML); default: the shipped `models/hand/default.toml`.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Measured impedance of the finger (CSV `freq_hz,mag,phase_deg` or `freq_hz,re,im`, N*s/m;
    /// optional band columns `mag_min,mag_max,phase_min_deg,phase_max_deg`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output folder.
    #[arg(short = 'o', long = "output", default_value = "compare-out")]
    pub output: PathBuf,
    /// Cache of reduced wobbling masses (default: OUTPUT/cache); bodies whose provenance
    /// (mesh, material, interfaces, cutoff) matches are reused, not reduced again.
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Fit stiffness and damping parameters of each variant to the data (bounded Nelder–Mead on
    /// the finger paper's error, eqs. 22–23); needs --data.
    #[arg(long)]
    pub fit: bool,
    /// Parameters to fit (comma-separated keys of the parameter file); default: the rig
    /// finger's joint torques, bushings and the coupling spring-damper.
    #[arg(long, value_delimiter = ',')]
    pub fit_params: Option<Vec<String>>,
    /// Maximum model evaluations per fitted variant.
    #[arg(long, default_value_t = 600)]
    pub max_evals: usize,
    /// Modal-truncation study of the flexible variant: cutoffs in Hz (comma-separated), each
    /// compared with the highest.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub cutoffs: Option<Vec<f64>>,
    /// With --cutoffs: residual-vector orders run at every cutoff (comma-separated, 0 plain
    /// Craig–Bampton, 1, 2); default the parameter file's `reduction.residual_vectors`.
    #[arg(
        long,
        value_name = "K,...",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub residual_vectors: Option<Vec<i64>>,
    /// With --cutoffs: report the cheapest (cutoff, order) whose |Z| deviation from the
    /// reference (the highest cutoff at the highest order) is at most E (relative, e.g. 0.01).
    #[arg(long, value_name = "E", allow_negative_numbers = true)]
    pub target_error: Option<f64>,
    /// The impedance rig: `index`, `middle` (the hand paper's measured rig), `ring`, `little`
    /// or `thumb` — the single-digit set-up built from that digit's parameters — or `grip`,
    /// the whole hand closed on the handle (`--list-rigs` describes each).
    #[arg(long, value_name = "NAME", default_value = "middle")]
    pub rig: String,
    /// Print the rigs, one line each, and exit.
    #[arg(long)]
    pub list_rigs: bool,
    /// The variants to run side by side, comma-separated: `rigid`, `flexible` (default both;
    /// the outputs then hold only those given).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "rigid,flexible",
        default_value = "rigid,flexible"
    )]
    pub variants: Vec<String>,
    /// With --rig grip: the handle direction of the impedance, `x` (the forearm axis, palm x:
    /// the default), `y` (the handle axis), `z` (the palm normal) or `all` (impedance_x.csv,
    /// impedance_y.csv, impedance_z.csv and the 3x3 impedance matrix in summary.json).
    #[arg(long, value_name = "x|y|z|all")]
    pub direction: Option<String>,
    /// Population band: run both variants for hands at these percentiles (0–100, e.g.
    /// 5,50,95) of the parameter file's `population.*` hand length and breadth.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        conflicts_with = "population"
    )]
    pub percentiles: Option<Vec<f64>>,
    /// Population band from a file: CSV `member,hand_length_m,hand_breadth_m` (m).
    #[arg(long, value_name = "FILE.csv")]
    pub population: Option<PathBuf>,
}

/// Prints a run's contact forces (and, on the grip rig, its grip statics and resonances).
fn print_contacts(run: &modalflex::hand::compare::VariantRun) {
    let v = run.variant.name();
    for (name, pen, force) in &run.contact_forces {
        println!(
            "{v} contact {name}: {force:.4} N (penetration {:.4} mm){}",
            1e3 * pen,
            if *force > 0.0 { "" } else { " LIFTED OFF" }
        );
    }
    if let Some(g) = &run.grip {
        println!(
            "{v} grip: sensor {:.6} N, finger-half contacts {:.6} N, palm-half contacts {:.6} N along the palm normal; push {} N; activation {:.4} N ({} static solves)",
            g.grip_force_n,
            g.finger_half_contacts_n,
            g.palm_half_contacts_n,
            g.push_force_n,
            g.activation_n,
            g.calibration_solves
        );
        for (d, f) in &g.resonance_hz {
            println!(
                "{v} resonance along {}: {f} Hz",
                modalflex::hand::grip::axis_name(*d)
            );
        }
    }
}

/// Runs `modalflex compare`.
pub fn run(a: CompareArgs) -> Result<()> {
    let t0 = Instant::now();
    if a.list_rigs {
        for r in Rig::ALL {
            println!("{:<7} {}", r.name(), r.describe());
        }
        return Ok(());
    }
    let rig = Rig::parse(&a.rig).map_err(|e| anyhow::anyhow!("--rig: {e}"))?;
    let direction = match (&a.direction, rig) {
        (Some(d), Rig::Grip) => Some(Direction::parse(d)?),
        (None, Rig::Grip) => Some(Direction::default()),
        (Some(_), _) => bail!("--direction applies to --rig grip only"),
        (None, _) => None,
    };
    let mut variants = Vec::new();
    for v in &a.variants {
        let variant = match v.as_str() {
            "rigid" => Variant::Rigid,
            "flexible" => Variant::Flexible,
            other => bail!("--variants: `{other}` is not a variant (rigid, flexible)"),
        };
        if variants.contains(&variant) {
            bail!("--variants: `{v}` given twice");
        }
        variants.push(variant);
    }
    if variants.is_empty() {
        bail!("--variants needs at least one of rigid, flexible");
    }
    if variants.len() < 2 && (a.percentiles.is_some() || a.population.is_some()) {
        bail!("--percentiles and --population run both variants: drop --variants");
    }
    if rig == Rig::Grip {
        for (given, flag) in [
            (a.fit, "--fit"),
            (a.cutoffs.is_some(), "--cutoffs"),
            (a.percentiles.is_some(), "--percentiles"),
            (a.population.is_some(), "--population"),
        ] {
            if given {
                bail!("{flag} is not available on the grip rig (the single-digit rigs have it)");
            }
        }
    }
    let params = match &a.params {
        Some(f) => HandParams::from_file(f)?,
        None => HandParams::defaults(),
    };
    if a.fit && a.data.is_none() {
        bail!("--fit needs --data MEASURED.csv (the impedance to fit)");
    }
    if a.fit_params.is_some() && !a.fit {
        bail!("--fit-params is only used with --fit");
    }
    if let Some(c) = &a.cutoffs {
        if let Some(x) = c.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
            bail!("--cutoffs: every cutoff must be a positive frequency in Hz, got {x}");
        }
        let mut distinct = c.clone();
        distinct.sort_by(|x, y| x.total_cmp(y));
        distinct.dedup();
        if distinct.len() < 2 {
            bail!(
                "--cutoffs needs at least two different cutoffs (each is compared with the highest)"
            );
        }
    } else if a.residual_vectors.is_some() || a.target_error.is_some() {
        bail!("--residual-vectors and --target-error are only used with --cutoffs");
    }
    let orders: Vec<usize> = match &a.residual_vectors {
        Some(v) => {
            let mut out = Vec::new();
            for &o in v {
                if !(0..=2).contains(&o) {
                    bail!(
                        "--residual-vectors: order {o} is not one of 0 (plain Craig-Bampton), 1, 2"
                    );
                }
                if out.contains(&(o as usize)) {
                    bail!("--residual-vectors: order {o} given twice");
                }
                out.push(o as usize);
            }
            out
        }
        None => Vec::new(),
    };
    if let Some(e) = a.target_error
        && !(e.is_finite() && e > 0.0)
    {
        bail!("--target-error must be a positive relative deviation (e.g. 0.01 for 1 %), got {e}");
    }
    // Check every input and the output folder before any long computation.
    if a.fit {
        let items = a
            .fit_params
            .clone()
            .unwrap_or_else(|| modalflex::hand::compare::default_fit_params(rig));
        for &variant in &variants {
            modalflex::hand::compare::check_fit_params(&params, rig, variant, &items)?;
        }
    }
    let members = match (&a.percentiles, &a.population) {
        (Some(pc), _) => Some(modalflex::hand::population::percentile_members(
            &params, pc,
        )?),
        (None, Some(f)) => Some(modalflex::hand::population::read_population(f)?),
        (None, None) => None,
    };
    if let Some(m) = &members {
        modalflex::hand::population::check_members(&params, m)?;
    }
    let measured = match &a.data {
        Some(d) => Some(read_measured(
            d,
            params.get("rig.f_min")?,
            params.get("rig.f_max")?,
        )?),
        None => None,
    };
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("cannot create the output folder {}", a.output.display()))?;
    let cache = a.cache.clone().unwrap_or_else(|| default_cache(&a.output));
    let say = |s: &str| eprintln!("{s}");
    if let Some(c) = &a.cutoffs {
        modalflex::hand::compare::check_study_cutoffs(&params, rig, &cache, c, &orders, &say)?;
    }
    say(&format!(
        "parameters: {} ({} keys)",
        params.source(),
        params.len()
    ));
    let mut report = CompareReport::new(&params);
    report.rig = rig;
    report.direction = direction;
    for &variant in &variants {
        say(&format!(
            "{} variant: building the {} rig",
            variant.name(),
            rig.name()
        ));
        let run = match direction {
            Some(d) => run_grip_variant(&params, variant, d, &cache, &say).with_context(|| {
                if variant == Variant::Flexible {
                    // A known limit of the whole flexible hand in the grip (see the README).
                    "the flexible grip rig did not settle; `--variants rigid` runs the rigid grip alone".to_string()
                } else {
                    "the rigid grip rig did not settle".to_string()
                }
            })?,
            None => run_variant(&params, rig, variant, &cache, &say)?,
        };
        say(&format!(
            "  {} bodies, {} DOFs, statics residual {:.1e} ({} iterations), resonance {} Hz",
            run.bodies, run.dofs, run.statics_residual, run.statics_iterations, run.resonance_hz
        ));
        print_contacts(&run);
        report.add(run);
    }
    if let Some(m) = &measured {
        report.set_measured(m)?;
    }
    if a.fit {
        let m = measured.as_ref().expect("checked above");
        for &variant in &variants {
            say(&format!("fitting the {} variant", variant.name()));
            let fit = fit_variant(
                &params,
                rig,
                variant,
                &cache,
                m,
                FitRequest {
                    keys: a.fit_params.as_deref(),
                    max_evals: a.max_evals,
                },
                &say,
            )?;
            report.add_fit(fit);
        }
    }
    if let Some(c) = &a.cutoffs {
        say("truncation study of the flexible variant");
        let study = truncation_study(&params, rig, &cache, c, &orders, &say)?;
        if let Some(t) = a.target_error {
            match modalflex::hand::compare::recommend(&study, t) {
                Some(r) => println!(
                    "recommended for a |Z| deviation <= {t}: cutoff {} Hz with residual-vector order {} ({} modes, {} reduced DOFs, {:.1} s of reductions, deviation {:.3e})",
                    r.cutoff_hz,
                    r.residual_vectors,
                    r.modes_kept,
                    r.reduced_dofs,
                    r.reduction_s,
                    r.max_rel_dev
                ),
                None => println!(
                    "no (cutoff, order) run besides the reference meets a |Z| deviation <= {t}; add cutoffs or orders"
                ),
            }
        }
        report.set_truncation(study, a.target_error);
    }
    if let Some(m) = &members {
        say(&format!("population band: {} members", m.len()));
        let runs = modalflex::hand::population::run_population(&params, rig, m, &cache, &say)?;
        for r in &runs {
            println!(
                "member {}: hand {:.1} x {:.1} mm, finger {:.1} g, resonance rigid {} Hz, flexible {} Hz",
                r.member.name,
                1e3 * r.member.hand_length_m,
                1e3 * r.member.hand_breadth_m,
                1e3 * r.rigid.finger_mass_kg,
                r.rigid.resonance_hz,
                r.flexible.resonance_hz
            );
        }
        report.population = Some(runs);
    }
    report.total_s = t0.elapsed().as_secs_f64();
    let files = write_report(&a.output, &report)?;
    for f in files {
        println!("wrote {}", f.display());
    }
    println!("{}", report.headline());
    Ok(())
}
