//! PNG and JPEG in and out (feature `io`). 8- and 16-bit, gray or colour, with or without alpha
//! (alpha is dropped). Values come back in their file encoding, scaled to [0, 1].

use super::camera::check_size;
use super::files;
use super::image::RgbImage;
use crate::error::{Error, Result};
use image::{ImageReader, Limits};
use std::path::Path;

fn data_error(path: &Path, field: &str, msg: impl Into<String>) -> Error {
    Error::Data { file: path.display().to_string(), field: field.into(), msg: msg.into() }
}

/// The size an image file declares in its header, checked against the limits
/// ([`check_size`]) before anything is decoded (a 300 KB PNG can declare 18000 x 18000).
pub fn image_size(path: &Path, field: &str) -> Result<(u32, u32)> {
    let (w, h) = reader(path, field)?
        .into_dimensions()
        .map_err(|e| data_error(path, field, format!("cannot read image header: {e}")))?;
    check_size(u64::from(w), u64::from(h)).map_err(|m| data_error(path, field, format!("image {m}")))?;
    Ok((w, h))
}

fn reader(path: &Path, field: &str) -> Result<ImageReader<std::io::BufReader<std::fs::File>>> {
    if let Some(p) = files::regular_file_problem(path) {
        return Err(data_error(path, field, p));
    }
    ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| data_error(path, field, format!("cannot open image: {e}")))
}

/// Decodes an image that must be `size` pixels, with the decoder held to that size and to the
/// memory it needs (16 bytes a pixel covers every format read here).
fn decode(path: &Path, field: &str, size: (u32, u32)) -> Result<image::DynamicImage> {
    let declared = image_size(path, field)?;
    if declared != size {
        return Err(data_error(
            path,
            field,
            format!("image is {}x{}, expected {}x{}", declared.0, declared.1, size.0, size.1),
        ));
    }
    let mut r = reader(path, field)?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(size.0);
    limits.max_image_height = Some(size.1);
    limits.max_alloc = Some(16 * u64::from(size.0) * u64::from(size.1) + (1 << 20));
    r.limits(limits);
    r.decode().map_err(|e| data_error(path, field, format!("cannot decode image: {e}")))
}

/// Loads an RGB image that must be `size` pixels (see [`image_size`]).
pub fn load_rgb(path: &Path, field: &str, size: (u32, u32)) -> Result<RgbImage> {
    let rgb = decode(path, field, size)?.into_rgb32f();
    let (width, height) = rgb.dimensions();
    Ok(RgbImage { width, height, data: rgb.into_raw() })
}

/// Loads a single-channel 16-bit PNG of `size` pixels as raw integer values. 8-bit depth is
/// refused: rescaling it to 16 bits (x 257) or reading 0..255 steps would both be silently
/// wrong depth.
pub fn load_gray16(path: &Path, field: &str, size: (u32, u32)) -> Result<(u32, u32, Vec<u16>)> {
    let img = decode(path, field, size)?;
    match img.color() {
        image::ColorType::L16 => {}
        image::ColorType::L8 => {
            return Err(data_error(
                path,
                field,
                "depth is an 8-bit image; depth must be a 16-bit single-channel PNG (value x depth_unit_scale_factor)",
            ))
        }
        c => return Err(data_error(path, field, format!("depth must be a 16-bit single-channel image, found {c:?}"))),
    }
    let g = img.into_luma16();
    let (w, h) = g.dimensions();
    Ok((w, h, g.into_raw()))
}

/// Writes an 8-bit RGB PNG (values clamped to [0, 1] and rounded), atomically.
pub fn save_rgb8(path: &Path, img: &RgbImage) -> Result<()> {
    let bytes: Vec<u8> = img.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    save_png(path, &bytes, img.width, img.height, image::ExtendedColorType::Rgb8)
}

/// Writes a 16-bit single-channel PNG, atomically.
pub fn save_gray16(path: &Path, width: u32, height: u32, values: &[u16]) -> Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    save_png(path, &bytes, width, height, image::ExtendedColorType::L16)
}

/// Encodes a PNG in memory (`bytes` as the encoder takes them: 16-bit samples native-endian)
/// and replaces `path` with it ([`files::write_atomic`]).
fn save_png(path: &Path, bytes: &[u8], width: u32, height: u32, color: image::ExtendedColorType) -> Result<()> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(bytes, width, height, color)
        .map_err(|e| data_error(path, "output", format!("cannot encode PNG: {e}")))?;
    files::write_atomic(path, &png)
}
