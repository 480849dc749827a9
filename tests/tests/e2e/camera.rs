//! The depth camera's tracker end to end, without a camera: a synthetic clip (a model hand
//! moving along a known path, its landmarks projected through known intrinsics, a rendered
//! depth image with noise, holes and flying pixels at the hand's edge, frames with the hand
//! lost and frames with no depth) is written as a recorded folder and, through pyrealsense2's
//! software_device and recorder, as a real `.bag`; each goes through the camera bridge and
//! `telestudy node tracker --source camera` onto HAND_POSE over multicast, and must give the
//! known hand back. MediaPipe's detector needs a real hand, so the clip carries its landmarks
//! (with noise: 0.3 px on the image, 0.3 mm on the metric landmarks).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{Lcm, RawMessage};
use lcmtypes::channels;
use lcmtypes::telestudy::HandPoseT;
use rig::calibration::Calibration;
use rig::geometry::{add3, angle_between, norm3, rotate, sub3, Quat};
use rig::landmarks::{model_hand, FIST_FINGER};
use rig::random::SplitMix64;
use rig::synthetic_camera::{Faults, SyntheticCamera};
use telestudy_tests::camera::{camera_python, new_folder, read_png, write_frame};
use telestudy_tests::fixtures::succeeded;
use telestudy_tests::harness::{telestudy_bin, workspace_root};
use telestudy_tests::multicast_test;

const FRAMES: usize = 60;
const NO_HAND: std::ops::Range<usize> = 20..25;
const NO_DEPTH: std::ops::Range<usize> = 40..43;

/// The hand of frame `i`: orientation, position (the model's `at`), finger bend per joint.
fn path(cam: &SyntheticCamera, i: usize) -> (Quat, [f64; 3], f64) {
    let t = i as f64 / (FRAMES - 1) as f64;
    let q = cam.facing(1.5 * t - 0.5, (35.0 * t).to_radians());
    let at = [
        -0.08 + 0.16 * t,
        0.28 + 0.12 * t,
        0.10 + 0.08 * (3.0 * t).sin(),
    ];
    (q, at, 0.45 * t)
}

/// The clip as a recorded folder, its landmarks file and the calibration; the truth per frame
/// (`None` where the hand is lost or the depth missing).
struct Clip {
    dir: PathBuf,
    landmarks: PathBuf,
    calibration: PathBuf,
    truth: Vec<Option<([f64; 3], Quat, f64)>>,
}

fn write_clip(root: &Path) -> Clip {
    let cam = SyntheticCamera::over_table();
    let k = cam.k;
    let dir = root.join("clip");
    new_folder(&dir, &k);
    let mut frames = String::from("frame,utime\n");
    let mut landmarks = String::new();
    let mut truth = Vec::new();
    let mut rng = SplitMix64::new(18);
    for i in 0..FRAMES {
        let (q, at, bend) = path(&cam, i);
        let table = model_hand(q, at, bend, false);
        let seen = !NO_HAND.contains(&i);
        let mut depth = cam.depth(seen.then_some(&table[..]), Faults::default(), &mut rng);
        if NO_DEPTH.contains(&i) {
            depth.fill(0);
        }
        let hand = seen.then(|| {
            // Landmarks are not exact: 0.3 px on the image, 0.3 mm in the world (enough to
            // see that nothing depends on exact ones; at 1 mm, the worst single frame of the
            // clip is 4° and 0.12 off: the tracker does not smooth).
            let h = cam.noisy_hand(&table, false, (0.3, 0.0003), &mut rng);
            serde_json::json!({"label": h.label, "score": h.score, "pixels": h.pixels, "world": h.world})
        });
        landmarks.push_str(&serde_json::json!({"frame": i, "hand": hand}).to_string());
        landmarks.push('\n');
        frames.push_str(&format!(
            "{i},{}\n",
            1_700_000_000_000_000i64 + i as i64 * 33_333
        ));
        // The colour image is not looked at (the landmarks are given): the depth as grey.
        let grey: Vec<u8> = depth.iter().map(|d| (*d / 8) as u8).collect();
        write_frame(&dir, i, &k, &grey, &depth);
        let palm = add3(at, rotate(q, [0.0, 0.064, 0.0]));
        truth.push((seen && !NO_DEPTH.contains(&i)).then_some((palm, q, 3.0 * bend / FIST_FINGER)));
    }
    fs::write(dir.join("frames.csv"), frames).unwrap();
    let landmarks_file = root.join("landmarks.jsonl");
    fs::write(&landmarks_file, landmarks).unwrap();
    let calibration = root.join("camera.toml");
    fs::write(
        &calibration,
        Calibration::new(&cam.camera_to_table, None).to_toml(),
    )
    .unwrap();
    Clip {
        dir,
        landmarks: landmarks_file,
        calibration,
        truth,
    }
}

