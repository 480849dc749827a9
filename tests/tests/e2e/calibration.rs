//! `telestudy tracker calibrate` on synthetic views of the printed marker: the marker PNG that
//! `tracker marker` writes, rendered lying on the table at a known place through a known
//! camera (supersampled, with the table's depth and its noise), written as a recorded folder.
//! The camera's pose must come back within 2 mm and 0.5°; a blurred, cut-off or missing marker
//! must give its own clear error.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;

use nalgebra::UnitQuaternion;
use rig::calibration::{Calibration, Rigid};
use rig::random::{normal, SplitMix64};
use rig::synthetic_camera::SyntheticCamera;
use telestudy_tests::camera::{camera_python, new_folder, read_png, write_frame};
use telestudy_tests::fixtures::{s, succeeded, telestudy};

// 15 cm fits A4 with its margin (20 cm in all) and is what the README asks for.
const SIZE: f64 = 0.15;
const AT: (f64, f64) = (0.05, 0.30);
const YAW_DEG: f64 = 20.0;
const TABLE_GREY: f64 = 170.0;

/// The marker as `tracker marker` prints it: (width, grey pixels, black square's side, margin).
fn marker(dir: &Path) -> (usize, Vec<u8>, f64, f64) {
    let path = dir.join("marker.png");
    succeeded(
        telestudy(&[
            "tracker",
            "marker",
            "--out",
            s(&path),
            "--size-mm",
            "150",
            "--dpi",
            "150",
        ])
        .arg("--python")
        .arg(camera_python()),
    );
    let (colour, _, width, buf) = read_png(&path);
    assert_eq!(colour, png::ColorType::Grayscale);
    let w = width as usize;
    // 150 mm at 150 dpi; its margin is a sixth of it on each side.
    let side = (150.0f64 / 25.4 * 150.0).round();
    let margin = (side / 6.0).floor();
    assert_eq!(w as f64, side + 2.0 * margin);
    (w, buf, side, margin)
}

/// The grey image the camera sees of the marker on the table (4 x 4 samples per pixel).
fn render(cam: &SyntheticCamera, m: &(usize, Vec<u8>, f64, f64), show: bool) -> Vec<f64> {
    let (w, pixels, side, margin) = m;
    let on_table = Rigid::on_table(AT.0, AT.1, YAW_DEG.to_radians()).inverse();
    let (cw, ch) = (cam.k.width as usize, cam.k.height as usize);
    let mut out = vec![0.0; cw * ch];
    for (i, o) in out.iter_mut().enumerate() {
        let mut sum = 0.0;
        for s in 0..16 {
            let (u, v) = (
                (i % cw) as f64 + (s % 4) as f64 / 4.0 - 3.0 / 8.0,
                (i / cw) as f64 + (s / 4) as f64 / 4.0 - 3.0 / 8.0,
            );
            sum += match cam.table_point((u, v)) {
                Some(p) if show => {
                    let q = on_table.apply(p);
                    let x = margin + (q[0] / SIZE + 0.5) * side;
                    let y = margin + (0.5 - q[1] / SIZE) * side;
                    if x >= 0.0 && y >= 0.0 && (x as usize) < *w && (y as usize) < *w {
                        f64::from(pixels[y as usize * w + x as usize])
                    } else {
                        TABLE_GREY
                    }
                }
                _ => TABLE_GREY,
            };
        }
        *o = sum / 16.0;
    }
    out
}

fn blur(img: &[f64], w: usize, sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let h = img.len() / w;
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        (0..src.len())
            .map(|i| {
                let (x, y) = ((i % w) as i64, (i / w) as i64);
                (-r..=r)
                    .map(|d| {
                        let (xx, yy) = if horizontal {
                            ((x + d).clamp(0, w as i64 - 1), y)
                        } else {
                            (x, (y + d).clamp(0, h as i64 - 1))
                        };
                        src[yy as usize * w + xx as usize] * kernel[(d + r) as usize]
                    })
                    .sum::<f64>()
                    / total
            })
            .collect()
    };
    pass(&pass(img, true), false)
}

/// A recorded folder of `frames` views (each with its own sensor noise).
fn folder(root: &Path, name: &str, cam: &SyntheticCamera, grey: &[f64], frames: usize) -> PathBuf {
    let dir = root.join(name);
    let k = cam.k;
    new_folder(&dir, &k);
    let mut rng = SplitMix64::new(31);
    let to_cam = cam.camera_to_table.inverse();
    let mut csv = String::from("frame,utime\n");
    for f in 0..frames {
        let noisy: Vec<u8> = grey
            .iter()
            .map(|g| (g + 1.5 * normal(&mut rng)).round().clamp(0.0, 255.0) as u8)
            .collect();
        let depth: Vec<u16> = (0..grey.len())
            .map(|i| {
                let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
                let z = cam
                    .table_point((u, v))
                    .map(|p| to_cam.apply(p)[2] + 0.002 * normal(&mut rng))
                    .unwrap_or(0.0);
                (z / k.depth_scale).round().clamp(0.0, 65535.0) as u16
            })
            .collect();
        write_frame(&dir, f, &k, &noisy, &depth);
        csv.push_str(&format!(
            "{f},{}\n",
            1_700_000_000_000_000i64 + f as i64 * 33_333
        ));
    }
    fs::write(dir.join("frames.csv"), csv).unwrap();
    dir
}

