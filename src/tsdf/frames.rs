//! Depth-image sequences on disk: finding the frames of a folder (7-Scenes or TUM RGB-D
//! layout, detected automatically), their camera-to-world poses and the camera intrinsics,
//! decoding one 16-bit PNG depth image into metres, and decoding colour images (8-bit PNG or
//! JPEG) into RGB.
//!
//! This module owns file layouts and decoding only; fusion is `volume`'s.
//!
//! # Layouts
//! - **7-Scenes**: `frame-NNNNNN.depth.png` (millimetres, 0 and 65535 = no data),
//!   `frame-NNNNNN.pose.txt` (4×4 camera-to-world, metres), optional
//!   `frame-NNNNNN.color.{png,jpg}`, and `camera-intrinsics.txt` (a 3×3 matrix).
//! - **TUM RGB-D**: `depth.txt` (`timestamp path` per line), `groundtruth.txt`
//!   (`timestamp tx ty tz qx qy qz qw`), depth scale 5000 per metre; each depth frame takes the
//!   pose with the nearest timestamp (within 20 ms). Intrinsics from `camera-intrinsics.txt`
//!   when present, else the TUM default (fx = fy = 525, cx = 319.5, cy = 239.5).

use std::fs::{self, File};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec3, DVec4};

use crate::error::{Error, Result};

/// Pinhole camera intrinsics, in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
}

/// One depth frame of a sequence: where its image is and where the camera was.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The depth image.
    pub depth: PathBuf,
    /// The colour image, when there is one.
    pub color: Option<PathBuf>,
    /// Camera-to-world transform (metres).
    pub camera_to_world: DMat4,
}

/// A folder of frames with one camera.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// The folder's layout.
    pub layout: Layout,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Stored depth units per metre (1000 for 7-Scenes, 5000 for TUM).
    pub depth_scale: f64,
    /// The frames, in order.
    pub frames: Vec<Frame>,
}

/// Which folder layout a sequence uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Microsoft 7-Scenes (`frame-NNNNNN.depth.png` and `.pose.txt`).
    SevenScenes,
    /// TUM RGB-D (`depth.txt`, `rgb.txt`, `groundtruth.txt`).
    Tum,
}

/// A decoded depth image in metres; 0 means no measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Depth per pixel in metres, row by row (0: no measurement).
    pub metres: Vec<f32>,
}

impl DepthImage {
    /// Depth at pixel `(u, v)` (0 when outside or missing).
    pub fn at(&self, u: usize, v: usize) -> f32 {
        if u < self.width && v < self.height {
            self.metres[v * self.width + u]
        } else {
            0.0
        }
    }
}

/// An 8-bit RGB image.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Colour per pixel, row by row.
    pub rgb: Vec<[u8; 3]>,
}

/// The TUM RGB-D default camera.
pub const TUM_DEFAULT_INTRINSICS: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

/// Finds the frames in `dir`, detecting the layout.
///
/// # Errors
/// `Error::Format` when the folder has neither layout or no frame; `Error::Syntax` for a pose,
/// intrinsics or list file that does not parse (naming the file and line).
pub fn open_sequence(dir: &Path) -> Result<Sequence> {
    if dir.join("depth.txt").is_file() {
        open_tum(dir)
    } else {
        open_seven_scenes(dir)
    }
}

