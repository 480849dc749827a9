//! Our generator against lcm-gen itself: fingerprints and bytes, both directions, generated at
//! test time from the project's own `.lcm` files and the torture set.

use std::collections::BTreeMap;

use lcm::Message;
use telestudy_tests::reference::{self, hex, unhex, CTypes, PyTypes};
use telestudy_tests::torture_types;

/// Every generated type of both sets, by LCM name, with the fingerprint the Rust code carries.
fn rust_types() -> BTreeMap<&'static str, u64> {
    lcmtypes::TYPES
        .iter()
        .chain(torture_types::TYPES.iter())
        .map(|(n, f)| (*n, *f))
        .collect()
}

fn reencode(name: &str, bytes: &[u8]) -> Result<Vec<u8>, lcm::Error> {
    lcmtypes::reencode(name, bytes)
        .or_else(|| torture_types::reencode(name, bytes))
        .unwrap_or_else(|| panic!("no Rust type {name}"))
}

fn random_encoded(name: &str, seed: u64) -> Vec<u8> {
    lcmtypes::random_encoded(name, seed, 3)
        .or_else(|| torture_types::random_encoded(name, seed, 3))
        .unwrap_or_else(|| panic!("no Rust type {name}"))
        .expect("random values are consistent")
}

fn parse_pairs(out: &str) -> Vec<(String, String)> {
    out.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (n, h) = l.split_once(' ').unwrap_or((l, ""));
            (n.to_owned(), h.to_owned())
        })
        .collect()
}

