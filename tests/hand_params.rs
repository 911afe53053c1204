//! The hand parameter file: every key counted, every key with a unit, bad files named.

use modalflex::hand::{HandParams, ParamError, schema};

const DEFAULT: &str = include_str!("../models/hand/default.toml");

/// Counts `key = value` lines by plain text scanning (independent of the TOML parser).
fn count_assignments(text: &str) -> usize {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.starts_with('[') && l.contains('='))
        .count()
}

#[test]
fn defaults_parse_and_the_count_is_the_number_of_keys_in_the_file() {
    let p = HandParams::defaults();
    assert_eq!(p.len(), count_assignments(DEFAULT));
    assert_eq!(p.len(), schema().len());
    let listing = p.listing();
    assert!(
        listing.contains(&format!("{} parameters", p.len())),
        "{listing}"
    );
    // Every key appears in the listing with its unit.
    for s in schema() {
        let line = listing
            .lines()
            .find(|l| l.split_whitespace().next() == Some(s.key.as_str()))
            .unwrap_or_else(|| panic!("{} not listed", s.key));
        assert!(line.contains(s.unit), "{line}");
    }
}

#[test]
fn every_parameter_has_a_unit_and_a_description() {
    for s in schema() {
        assert!(!s.unit.is_empty(), "{} has no unit", s.key);
        assert!(s.doc.len() > 5, "{} has no description", s.key);
    }
    // Spot checks of units that users rely on.
    let unit = |k: &str| schema().into_iter().find(|s| s.key == k).unwrap().unit;
    assert_eq!(unit("tissue.youngs_modulus"), "Pa");
    assert_eq!(unit("middle.mcp.k_flexion"), "N*m/rad");
    assert_eq!(unit("middle.proximal.bushing.c_radial"), "N*s/m");
    assert_eq!(unit("middle.proximal.length"), "m");
}

#[test]
fn a_missing_key_is_named() {
    // Drop the whole `youngs_modulus = ...` line of [tissue], whatever its value.
    let text: String = DEFAULT
        .lines()
        .filter(|l| !l.starts_with("youngs_modulus ="))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(text.lines().count() + 1, DEFAULT.lines().count());
    let e = HandParams::from_toml_str(&text, "h.toml").unwrap_err();
    assert!(matches!(e, ParamError::Missing { .. }), "{e}");
    assert!(e.to_string().contains("tissue.youngs_modulus"), "{e}");
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let text = DEFAULT.replace("[tissue]\n", "[tissue]\nyoungs_modulsu = 3.0\n");
    let e = HandParams::from_toml_str(&text, "h.toml").unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("tissue.youngs_modulsu"), "{msg}");
    let line = text
        .lines()
        .position(|l| l.starts_with("youngs_modulsu"))
        .unwrap()
        + 1;
    assert!(msg.starts_with(&format!("h.toml:{line}:")), "{msg}");
    assert!(
        msg.contains("did you mean `tissue.youngs_modulus`"),
        "{msg}"
    );
}

#[test]
fn impossible_geometry_is_refused() {
    // Bore wider than the tube.
    let p = HandParams::defaults();
    let od = p.get("middle.proximal.outer_diameter").unwrap();
    let mut q = p.clone();
    let e = q
        .set("middle.proximal.bone_diameter", od * 1.1)
        .unwrap_err();
    assert!(
        e.to_string().contains("middle.proximal.bone_diameter"),
        "{e}"
    );
    // The failed set left the value unchanged.
    assert_eq!(
        q.get("middle.proximal.bone_diameter").unwrap(),
        p.get("middle.proximal.bone_diameter").unwrap()
    );
    // Non-positive length in a file: named with its line and unit.
    let text = DEFAULT.replacen("length = 0.04463", "length = -0.04463", 1);
    let e = HandParams::from_toml_str(&text, "h.toml").unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("middle.proximal.length") && msg.contains("must be positive"),
        "{msg}"
    );
    // A string where a number belongs.
    let text = DEFAULT.replace("poisson_ratio = 0.45", "poisson_ratio = \"0.45\"");
    let e = HandParams::from_toml_str(&text, "h.toml").unwrap_err();
    assert!(e.to_string().contains("tissue.poisson_ratio"), "{e}");
    // Syntax errors carry a line.
    let e = HandParams::from_toml_str("[tissue\n", "h.toml").unwrap_err();
    assert!(e.to_string().starts_with("h.toml:1:"), "{e}");
}

#[test]
fn unknown_names_in_set_and_get_are_errors() {
    let mut p = HandParams::defaults();
    assert!(p.get("tissue.youngs").is_err());
    let e = p.set("middle.mcp.k_flex", 1.0).unwrap_err();
    assert!(
        e.to_string()
            .contains("did you mean `middle.mcp.k_flexion`"),
        "{e}"
    );
    p.set("tissue.youngs_modulus", 1e10).unwrap();
    assert_eq!(p.get("tissue.youngs_modulus").unwrap(), 1e10);
}

/// Several keys set together are checked for consistency once, on the whole new set (a bone
/// and its wobbling mass grown one key at a time pass through a state where the bone sticks
/// out); a refused set changes nothing.
#[test]
fn set_many_checks_consistency_on_the_whole_set_and_is_all_or_nothing() {
    let p = HandParams::defaults();
    let (w, bw) = (
        p.get("palm.width").unwrap(),
        p.get("palm.bone_width").unwrap(),
    );
    // Growing the bone first, alone, is refused (its wall would be too thin to mesh)…
    let mut one = p.clone();
    assert!(one.set("palm.bone_width", 1.2 * bw).is_err());
    assert_eq!(one.values(), p.values());
    // …together with its wobbling mass it is fine.
    let mut both = p.clone();
    both.set_many(&[
        ("palm.bone_width".to_string(), 1.2 * bw),
        ("palm.width".to_string(), 1.2 * w),
    ])
    .unwrap();
    assert_eq!(both.get("palm.bone_width").unwrap(), 1.2 * bw);
    assert_eq!(both.get("palm.width").unwrap(), 1.2 * w);
    // A set that ends inconsistent, or names an unknown key, changes nothing.
    let mut bad = p.clone();
    let e = bad
        .set_many(&[
            ("palm.width".to_string(), 1.2 * w),
            ("palm.bone_width".to_string(), 2.0 * w),
        ])
        .unwrap_err()
        .to_string();
    assert!(e.contains("palm"), "{e}");
    assert_eq!(bad.values(), p.values());
    let e = bad
        .set_many(&[
            ("palm.width".to_string(), 1.2 * w),
            ("palm.widht".to_string(), 1.0),
        ])
        .unwrap_err()
        .to_string();
    assert!(e.contains("palm.widht"), "{e}");
    assert_eq!(bad.values(), p.values());
}