fn open_seven_scenes(dir: &Path) -> Result<Sequence> {
    let mut stems: Vec<String> = fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|entry| entry.ok())
        .filter_map(|entry| {
            let name = entry.file_name().to_string_lossy().into_owned();
            name.strip_suffix(".depth.png").map(str::to_string)
        })
        .collect();
    stems.sort();
    if stems.is_empty() {
        return Err(Error::format(
            dir,
            "no frames: expected frame-NNNNNN.depth.png files (7-Scenes) or depth.txt (TUM RGB-D)",
        ));
    }
    let intrinsics_path = dir.join("camera-intrinsics.txt");
    let intrinsics = read_intrinsics(&intrinsics_path)?;
    let frames = stems
        .iter()
        .map(|stem| {
            let pose_path = dir.join(format!("{stem}.pose.txt"));
            let camera_to_world = read_matrix4(&pose_path)?;
            let color = ["png", "jpg"]
                .iter()
                .map(|ext| dir.join(format!("{stem}.color.{ext}")))
                .find(|p| p.is_file());
            Ok(Frame {
                depth: dir.join(format!("{stem}.depth.png")),
                color,
                camera_to_world,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Sequence {
        layout: Layout::SevenScenes,
        intrinsics,
        depth_scale: 1000.0,
        frames,
    })
}

fn open_tum(dir: &Path) -> Result<Sequence> {
    let depth_list = read_timestamped(&dir.join("depth.txt"), 1)?;
    let poses = read_timestamped(&dir.join("groundtruth.txt"), 7)?;
    let intrinsics_path = dir.join("camera-intrinsics.txt");
    let intrinsics = if intrinsics_path.is_file() {
        read_intrinsics(&intrinsics_path)?
    } else {
        TUM_DEFAULT_INTRINSICS
    };
    let mut frames = Vec::new();
    for (stamp, fields, _) in &depth_list {
        let Some((_, pose, _)) =
            nearest(&poses, *stamp).filter(|(t, _, _)| (t - stamp).abs() < 0.02)
        else {
            continue;
        };
        let values: Vec<f64> = pose.iter().filter_map(|s| s.parse().ok()).collect();
        let [tx, ty, tz, qx, qy, qz, qw] = <[f64; 7]>::try_from(values.as_slice())
            .map_err(|_| Error::format(dir.join("groundtruth.txt"), "pose needs 7 numbers"))?;
        let rotation = DQuat::from_xyzw(qx, qy, qz, qw).normalize();
        frames.push(Frame {
            depth: dir.join(&fields[0]),
            color: None,
            camera_to_world: DMat4::from_rotation_translation(rotation, DVec3::new(tx, ty, tz)),
        });
    }
    if frames.is_empty() {
        return Err(Error::format(
            dir,
            "no depth frame of depth.txt has a ground-truth pose within 20 ms",
        ));
    }
    Ok(Sequence {
        layout: Layout::Tum,
        intrinsics,
        depth_scale: 5000.0,
        frames,
    })
}

type Timestamped = (f64, Vec<String>, u64);

/// Reads `timestamp field...` lines (comments `#` skipped), each with at least `fields` fields.
fn read_timestamped(path: &Path, fields: usize) -> Result<Vec<Timestamped>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut rows = Vec::new();
    for (index, line) in BufReader::new(file).lines().enumerate() {
        let number = index as u64 + 1;
        let line = line.map_err(|e| Error::io(path, e))?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let stamp = parts
            .next()
            .and_then(|s| s.parse::<f64>().ok())
            .ok_or_else(|| Error::syntax(path, number, "expected a timestamp"))?;
        let rest: Vec<String> = parts.map(str::to_string).collect();
        if rest.len() < fields {
            return Err(Error::syntax(
                path,
                number,
                format!(
                    "expected {fields} fields after the timestamp, found {}",
                    rest.len()
                ),
            ));
        }
        rows.push((stamp, rest, number));
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(rows)
}

fn nearest(rows: &[Timestamped], stamp: f64) -> Option<&Timestamped> {
    let i = rows.partition_point(|r| r.0 < stamp);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| rows.get(j))
        .min_by(|a, b| (a.0 - stamp).abs().total_cmp(&(b.0 - stamp).abs()))
}

/// Reads whitespace-separated numbers of a small text file.
fn read_numbers(path: &Path) -> Result<Vec<f64>> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut numbers = Vec::new();
    for (index, line) in text.lines().enumerate() {
        for word in line.split_whitespace() {
            let value = word.parse::<f64>().map_err(|_| {
                Error::syntax(path, index as u64 + 1, format!("{word:?} is not a number"))
            })?;
            numbers.push(value);
        }
    }
    Ok(numbers)
}

/// Reads a 3×3 intrinsic matrix `[fx 0 cx; 0 fy cy; 0 0 1]`.
///
/// # Errors
/// `Error::Format` when the file does not hold 9 numbers.
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics> {
    let n = read_numbers(path)?;
    if n.len() != 9 {
        return Err(Error::format(
            path,
            format!("expected a 3×3 matrix (9 numbers), found {}", n.len()),
        ));
    }
    Ok(Intrinsics {
        fx: n[0],
        fy: n[4],
        cx: n[2],
        cy: n[5],
    })
}

