//! `telestudy tracker …`: the depth camera's set-up: the marker to print, the camera's place
//! in the table frame, recording the camera. The bridge does the camera and OpenCV; the
//! geometry is `rig::calibration`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::Subcommand;
use orchestrator::camera::{python, Bridge};
use rig::calibration::{calibrate, Calibration, Check, Rigid};
use rig::camera::BridgeLine;
use rig::depth::Intrinsics;

#[derive(Debug, Subcommand)]
pub enum TrackerCommand {
    /// Write an ArUco marker as a PNG to print at a stated size.
    Marker {
        /// PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// The printed marker's side (the black square), millimetres.
        #[arg(long, default_value_t = 100.0, value_parser = positive_mm)]
        size_mm: f64,
        /// The printer's resolution, dots per inch.
        #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u32).range(72..=2400))]
        dpi: u32,
        #[command(flatten)]
        marker: MarkerArgs,
        #[arg(long)]
        python: Option<PathBuf>,
    },
    /// Put the camera in the table frame from the printed marker lying flat on the table at a
    /// measured place; check it (reprojection, the depth against the marker's plane) and write
    /// the calibration file the tracker reads.
    Calibrate {
        /// realsense, a recorded folder, or a RealSense recording (.db3 / .bag).
        #[arg(long, default_value = "realsense")]
        input: String,
        /// The printed marker's side (the black square, as measured), metres.
        #[arg(long, value_parser = positive_m)]
        marker_size: f64,
        /// The marker's centre on the table, "X,Y" metres in the table frame (the robot's base
        /// at the origin, x right, y away from the operator; the cup stands at 0,0.45).
        #[arg(long, value_parser = parse_xy)]
        marker_at: (f64, f64),
        /// The angle from the table's x to the marker's x (its printed rightward edge), degrees
        /// counter-clockwise seen from above.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        marker_yaw: f64,
        #[command(flatten)]
        marker: MarkerArgs,
        /// Frames to look at (the corners are the median over those showing the marker).
        #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=10_000))]
        frames: u32,
        /// Calibration file to write (replaced if it exists).
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        python: Option<PathBuf>,
    },
    /// Record a live RealSense (or convert a RealSense recording, as fast as it reads, each
    /// frame keeping its recorded timestamp) into a folder (colour + 16-bit depth aligned to
    /// it + intrinsics) that `node tracker --source camera --input DIR` plays back.
    Record {
        /// realsense, or a RealSense recording (.db3 / .bag) to convert.
        #[arg(long, default_value = "realsense")]
        input: String,
        /// Folder to create (must not exist).
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many frames; default: until Ctrl-C.
        #[arg(long)]
        frames: Option<u32>,
        #[arg(long)]
        python: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, clap::Args)]
pub struct MarkerArgs {
    /// The marker's id in its dictionary.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..1000))]
    pub marker_id: u32,
    /// OpenCV's ArUco dictionary, without DICT_ (4X4_50, 5X5_100, …).
    #[arg(long, default_value = "4X4_50")]
    pub dictionary: String,
}

fn positive_mm(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (10.0..=1000.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a size in [10, 1000] mm")),
    }
}

fn positive_m(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.01..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a size in [0.01, 1] m")),
    }
}

fn parse_xy(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("{s:?} is not \"X,Y\" in metres (each within 10 m)");
    let (x, y) = s.split_once(',').ok_or_else(bad)?;
    let v = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && v.abs() <= 10.0)
    };
    Ok((v(x).ok_or_else(bad)?, v(y).ok_or_else(bad)?))
}

