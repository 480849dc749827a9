//! Property tests of the generated codecs: round trips for every generated type, and hostile
//! bytes never panic.

use lcm::{DecodeError, EncodeError, Message, Random, SplitMix64};
use lcmtypes::telestudy::{GraspPlanT, HandPoseT};
use proptest::prelude::*;
use telestudy_tests::torture_types::torture::{MultidimT, SharedLenT, TreeT};
use telestudy_tests::{lcm15_types, torture_types};

/// Every generated type: the catalogue, the torture set, the LCM 1.5 constructs.
fn every_type() -> impl Iterator<Item = &'static (&'static str, u64)> {
    lcmtypes::TYPES
        .iter()
        .chain(torture_types::TYPES)
        .chain(lcm15_types::TYPES)
}

fn all_types() -> Vec<&'static str> {
    every_type().map(|(n, _)| *n).collect()
}

fn random_encoded(name: &str, seed: u64, depth: u32) -> Vec<u8> {
    lcmtypes::random_encoded(name, seed, depth)
        .or_else(|| torture_types::random_encoded(name, seed, depth))
        .or_else(|| lcm15_types::random_encoded(name, seed, depth))
        .expect("known type")
        .expect("random values encode")
}

fn reencode(name: &str, bytes: &[u8]) -> Result<Vec<u8>, lcm::Error> {
    lcmtypes::reencode(name, bytes)
        .or_else(|| torture_types::reencode(name, bytes))
        .or_else(|| lcm15_types::reencode(name, bytes))
        .expect("known type")
}

proptest! {
    /// decode(encode(v)) encodes to the same bytes, for every type.
    #[test]
    fn every_type_round_trips(seed in any::<u64>(), depth in 0u32..4) {
        for name in all_types() {
            let bytes = random_encoded(name, seed, depth);
            let again = reencode(name, &bytes).map_err(|e| TestCaseError::fail(format!("{name}: {e:?}")))?;
            prop_assert_eq!(&again, &bytes, "{}", name);
        }
    }

    /// Values, not only bytes: decode(encode(v)) == v (random values carry no NaN).
    #[test]
    fn values_round_trip(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let h = HandPoseT::random(&mut rng, 2);
        prop_assert_eq!(HandPoseT::decode(&h.encode().unwrap()).unwrap(), h);
        let g = GraspPlanT::random(&mut rng, 2);
        prop_assert_eq!(GraspPlanT::decode(&g.encode().unwrap()).unwrap(), g);
        let t = TreeT::random(&mut rng, 3);
        prop_assert_eq!(TreeT::decode(&t.encode().unwrap()).unwrap(), t);
        let m = MultidimT::random(&mut rng, 2);
        prop_assert_eq!(MultidimT::decode(&m.encode().unwrap()).unwrap(), m);
    }

    /// Every strict prefix of a message is refused as truncated; never a panic.
    #[test]
    fn truncations_are_errors(seed in any::<u64>(), cut in any::<prop::sample::Index>()) {
        for name in all_types() {
            let bytes = random_encoded(name, seed, 2);
            let n = cut.index(bytes.len());
            match reencode(name, &bytes[..n]) {
                Err(lcm::Error::Decode(DecodeError::Truncated { .. })) => {}
                other => prop_assert!(false, "{name} cut at {n}/{}: {other:?}", bytes.len()),
            }
        }
    }

    /// Arbitrary bytes behind a valid fingerprint, and flipped bits: an error or a value, never
    /// a panic. Whatever decodes re-encodes to the input up to booleans (any non-zero byte is
    /// true, as in liblcm's decoders, and encodes as 1), and re-encoding is then a fixed point.
    #[test]
    fn hostile_bytes_never_panic(seed in any::<u64>(), junk in prop::collection::vec(any::<u8>(), 0..200), flip in any::<prop::sample::Index>()) {
        for (name, fp) in every_type() {
            let mut bytes = fp.to_be_bytes().to_vec();
            bytes.extend(&junk);
            let mut valid = random_encoded(name, seed, 2);
            let i = flip.index(valid.len());
            valid[i] ^= 0x5a;
            for input in [bytes, valid] {
                if let Ok(again) = reencode(name, &input) {
                    prop_assert_eq!(again.len(), input.len());
                    prop_assert_eq!(reencode(name, &again).unwrap(), again);
                }
            }
        }
    }
}

#[test]
fn wrong_fingerprint_and_trailing_bytes_are_refused() {
    let h = HandPoseT::default();
    let mut bytes = h.encode().unwrap();
    assert_eq!(
        GraspPlanT::decode(&bytes),
        Err(DecodeError::Fingerprint {
            expected: GraspPlanT::FINGERPRINT,
            found: HandPoseT::FINGERPRINT
        })
    );
    bytes.push(0);
    assert_eq!(
        HandPoseT::decode(&bytes),
        Err(DecodeError::TrailingBytes { count: 1 })
    );
    assert!(matches!(
        HandPoseT::decode(&bytes[..5]),
        Err(DecodeError::Truncated { .. })
    ));
}