/// Runs the camera tracker on `input` and returns its HAND_POSE samples (what it says of the
/// clip's frames, in order; samples saying the camera went quiet are left out) and its stderr.
fn track(url: &str, clip: &Clip, input: &Path) -> (Vec<HandPoseT>, String) {
    let lcm = Lcm::new(Some(url)).unwrap();
    let seen: Arc<Mutex<Vec<RawMessage>>> = Arc::default();
    let s = Arc::clone(&seen);
    let _sub = lcm
        .subscribe_raw(channels::HAND_POSE, move |m| s.lock().unwrap().push(m))
        .unwrap();
    let mut child = Command::new(telestudy_bin())
        .args([
            "node",
            "tracker",
            "--source",
            "camera",
            "--lcm-url",
            url,
            "--input",
        ])
        .arg(input)
        .arg("--calibration")
        .arg(&clip.calibration)
        .arg("--landmarks")
        .arg(&clip.landmarks)
        .arg("--python")
        .arg(camera_python())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let samples = || -> Vec<HandPoseT> {
        seen.lock()
            .unwrap()
            .iter()
            .map(|m| lcmtypes::decode_hand_pose(&m.data).unwrap())
            .filter(|h| h.lost != HandPoseT::LOST_STALE)
            .collect()
    };
    // A hang guard, not a measurement.
    let give_up = std::time::Instant::now() + Duration::from_secs(120);
    let mut ended = false;
    while samples().len() < FRAMES && std::time::Instant::now() < give_up {
        // The tracker has ended and what it sent has been taken: nothing more will come.
        let arrived = lcm.handle_timeout(Duration::from_millis(200)).unwrap();
        if ended && !arrived {
            break;
        }
        ended = child.try_wait().unwrap().is_some();
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "tracker failed: {stderr}");
    (samples(), stderr)
}

fn check(clip: &Clip, got: &[HandPoseT], stderr: &str) {
    assert_eq!(got.len(), FRAMES, "one sample per frame: {stderr}");
    let (mut worst_p, mut worst_q, mut worst_f) = (0.0f64, 0.0f64, 0.0f64);
    for (i, (h, truth)) in got.iter().zip(&clip.truth).enumerate() {
        match truth {
            None => {
                assert!(!h.tracking, "frame {i} published as tracked");
                let want = if NO_HAND.contains(&i) {
                    HandPoseT::LOST_NO_HAND
                } else {
                    HandPoseT::LOST_NO_DEPTH
                };
                assert_eq!(h.lost, want, "frame {i}");
            }
            Some((palm, q, closure)) => {
                assert!(
                    h.tracking && h.lost == HandPoseT::LOST_NONE,
                    "frame {i}: {stderr}"
                );
                let p: [f64; 3] = std::array::from_fn(|k| h.position[k]);
                let o: Quat = std::array::from_fn(|k| h.orientation[k]);
                worst_p = worst_p.max(norm3(sub3(p, *palm)));
                worst_q = worst_q.max(angle_between(o, *q).to_degrees());
                for f in &h.fingers[1..] {
                    worst_f = worst_f.max((f64::from(*f) - closure).abs());
                }
            }
        }
    }
    eprintln!(
        "worst: position {:.2} mm, orientation {worst_q:.2}°, closure {worst_f:.3}",
        worst_p * 1e3
    );
    assert!(worst_p < 0.005, "position off by {worst_p} m");
    assert!(worst_q < 3.0, "orientation off by {worst_q}°");
    assert!(worst_f < 0.05, "closure off by {worst_f}");
    // The tracker's own numbers: every frame counted, the lost ones by reason.
    assert!(stderr.contains(&format!("frames={FRAMES} ")), "{stderr}");
    assert!(
        stderr.contains("no_hand=5") && stderr.contains("no_depth=3"),
        "{stderr}"
    );
}