pub fn run(command: TrackerCommand) -> anyhow::Result<()> {
    match command {
        TrackerCommand::Marker {
            out,
            size_mm,
            dpi,
            marker,
            python: py,
        } => {
            let pixels = (size_mm / 25.4 * f64::from(dpi)).round() as u32;
            let args = [
                "marker".to_string(),
                "--dictionary".into(),
                marker.dictionary,
                "--id".into(),
                marker.marker_id.to_string(),
                "--pixels".into(),
                pixels.to_string(),
                "--out".into(),
                out.display().to_string(),
            ];
            let (bridge, _lines) = Bridge::spawn(&python(py.as_deref())?, &args)?;
            bridge.wait()?;
            let whole = size_mm * (1.0 + 2.0 / 6.0);
            outln!(
                "wrote {}: print it at {dpi} dpi, scale 100 % (the image is {whole:.0} mm wide with its white margin); the black square must measure {size_mm:.1} mm: measure it and pass what you measure as --marker-size",
                out.display()
            );
            Ok(())
        }
        TrackerCommand::Calibrate {
            input,
            marker_size,
            marker_at,
            marker_yaw,
            marker,
            frames,
            out,
            python: py,
        } => {
            let args = [
                "detect".to_string(),
                "--input".into(),
                input.clone(),
                "--dictionary".into(),
                marker.dictionary.clone(),
                "--id".into(),
                marker.marker_id.to_string(),
                "--frames".into(),
                frames.to_string(),
            ];
            let (bridge, lines) = Bridge::spawn(&python(py.as_deref())?, &args)?;
            let mut k: Option<Intrinsics> = None;
            let mut seen = Vec::new();
            for (n, line) in lines.iter().enumerate() {
                match serde_json::from_str::<BridgeLine>(&line)
                    .with_context(|| format!("the bridge's line {}", n + 1))?
                {
                    BridgeLine::Intrinsics(line) => k = Some(line.check()?),
                    BridgeLine::Markers(m) => seen.push(m),
                    BridgeLine::Frame { .. } => bail!("the bridge sent a tracking frame"),
                }
            }
            bridge.wait()?;
            let k = k.ok_or(rig::calibration::CalibrationError::NoIntrinsics)?;
            let on_table = Rigid::on_table(marker_at.0, marker_at.1, marker_yaw.to_radians());
            let c = calibrate(&k, &seen, marker_size, &on_table)?;
            let check = Check {
                made: chrono::Local::now().to_rfc3339(),
                marker_id: i64::from(marker.marker_id),
                marker_size_m: marker_size,
                marker_at_m: [marker_at.0, marker_at.1],
                marker_yaw_deg: marker_yaw,
                frames: c.used,
                reprojection_rms_px: c.reprojection_rms_px,
                plane_median_mm: c.plane.median.map(|m| m * 1000.0),
                plane_samples: c.plane.samples,
            };
            let file = Calibration::new(&c.camera_to_table, Some(check));
            write_file(&out, &file.to_toml())?;
            let at = c.camera_to_table.apply([0.0; 3]);
            outln!(
                "marker {} in {} of {} frames; reprojection {:.2} px RMS",
                marker.marker_id,
                c.used,
                c.frames,
                c.reprojection_rms_px
            );
            match c.plane.median {
                Some(m) => outln!(
                    "depth within {:.1} mm of the marker's plane (median of {} samples)",
                    m * 1000.0,
                    c.plane.samples
                ),
                None => outln!(
                    "depth NOT checked: {} of {} samples on the marker were valid (a print the depth camera does not see; check the table's depth in `node tracker`)",
                    c.plane.samples,
                    c.plane.total
                ),
            }
            outln!(
                "camera at ({:.3}, {:.3}, {:.3}) m in the table frame; wrote {}",
                at[0],
                at[1],
                at[2],
                out.display()
            );
            Ok(())
        }
        TrackerCommand::Record {
            input,
            out,
            frames,
            python: py,
        } => {
            if out.exists() {
                bail!("{} exists: record into a new folder", out.display());
            }
            let mut args = vec![
                "record".to_string(),
                "--input".into(),
                input,
                "--out".into(),
                out.display().to_string(),
            ];
            if let Some(n) = frames {
                args.extend(["--frames".into(), n.to_string()]);
            }
            let (bridge, _lines) = Bridge::spawn(&python(py.as_deref())?, &args)?;
            bridge.wait()?;
            outln!("recorded into {}", out.display());
            Ok(())
        }
    }
}

/// Written beside, then renamed: a reader never sees half a calibration.
fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension("toml.part");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