fn calibrate(dir: &Path, out: &Path) -> Output {
    telestudy(&[
        "tracker",
        "calibrate",
        "--input",
        s(dir),
        "--marker-size",
        &SIZE.to_string(),
        "--marker-at",
        &format!("{},{}", AT.0, AT.1),
        "--marker-yaw",
        &YAW_DEG.to_string(),
        "--frames",
        "3",
        "--out",
        s(out),
    ])
    .arg("--python")
    .arg(camera_python())
    .output()
    .unwrap()
}

#[test]
fn the_marker_puts_the_camera_where_it_is() {
    let tmp = tempfile::tempdir().unwrap();
    let m = marker(tmp.path());
    let target = [AT.0, AT.1, 0.0];
    for (i, eye) in [[0.0, -0.05, 0.75], [0.3, 0.0, 0.6], [-0.2, -0.15, 0.9]]
        .into_iter()
        .enumerate()
    {
        let cam = SyntheticCamera::looking_at(eye, target);
        let dir = folder(
            tmp.path(),
            &format!("view{i}"),
            &cam,
            &render(&cam, &m, true),
            3,
        );
        let file = tmp.path().join(format!("camera{i}.toml"));
        let out = calibrate(&dir, &file);
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{said}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got = Calibration::parse(&fs::read_to_string(&file).unwrap())
            .unwrap()
            .rigid()
            .unwrap();
        let want = cam.camera_to_table;
        // The pose recovered: the marker's, and every point of the workspace around it (the
        // marker's centre, the cup's base, a hand over the table) as the tracker will map
        // it from the camera into the table frame.
        let on_table = Rigid::on_table(AT.0, AT.1, YAW_DEG.to_radians());
        let marker_mm = (got.inverse().then_after(&on_table).translation
            - want.inverse().then_after(&on_table).translation)
            .norm()
            * 1000.0;
        let mapped_mm = [[AT.0, AT.1, 0.0], [0.0, 0.45, 0.0], [0.1, 0.35, 0.15]]
            .iter()
            .map(|p| {
                let seen = want.inverse().apply(*p);
                let back = got.apply(seen);
                (0..3).map(|k| (back[k] - p[k]).powi(2)).sum::<f64>().sqrt() * 1000.0
            })
            .fold(0.0, f64::max);
        let deg = UnitQuaternion::from_rotation_matrix(&(got.rotation.inverse() * want.rotation))
            .angle()
            .to_degrees();
        let camera_mm = (got.translation - want.translation).norm() * 1000.0;
        eprintln!(
            "view {i}: marker {marker_mm:.2} mm, workspace {mapped_mm:.2} mm, {deg:.3}° (the camera itself {camera_mm:.2} mm away from where it is); {said}"
        );
        assert!(marker_mm < 2.0 && mapped_mm < 2.0 && deg < 0.5, "view {i}");
        assert!(said.contains("depth within"), "{said}");
    }
}

#[test]
fn a_blurred_cut_off_or_missing_marker_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let m = marker(tmp.path());
    let cam = SyntheticCamera::over_table();
    let sharp = render(&cam, &m, true);
    let w = cam.k.width as usize;
    // The marker's centre moved onto the image's right edge.
    let centre = cam
        .k
        .project(cam.camera_to_table.inverse().apply([AT.0, AT.1, 0.0]));
    let shift = w as i64 - centre.0.round() as i64;
    let cut: Vec<f64> = (0..sharp.len())
        .map(|i| {
            let x = (i % w) as i64 - shift;
            if x < 0 {
                TABLE_GREY
            } else {
                sharp[i - shift as usize]
            }
        })
        .collect();
    for (name, image, expect) in [
        ("blurred", blur(&sharp, w, 6.0), "blurred"),
        ("cut", cut, "cut off by the image's edge"),
        ("missing", render(&cam, &m, false), "no marker 0 in view"),
    ] {
        let dir = folder(tmp.path(), name, &cam, &image, 3);
        let file = tmp.path().join(format!("{name}.toml"));
        let out = calibrate(&dir, &file);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: calibrated anyway");
        assert!(err.contains(expect), "{name}: {err}");
        assert!(!file.exists(), "{name}: a calibration was written");
    }
}