/// Reads a row-major 4×4 matrix.
///
/// # Errors
/// `Error::Format` when the file does not hold 16 finite numbers.
pub fn read_matrix4(path: &Path) -> Result<DMat4> {
    let n = read_numbers(path)?;
    if n.len() != 16 || n.iter().any(|v| !v.is_finite()) {
        return Err(Error::format(
            path,
            format!(
                "expected a 4×4 matrix (16 finite numbers), found {} numbers",
                n.len()
            ),
        ));
    }
    let row = |r: usize| DVec4::new(n[4 * r], n[4 * r + 1], n[4 * r + 2], n[4 * r + 3]);
    Ok(DMat4::from_cols(row(0), row(1), row(2), row(3)).transpose())
}

/// Decodes a 16-bit greyscale PNG into metres (`value / depth_scale`; 0 and 65535 are no data).
///
/// # Errors
/// `Error::Format` for a PNG that is not 16-bit greyscale or does not decode.
pub fn read_depth_png(path: &Path, depth_scale: f64) -> Result<DepthImage> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let decoder = png::Decoder::new_with_limits(BufReader::new(file), png_limits(path)?);
    let mut reader = decoder
        .read_info()
        .map_err(|e| Error::format(path, format!("bad PNG: {e}")))?;
    let info = reader.info();
    if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Grayscale {
        return Err(Error::format(
            path,
            format!(
                "a depth image must be 16-bit greyscale, this is {:?} {:?}",
                info.bit_depth, info.color_type
            ),
        ));
    }
    let (width, height) = (info.width as usize, info.height as usize);
    let mut bytes = vec![0; reader.output_buffer_size()];
    reader
        .next_frame(&mut bytes)
        .map_err(|e| Error::format(path, format!("bad PNG data: {e}")))?;
    let scale = (1.0 / depth_scale) as f32;
    let metres = bytes
        .chunks_exact(2)
        .take(width * height)
        .map(|b| match u16::from_be_bytes([b[0], b[1]]) {
            0 | u16::MAX => 0.0,
            raw => f32::from(raw) * scale,
        })
        .collect();
    Ok(DepthImage {
        width,
        height,
        metres,
    })
}

/// Decodes a colour image (8-bit PNG, grey/RGB/RGBA, or baseline JPEG) into RGB.
///
/// # Errors
/// `Error::Format` for an image that does not decode or has another pixel format.
pub fn read_color(path: &Path) -> Result<ColorImage> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    if is_png {
        read_color_png(path, BufReader::new(file))
    } else {
        read_color_jpeg(path, BufReader::new(file))
    }
}

/// The most bytes an image file of `path`'s size can decode to: deflate (PNG) expands at
/// most 1032 to 1, and a JPEG's smallest block (a DC code, about 2 bits for 64 pixels of 3
/// bytes) about 770 to 1; a header claiming more pixels is refused, not allocated for.
fn decoded_bytes_bound(path: &Path) -> Result<usize> {
    const MOST_EXPANSION: u64 = 1100;
    let size = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    Ok(
        usize::try_from(size.saturating_mul(MOST_EXPANSION).saturating_add(1 << 20))
            .unwrap_or(usize::MAX),
    )
}

fn png_limits(path: &Path) -> Result<png::Limits> {
    Ok(png::Limits {
        bytes: decoded_bytes_bound(path)?,
    })
}

fn read_color_png(path: &Path, input: BufReader<File>) -> Result<ColorImage> {
    let mut decoder = png::Decoder::new_with_limits(input, png_limits(path)?);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .map_err(|e| Error::format(path, format!("bad PNG: {e}")))?;
    let mut bytes = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut bytes)
        .map_err(|e| Error::format(path, format!("bad PNG data: {e}")))?;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => {
            return Err(Error::format(
                path,
                format!("unsupported colour PNG {other:?}"),
            ))
        }
    };
    Ok(pixels_to_rgb(
        info.width as usize,
        info.height as usize,
        &bytes,
        channels,
    ))
}