#[test]
fn every_parsed_type_is_generated() {
    let (_, set) = reference::all_types();
    let names: Vec<String> = set.structs.iter().map(|s| s.full_name()).collect();
    let rust: Vec<String> = rust_types().keys().map(|s| s.to_string()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(sorted, rust);
    assert!(names.len() >= 19, "catalogue and torture types: {names:?}");
}

#[test]
fn fingerprints_match_lcm_gen_python_and_c() {
    let (files, set) = reference::all_types();
    let rust = rust_types();
    let names: Vec<&str> = rust.keys().copied().collect();

    let py = PyTypes::generate(&files);
    let mut args = vec!["fingerprints"];
    args.extend(&names);
    let py_out = parse_pairs(&py.reference(&reference::system_python(), &args, ""));
    assert_eq!(py_out.len(), names.len());
    for (name, fp) in &py_out {
        assert_eq!(
            *fp,
            format!("{:016x}", rust[name.as_str()]),
            "python fingerprint of {name}"
        );
    }

    // lcm-gen's C backend cannot compile mutually nested types (circular #includes).
    let excluded = reference::mutually_recursive(&set);
    assert_eq!(excluded, ["torture.ping_t", "torture.pong_t"]);
    let c = CTypes::build(&files, &set);
    let c_out = parse_pairs(&c.run(&["fingerprints"], ""));
    assert_eq!(c_out.len(), names.len() - excluded.len());
    for (name, fp) in &c_out {
        assert_eq!(
            *fp,
            format!("{:016x}", rust[name.as_str()]),
            "C fingerprint of {name}"
        );
    }
}

/// Rust encodes; the reference decodes and re-encodes; the bytes must be identical.
#[test]
fn rust_encodings_survive_python_and_c_unchanged() {
    let (files, set) = reference::all_types();
    let mut input = String::new();
    let mut count = 0;
    for name in rust_types().keys() {
        for seed in 0..40u64 {
            input.push_str(&format!("{name} {}\n", hex(&random_encoded(name, seed))));
            count += 1;
        }
    }
    let py = PyTypes::generate(&files);
    let c = CTypes::build(&files, &set);
    let sent = parse_pairs(&input);
    let excluded = reference::mutually_recursive(&set);
    let mut checked_by_c = 0;
    for (who, out) in [
        (
            "python",
            py.reference(&reference::system_python(), &["reencode"], &input),
        ),
        ("C", c.run(&["reencode"], &input)),
    ] {
        let got = parse_pairs(&out);
        assert_eq!(got.len(), count, "{who} answered every message");
        for ((n, h), (gn, gh)) in sent.iter().zip(&got) {
            assert_eq!(n, gn);
            if who == "C" && excluded.contains(n) {
                assert_eq!(gh, "UNKNOWN");
                continue;
            }
            checked_by_c += usize::from(who == "C");
            assert_eq!(h, gh, "{who} re-encoded {n} differently");
        }
    }
    assert_eq!(checked_by_c, count - 40 * excluded.len());
}

/// `py` encodes 40 values per type of `set` that it chose itself (seed `seed`); `reencode`
/// (Rust) decodes each and must encode the same bytes.
fn python_values_reencode_in_rust(
    py: &PyTypes,
    set: &lcmgen::TypeSet,
    seed: &str,
    reencode: impl Fn(&str, &[u8]) -> Result<Vec<u8>, lcm::Error>,
) {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("types.json");
    std::fs::write(&table, reference::type_table_json(set)).unwrap();
    let out = py.reference(
        &reference::system_python(),
        &["random", table.to_str().unwrap(), seed, "40"],
        "",
    );
    let pairs = parse_pairs(&out);
    assert_eq!(pairs.len(), set.structs.len() * 40);
    for (name, h) in pairs {
        let again = reencode(&name, &unhex(&h)).unwrap_or_else(|e| panic!("{name}: {e:?} ({h})"));
        assert_eq!(hex(&again), h, "{name}");
    }
}

/// The reference encodes values it chose itself; Rust decodes them and encodes the same bytes.
#[test]
fn python_encodings_decode_in_rust() {
    let (files, set) = reference::all_types();
    let py = PyTypes::generate(&files);
    python_values_reencode_in_rust(&py, &set, "7", reencode);
}

/// And the values are the ones the reference set, field by field.
#[test]
fn python_hand_pose_has_the_values_python_set() {
    let (files, _) = reference::all_types();
    let py = PyTypes::generate(&files);
    let out = py.reference(&reference::system_python(), &["hand_pose"], "");
    let m = lcmtypes::telestudy::HandPoseT::decode(&unhex(out.trim())).expect("decodes");
    assert_eq!(m.utime, 1_700_000_000_123_456);
    assert_eq!(m.seq, 42);
    assert!(m.tracking);
    assert_eq!(m.confidence, 0.75);
    assert_eq!(m.position, vec![0.1, -0.2, 0.3]);
    assert_eq!(m.orientation, vec![1.0, 0.0, 0.0, 0.0]);
    assert_eq!(m.fingers, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
}

/// LCM 1.5's constant array sizes (`const int8_t dim = 10; int8_t arr[dim];`) against PyPI's
/// lcm-gen 1.5.3: fingerprints, and bytes in both directions. Debian's lcm-gen 1.3.1 refuses
/// the file, as our generator did before 1.5; both lcm-gen versions agree with us on the
/// catalogue's fingerprints.
#[test]
fn constant_array_sizes_match_lcm_gen_1_5() {
    use telestudy_tests::lcm15_types;
    let lcm_gen = reference::venv_lcm_gen();
    let files = reference::lcm15_files();
    let set = lcmgen::TypeSet::from_paths(&files).expect("the LCM 1.5 types parse");
    let rust: BTreeMap<&str, u64> = lcm15_types::TYPES.iter().map(|(n, f)| (*n, *f)).collect();
    assert_eq!(
        rust.keys().copied().collect::<Vec<_>>(),
        ["lcm15.point_t", "lcm15.sizes_t"]
    );
    let source = std::fs::read_to_string(&files[0]).unwrap();
    assert!(
        !reference::lcm_gen_accepts(std::path::Path::new("lcm-gen"), &source),
        "lcm-gen 1.3.1 refuses constant array sizes"
    );

    let py = PyTypes::generate_with(&lcm_gen, &files);
    let mut args = vec!["fingerprints"];
    args.extend(rust.keys());
    let fps = parse_pairs(&py.reference(&reference::system_python(), &args, ""));
    assert_eq!(fps.len(), rust.len());
    for (name, fp) in &fps {
        assert_eq!(*fp, format!("{:016x}", rust[name.as_str()]), "{name}");
    }

    // Rust → lcm-gen 1.5.3's Python → the same bytes.
    let mut input = String::new();
    for name in rust.keys() {
        for seed in 0..40u64 {
            let bytes = lcm15_types::random_encoded(name, seed, 3)
                .expect("a generated type")
                .expect("random values are consistent");
            input.push_str(&format!("{name} {}\n", hex(&bytes)));
        }
    }
    let sent = parse_pairs(&input);
    let got = parse_pairs(&py.reference(&reference::system_python(), &["reencode"], &input));
    assert_eq!(
        got, sent,
        "lcm-gen 1.5.3 re-encodes every message unchanged"
    );

    // lcm-gen 1.5.3's Python encodes values it chose → Rust decodes and re-encodes the same.
    python_values_reencode_in_rust(&py, &set, "11", |name, bytes| {
        lcm15_types::reencode(name, bytes).expect("a generated type")
    });

    // The catalogue needs either lcm-gen: 1.5.3's fingerprints are 1.3.1's and ours.
    let catalogue = PyTypes::generate_with(&lcm_gen, &reference::catalogue_files());
    let mut args = vec!["fingerprints"];
    args.extend(lcmtypes::TYPES.iter().map(|(n, _)| *n));
    for (name, fp) in parse_pairs(&catalogue.reference(&reference::system_python(), &args, "")) {
        let ours = lcmtypes::TYPES.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(fp, format!("{ours:016x}"), "{name}");
    }
}

/// What lcm-gen 1.5.3 refuses about constant array sizes, we refuse; where it accepts code
/// that cannot run (a zero or negative size), we refuse too.
#[test]
fn constant_array_size_refusals_agree_with_lcm_gen_1_5() {
    let lcm_gen = reference::venv_lcm_gen();
    let cases = [
        (
            "int8_t arr[dim]; const int8_t dim = 3;",
            false,
            "declared before",
        ),
        ("const double dim = 3; int8_t arr[dim];", false, "integer"),
        ("const float dim = 3; int8_t arr[dim];", false, "integer"),
        ("int8_t arr[nothing];", false, "declared before"),
        ("const int8_t dim = 3; int8_t arr[dim][dim];", true, ""),
        ("const int64_t dim = 0x10; int8_t arr[dim];", true, ""),
    ];
    for (body, accepted, why) in cases {
        let src = format!("struct t_t {{\n {body}\n}}\n");
        assert_eq!(
            reference::lcm_gen_accepts(&lcm_gen, &src),
            accepted,
            "lcm-gen 1.5.3 on {body}"
        );
        let ours = lcmgen::TypeSet::from_source(std::path::Path::new("t.lcm"), &src);
        match ours {
            Ok(_) => assert!(accepted, "we accept {body}"),
            Err(e) => {
                assert!(!accepted, "we refuse {body}: {e}");
                assert!(e.to_string().contains(why), "{e}");
            }
        }
    }
    for (body, why) in [
        ("const int8_t dim = 0; int8_t arr[dim];", "must be positive"),
        (
            "const int8_t dim = -2; int8_t arr[dim];",
            "must be positive",
        ),
    ] {
        let src = format!("struct t_t {{\n {body}\n}}\n");
        assert!(reference::lcm_gen_accepts(&lcm_gen, &src), "1.5.3: {body}");
        let e = lcmgen::TypeSet::from_source(std::path::Path::new("t.lcm"), &src).unwrap_err();
        assert!(e.to_string().contains(why), "{e}");
    }
}
