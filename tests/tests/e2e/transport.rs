//! The binding over real liblcm and UDP multicast, each test in its own network namespace.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{DecodeError, Lcm, Message, RawMessage, Received, Subscription};
use lcmtypes::channels::HAND_POSE;
use lcmtypes::telestudy::{HandPoseT, HeartbeatT};
use telestudy_tests::multicast_test;

const TICK: Duration = Duration::from_millis(100);
/// Upper bound on dispatch rounds while waiting for messages that were already sent.
const ROUNDS: usize = 100;

/// Dispatches until `done()` holds; fails the test if it never does.
fn handle_until(lcm: &Lcm, what: &str, done: impl Fn() -> bool) {
    for _ in 0..ROUNDS {
        if done() {
            return;
        }
        lcm.handle_timeout(TICK).expect("handle");
    }
    assert!(done(), "timed out waiting for {what}");
}

fn pose(seq: i64) -> HandPoseT {
    HandPoseT {
        utime: 1_000 + seq,
        seq,
        tracking: true,
        confidence: 0.5,
        position: vec![0.1, 0.2, 0.3],
        orientation: vec![1.0, 0.0, 0.0, 0.0],
        fingers: vec![0.0, 0.2, 0.4, 0.6, 0.8],
        lost: HandPoseT::LOST_NONE,
    }
}

#[test]
fn publish_and_receive_typed_and_raw() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).expect("lcm");
        assert!(lcm.fileno() >= 0);
        let got: Arc<Mutex<Vec<HandPoseT>>> = Arc::default();
        let raw: Arc<Mutex<Vec<RawMessage>>> = Arc::default();
        let g = Arc::clone(&got);
        let typed = lcm
            .subscribe(HAND_POSE, move |r: Received<HandPoseT>| {
                assert_eq!(r.channel, HAND_POSE);
                g.lock().unwrap().push(r.message.expect("valid"));
            })
            .unwrap();
        let rw = Arc::clone(&raw);
        let all = lcm
            .subscribe_raw(".*", move |m| rw.lock().unwrap().push(m))
            .unwrap();
        let sender = Lcm::new(Some(&net.url)).expect("second instance");
        for seq in 0..5 {
            sender.publish(HAND_POSE, &pose(seq)).unwrap();
        }
        sender
            .publish(
                "HEARTBEAT",
                &HeartbeatT {
                    node: "test".into(),
                    ..Default::default()
                },
            )
            .unwrap();
        handle_until(&lcm, "six messages", || raw.lock().unwrap().len() == 6);
        assert_eq!(*got.lock().unwrap(), (0..5).map(pose).collect::<Vec<_>>());
        let raw = raw.lock().unwrap();
        assert_eq!(raw[5].channel, "HEARTBEAT");
        assert_eq!(HeartbeatT::decode(&raw[5].data).unwrap().node, "test");
        assert_eq!(typed.stats().received, 5);
        assert_eq!(typed.stats().decode_errors, 0);
        assert_eq!(all.stats().received, 6);
        assert!(all.stats().bytes > 0);
    });
}

/// Channel patterns are whole-name regexes: `A|B` matches `A` and `B`, never `Axyz`.
#[test]
fn channel_patterns_are_anchored() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let got: Arc<Mutex<Vec<String>>> = Arc::default();
        let g = Arc::clone(&got);
        let _s = lcm
            .subscribe_raw("HAND_POSE|HEARTBEAT", move |m| {
                g.lock().unwrap().push(m.channel)
            })
            .unwrap();
        for c in [
            "HAND_POSEX",
            "XHEARTBEAT",
            "HAND_POSE",
            "HAND_POSE|HEARTBEAT",
            "HEARTBEAT",
        ] {
            lcm.publish_raw(c, b"x").unwrap();
        }
        handle_until(&lcm, "HEARTBEAT", || {
            got.lock().unwrap().last().map(String::as_str) == Some("HEARTBEAT")
        });
        assert_eq!(*got.lock().unwrap(), ["HAND_POSE", "HEARTBEAT"]);
    });
}

/// Garbage published on a subscribed channel, and datagrams that are not LCM at all: the
/// subscriber keeps running, counts every undecodable message, and still gets the valid ones.
#[test]
fn malformed_flood_is_counted_and_survived() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let errors: Arc<Mutex<Vec<DecodeError>>> = Arc::default();
        let valid = Arc::new(AtomicUsize::new(0));
        let (e, v) = (Arc::clone(&errors), Arc::clone(&valid));
        let sub = lcm
            .subscribe(HAND_POSE, move |r: Received<HandPoseT>| match r.message {
                Ok(_) => {
                    v.fetch_add(1, Ordering::SeqCst);
                }
                Err(err) => e.lock().unwrap().push(err),
            })
            .unwrap();
        sub.set_queue_capacity(0).unwrap();
        let sender = Lcm::new(Some(&net.url)).unwrap();
        let good = pose(1).encode().unwrap();
        let mut wrong_fp = good.clone();
        wrong_fp[0] ^= 1;
        let mut trailing = good.clone();
        trailing.push(7);
        let mut bad_len = HeartbeatT::default().encode().unwrap();
        bad_len[..8].copy_from_slice(&HandPoseT::FINGERPRINT.to_be_bytes());
        let garbage: Vec<Vec<u8>> = vec![
            Vec::new(),
            vec![0xff; 3],
            good[..good.len() - 1].to_vec(),
            wrong_fp,
            trailing,
            bad_len,
            vec![0u8; 70_000], // fragmented (LC03) and still wrong
        ];
        // Not LCM at all, and LCM headers with broken contents, straight onto the group.
        let udp = UdpSocket::bind("0.0.0.0:0").unwrap();
        udp.set_multicast_ttl_v4(0).unwrap();
        let group = format!("239.255.76.67:{}", net.port);
        let mut lc02_no_nul = b"LC02\0\0\0\x01HAND_POSE".to_vec();
        lc02_no_nul.extend([0xab; 10]);
        let lc03_bogus = b"LC03\0\0\0\x02\xff\xff\xff\xff\0\0\0\0\0\x09\0\x01HAND_POSE\0".to_vec();
        let mut sent = 0;
        for round in 0..20 {
            for g in &garbage {
                sender.publish_raw(HAND_POSE, g).unwrap();
                sent += 1;
            }
            for d in [&b"hello"[..], &lc02_no_nul, &lc03_bogus, &[0u8; 1][..]] {
                udp.send_to(d, &group).unwrap();
            }
            sender.publish(HAND_POSE, &pose(round)).unwrap();
            let want = round as usize + 1;
            handle_until(&lcm, "the valid message after the garbage", || {
                valid.load(Ordering::SeqCst) == want
            });
        }
        handle_until(&lcm, "every garbage message", || {
            errors.lock().unwrap().len() == sent
        });
        assert_eq!(sub.stats().decode_errors, sent as u64);
        assert_eq!(sub.stats().received, sent as u64 + 20);
        let errors = errors.lock().unwrap();
        assert!(errors
            .iter()
            .any(|e| matches!(e, DecodeError::Fingerprint { .. })));
        assert!(errors
            .iter()
            .any(|e| matches!(e, DecodeError::Truncated { .. })));
        assert!(errors
            .iter()
            .any(|e| matches!(e, DecodeError::TrailingBytes { count: 1 })));
    });
}