#[test]
fn encode_refuses_inconsistent_data() {
    let mut h = HandPoseT::default();
    h.fingers.pop();
    assert_eq!(
        h.encode(),
        Err(EncodeError::LengthMismatch {
            field: "fingers",
            expected: 5,
            actual: 4
        })
    );
    let mut s = SharedLenT {
        n: 2,
        ..Default::default()
    };
    s.a = vec![1.0, 2.0];
    s.b = vec!["x".into(), "y".into()];
    s.c = vec![true];
    assert_eq!(
        s.encode(),
        Err(EncodeError::LengthMismatch {
            field: "c",
            expected: 2,
            actual: 1
        })
    );
    let s = SharedLenT {
        n: -1,
        ..Default::default()
    };
    assert_eq!(
        s.encode(),
        Err(EncodeError::NegativeLength {
            field: "a",
            value: -1
        })
    );
    let e = lcmtypes::telestudy::EstopT {
        source: "a\0b".into(),
        ..Default::default()
    };
    assert_eq!(e.encode(), Err(EncodeError::StringNul { field: "source" }));
}

#[test]
fn hostile_lengths_do_not_allocate_before_failing() {
    // n = 2^31-1 elements announced, none sent: refused at once, nothing allocated for them.
    let mut bytes = torture_types::torture::BytesT::FINGERPRINT
        .to_be_bytes()
        .to_vec();
    bytes.extend(i32::MAX.to_be_bytes());
    assert!(matches!(
        torture_types::torture::BytesT::decode(&bytes),
        Err(DecodeError::TooManyElements { field: "data", .. })
    ));
    // A length that fits the element budget but not the bytes: truncated.
    let mut bytes = torture_types::torture::BytesT::FINGERPRINT
        .to_be_bytes()
        .to_vec();
    bytes.extend(20i32.to_be_bytes());
    bytes.extend([1u8; 10]);
    assert!(matches!(
        torture_types::torture::BytesT::decode(&bytes),
        Err(DecodeError::Truncated { .. })
    ));
    let mut bytes = SharedLenT::FINGERPRINT.to_be_bytes().to_vec();
    bytes.extend((-5i16).to_be_bytes());
    assert_eq!(
        SharedLenT::decode(&bytes),
        Err(DecodeError::NegativeLength {
            field: "a",
            value: -5
        })
    );
    // rows = 2^31-1 of cols = 0: every row is zero bytes on the wire, so only the element
    // budget stops 2^31 empty vectors (48 GiB) from being built out of 16 bytes.
    let mut bytes = MultidimT::FINGERPRINT.to_be_bytes().to_vec();
    bytes.extend(i32::MAX.to_be_bytes());
    bytes.extend(0i32.to_be_bytes());
    assert!(matches!(
        MultidimT::decode(&bytes),
        Err(DecodeError::TooManyElements { field: "m", .. })
    ));
}

/// A tree nested deeper than the decoder follows is refused, not a stack overflow.
#[test]
fn deep_recursion_is_refused() {
    fn chain(depth: usize) -> Vec<u8> {
        let mut bytes = TreeT::FINGERPRINT.to_be_bytes().to_vec();
        for _ in 0..depth {
            bytes.extend(1i32.to_be_bytes()); // label: "" (length 1, NUL)
            bytes.push(0);
            bytes.extend(1i32.to_be_bytes()); // one child
        }
        bytes.extend(1i32.to_be_bytes());
        bytes.push(0);
        bytes.extend(0i32.to_be_bytes());
        bytes
    }
    let ok = TreeT::decode(&chain(lcm::codec::MAX_DEPTH as usize - 1)).unwrap();
    assert_eq!(ok.num_children, 1);
    assert_eq!(
        TreeT::decode(&chain(100_000)),
        Err(DecodeError::TooDeep {
            max: lcm::codec::MAX_DEPTH
        })
    );
}

#[test]
fn defaults_are_valid_messages_and_constants_are_exposed() {
    for name in all_types() {
        // depth 0: every variable array empty, fixed arrays filled.
        let bytes = random_encoded(name, 1, 0);
        assert_eq!(reencode(name, &bytes).unwrap(), bytes);
    }
    let d = MultidimT::default();
    assert_eq!(d.fixed, vec![vec![0i8; 3]; 2]);
    assert_eq!(MultidimT::decode(&d.encode().unwrap()).unwrap(), d);
    use torture_types::torture::ConstsT;
    assert_eq!(ConstsT::SMALL, -128i8);
    assert_eq!(ConstsT::MID, 0x7fff_i16);
    assert_eq!(ConstsT::BIG, i32::MIN);
    assert_eq!(ConstsT::HUGE, i64::MAX);
    assert_eq!(ConstsT::FL, 1.5e-3_f32);
    assert_eq!(ConstsT::DB, -2.25);
    let c = ConstsT {
        r#type: 3,
        ..Default::default()
    };
    assert_eq!(ConstsT::decode(&c.encode().unwrap()).unwrap().r#type, 3);
    assert_eq!(lcmtypes::telestudy::TrialControlT::PHASE_ABORT, 4);
}