fn read_color_jpeg(path: &Path, input: BufReader<File>) -> Result<ColorImage> {
    let mut decoder = jpeg_decoder::Decoder::new(input);
    decoder.set_max_decoding_buffer_size(decoded_bytes_bound(path)?);
    let bytes = decoder
        .decode()
        .map_err(|e| Error::format(path, format!("bad JPEG: {e}")))?;
    let info = decoder
        .info()
        .ok_or_else(|| Error::format(path, "JPEG without a frame header"))?;
    let channels = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => 1,
        jpeg_decoder::PixelFormat::RGB24 => 3,
        other => {
            return Err(Error::format(
                path,
                format!("unsupported JPEG pixel format {other:?}"),
            ))
        }
    };
    Ok(pixels_to_rgb(
        usize::from(info.width),
        usize::from(info.height),
        &bytes,
        channels,
    ))
}

/// Interleaved 8-bit pixels of 1 (grey), 2 (grey, alpha), 3 (RGB) or 4 (RGBA) channels to RGB.
fn pixels_to_rgb(width: usize, height: usize, bytes: &[u8], channels: usize) -> ColorImage {
    let rgb = bytes
        .chunks_exact(channels)
        .take(width * height)
        .map(|p| {
            if channels < 3 {
                [p[0]; 3]
            } else {
                [p[0], p[1], p[2]]
            }
        })
        .collect::<Vec<_>>();
    let height = rgb.len() / width.max(1);
    ColorImage { width, height, rgb }
}

/// Writes an RGB image as an 8-bit PNG (for tests and synthetic sequences).
///
/// # Errors
/// `Error::Io` on a failed write.
pub fn write_color_png(path: &Path, image: &ColorImage) -> Result<()> {
    let mut out = crate::io::atomic::AtomicFile::create(path)?;
    {
        let mut encoder = png::Encoder::new(out.writer(), image.width as u32, image.height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .map_err(|e| Error::format(path, format!("PNG encoder: {e}")))?;
        let bytes: Vec<u8> = image.rgb.iter().flatten().copied().collect();
        writer
            .write_image_data(&bytes)
            .map_err(|e| Error::format(path, format!("PNG encoder: {e}")))?;
    }
    out.commit()
}

/// Writes a depth image (metres) as a 16-bit PNG in the given units per metre (for tests and
/// synthetic sequences).
///
/// # Errors
/// `Error::Io` on a failed write.
pub fn write_depth_png(path: &Path, image: &DepthImage, depth_scale: f64) -> Result<()> {
    let mut out = crate::io::atomic::AtomicFile::create(path)?;
    {
        let mut encoder = png::Encoder::new(out.writer(), image.width as u32, image.height as u32);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        let mut writer = encoder
            .write_header()
            .map_err(|e| Error::format(path, format!("PNG encoder: {e}")))?;
        let bytes: Vec<u8> = image
            .metres
            .iter()
            .flat_map(|&m| {
                let raw = (f64::from(m) * depth_scale).round().clamp(0.0, 65534.0) as u16;
                raw.to_be_bytes()
            })
            .collect();
        writer
            .write_image_data(&bytes)
            .map_err(|e| Error::format(path, format!("PNG encoder: {e}")))?;
    }
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_are_read_row_major() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("pose.txt");
        fs::write(&path, "1 0 0 5\n0 1 0 6\n0 0 1 7\n0 0 0 1\n").expect("write");
        let m = read_matrix4(&path).expect("parse");
        assert_eq!(m.transform_point3(DVec3::ZERO), DVec3::new(5.0, 6.0, 7.0));
    }

    #[test]
    fn bad_numbers_name_the_line() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("pose.txt");
        fs::write(&path, "1 0 0 5\n0 x 0 6\n").expect("write");
        let message = read_matrix4(&path).expect_err("must fail").to_string();
        assert!(message.contains("pose.txt:2"), "{message}");
    }

    #[test]
    fn depth_png_round_trips_in_millimetres() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("d.png");
        let image = DepthImage {
            width: 3,
            height: 2,
            metres: vec![0.0, 1.0, 1.234, 2.5, 0.001, 0.0],
        };
        write_depth_png(&path, &image, 1000.0).expect("write");
        let back = read_depth_png(&path, 1000.0).expect("read");
        assert_eq!(back.width, 3);
        for (a, b) in image.metres.iter().zip(&back.metres) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}