/// Dropping a subscription inside its own handler is deferred, not a buffer overrun upstream.
#[test]
fn unsubscribe_from_inside_a_handler() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let slot: Arc<Mutex<Option<Subscription>>> = Arc::default();
        let calls = Arc::new(AtomicUsize::new(0));
        let (s, c) = (Arc::clone(&slot), Arc::clone(&calls));
        let sub = lcm
            .subscribe_raw(HAND_POSE, move |_| {
                c.fetch_add(1, Ordering::SeqCst);
                drop(s.lock().unwrap().take());
            })
            .unwrap();
        *slot.lock().unwrap() = Some(sub);
        let witness = Arc::new(AtomicUsize::new(0));
        let w = Arc::clone(&witness);
        let _other = lcm
            .subscribe_raw(HAND_POSE, move |_| {
                w.fetch_add(1, Ordering::SeqCst);
            })
            .unwrap();
        for _ in 0..3 {
            lcm.publish_raw(HAND_POSE, b"x").unwrap();
        }
        handle_until(&lcm, "three messages", || {
            witness.load(Ordering::SeqCst) == 3
        });
        assert_eq!(calls.load(Ordering::SeqCst), 1);
    });
}

/// A panicking handler is caught and counted; the next message is handled normally; handling
/// from inside a handler is refused.
#[test]
fn handler_panics_and_reentrancy_are_contained() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let inner = lcm.clone();
        let seen = Arc::new(AtomicUsize::new(0));
        let reentrant = Arc::new(Mutex::new(None));
        let (s, r) = (Arc::clone(&seen), Arc::clone(&reentrant));
        let sub = lcm
            .subscribe_raw(HAND_POSE, move |m| {
                let n = s.fetch_add(1, Ordering::SeqCst);
                if n == 0 {
                    panic!("handler bug on purpose");
                }
                *r.lock().unwrap() = Some(
                    inner
                        .handle_timeout(Duration::ZERO)
                        .map_err(|e| e.to_string()),
                );
                assert_eq!(m.data, b"b");
            })
            .unwrap();
        lcm.publish_raw(HAND_POSE, b"a").unwrap();
        lcm.publish_raw(HAND_POSE, b"b").unwrap();
        handle_until(&lcm, "two messages", || seen.load(Ordering::SeqCst) == 2);
        assert_eq!(sub.stats().handler_panics, 1);
        let r = reentrant
            .lock()
            .unwrap()
            .clone()
            .expect("second handler ran");
        assert!(r.unwrap_err().contains("inside a handler"));
    });
}

#[test]
fn bad_urls_and_names_are_errors() {
    assert!(matches!(
        Lcm::new(Some("nosuchprovider://x")),
        Err(lcm::Error::Create { .. })
    ));
    assert!(matches!(
        Lcm::new(Some("udpm://a\0b")),
        Err(lcm::Error::Nul { .. })
    ));
    let lcm = Lcm::new(Some("memq://")).unwrap();
    assert!(matches!(
        lcm.publish_raw("A\0B", b""),
        Err(lcm::Error::Nul { .. })
    ));
    let mut h = pose(0);
    h.orientation.clear();
    assert!(matches!(
        lcm.publish(HAND_POSE, &h),
        Err(lcm::Error::Encode(_))
    ));
}

/// memq:// delivers in-process, in publish order: the transport of lockstep simulations.
#[test]
fn memq_delivers_in_order() {
    let lcm = Lcm::new(Some("memq://")).unwrap();
    let got: Arc<Mutex<Vec<i64>>> = Arc::default();
    let g = Arc::clone(&got);
    let _s = lcm
        .subscribe(HAND_POSE, move |r: Received<HandPoseT>| {
            g.lock().unwrap().push(r.message.unwrap().seq)
        })
        .unwrap();
    for seq in 0..10 {
        lcm.publish(HAND_POSE, &pose(seq)).unwrap();
    }
    while lcm.handle_timeout(Duration::ZERO).unwrap() {}
    assert_eq!(*got.lock().unwrap(), (0..10).collect::<Vec<_>>());
}
