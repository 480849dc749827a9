//! What the camera tests share: the camera venv's Python, and the recorded-folder format
//! (`intrinsics.json`, 8-bit colour and 16-bit depth PNGs) written and read back.

use std::fs;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use rig::depth::Intrinsics;

use crate::harness::workspace_root;

/// `.venv-camera`'s Python, which `make test` (scripts/setup.sh test) creates.
pub fn camera_python() -> PathBuf {
    let p = workspace_root().join(".venv-camera/bin/python");
    assert!(
        p.exists(),
        "{} is missing: `make test` (scripts/setup.sh test) creates .venv-camera",
        p.display()
    );
    p
}

/// A recorded folder's `intrinsics.json` and its `color/` and `depth/` folders.
pub fn new_folder(dir: &Path, k: &Intrinsics) {
    fs::create_dir_all(dir.join("color")).unwrap();
    fs::create_dir_all(dir.join("depth")).unwrap();
    fs::write(
        dir.join("intrinsics.json"),
        serde_json::json!({"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy,
            "cx": k.cx, "cy": k.cy, "depth_scale": k.depth_scale, "coeffs": [0, 0, 0, 0, 0]})
        .to_string(),
    )
    .unwrap();
}

/// Frame `n` of a folder: grey levels as 8-bit RGB, depth as 16-bit grey.
pub fn write_frame(dir: &Path, n: usize, k: &Intrinsics, grey: &[u8], depth: &[u16]) {
    let size = (k.width, k.height);
    let rgb: Vec<u8> = grey.iter().flat_map(|g| [*g; 3]).collect();
    png(
        &dir.join(format!("color/{n:06}.png")),
        size,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &rgb,
    );
    let raw: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    png(
        &dir.join(format!("depth/{n:06}.png")),
        size,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &raw,
    );
}

fn png(path: &Path, (w, h): (u32, u32), colour: png::ColorType, depth: png::BitDepth, data: &[u8]) {
    let mut e = png::Encoder::new(BufWriter::new(fs::File::create(path).unwrap()), w, h);
    e.set_color(colour);
    e.set_depth(depth);
    e.set_compression(png::Compression::Fast);
    e.write_header().unwrap().write_image_data(data).unwrap();
}

/// A PNG as decoded: its colour type, bit depth, width and samples (16-bit ones big-endian).
pub fn read_png(path: &Path) -> (png::ColorType, png::BitDepth, u32, Vec<u8>) {
    let mut r = png::Decoder::new(BufReader::new(fs::File::open(path).unwrap()))
        .read_info()
        .unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.color_type, info.bit_depth, info.width, buf)
}