#[test]
fn a_recorded_folder_gives_the_known_hand_on_hand_pose() {
    multicast_test!(|net| {
        let tmp = tempfile::tempdir().unwrap();
        let clip = write_clip(tmp.path());
        let (got, stderr) = track(&net.url, &clip, &clip.dir);
        check(&clip, &got, &stderr);
    });
}

/// The clip as a RealSense recording (pyrealsense2 2.59's recorder writes rosbag2, which it
/// names .db3).
fn bag_of(clip: &Clip, dir: &Path) -> PathBuf {
    let bag = dir.join("clip.db3");
    succeeded(
        Command::new(camera_python())
            .arg(workspace_root().join("tests/fixtures/folder_to_bag.py"))
            .arg(&clip.dir)
            .arg(&bag),
    );
    bag
}

/// A recording read on a machine that stalls for half a second after every `start` call
/// into librealsense still gives every frame, in order, each with its depth: the playback
/// does not run ahead of its reader. (A pipeline starts its playback in real time: during
/// the stall it plays the clip to a one-frameset queue, and the reader gets its last frames.)
#[test]
fn a_recording_read_on_a_stalling_machine_gives_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = write_clip(tmp.path());
    let bag = bag_of(&clip, tmp.path());
    let out = Command::new(camera_python())
        .arg(workspace_root().join("tests/fixtures/stalled_librealsense.py"))
        .arg(workspace_root().join("scripts/camera_bridge.py"))
        .arg(&bag)
        .arg("0.5")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let want: Vec<String> = (0..FRAMES).map(|n| format!("{n} depth")).collect();
    let got: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(got, want, "{stderr}");
}

#[test]
fn a_realsense_bag_gives_the_known_hand_on_hand_pose() {
    multicast_test!(|net| {
        let tmp = tempfile::tempdir().unwrap();
        let clip = write_clip(tmp.path());
        let bag = bag_of(&clip, tmp.path());
        let (got, stderr) = track(&net.url, &clip, &bag);
        check(&clip, &got, &stderr);
        // `tracker record` turns the recording back into a folder: the same frames with the
        // same timestamps, the same depth.
        let again = tmp.path().join("again");
        let out = succeeded(
            telestudy_tests::fixtures::telestudy(&["tracker", "record", "--input"])
                .arg(&bag)
                .arg("--out")
                .arg(&again)
                .arg("--python")
                .arg(camera_python()),
        );
        let frames = fs::read_to_string(again.join("frames.csv")).unwrap();
        let recorded = fs::read_to_string(clip.dir.join("frames.csv")).unwrap();
        assert_eq!(
            frames.lines().collect::<Vec<_>>(),
            recorded.lines().collect::<Vec<_>>(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        for i in [0, NO_HAND.start, NO_DEPTH.start, FRAMES - 1] {
            let name = format!("depth/{i:06}.png");
            // (Compared whole, reported briefly: a frame is 600 kB.)
            let same = read_png(&again.join(&name)) == read_png(&clip.dir.join(&name));
            assert!(same, "{name} differs from the frame recorded");
        }
    });
}
