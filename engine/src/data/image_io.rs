//! PNG and JPEG in and out (feature `io`). 8- and 16-bit, gray or colour, with or without alpha
//! (alpha is dropped). Values come back in their file encoding, scaled to [0, 1].

use super::image::RgbImage;
use crate::error::{Error, Result};
use std::path::Path;

fn data_error(path: &Path, field: &str, msg: impl Into<String>) -> Error {
    Error::Data { file: path.display().to_string(), field: field.into(), msg: msg.into() }
}

/// Loads an RGB image.
pub fn load_rgb(path: &Path, field: &str) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| data_error(path, field, format!("cannot read image: {e}")))?;
    let rgb = img.to_rgb32f();
    let (width, height) = rgb.dimensions();
    Ok(RgbImage { width, height, data: rgb.into_raw() })
}

/// Loads a single-channel 16-bit (or 8-bit) PNG as raw integer values.
pub fn load_gray16(path: &Path, field: &str) -> Result<(u32, u32, Vec<u16>)> {
    let img = image::open(path).map_err(|e| data_error(path, field, format!("cannot read depth image: {e}")))?;
    if img.color().channel_count() != 1 {
        return Err(data_error(path, field, format!("depth must be a single-channel image, found {:?}", img.color())));
    }
    let g = img.to_luma16();
    let (w, h) = g.dimensions();
    Ok((w, h, g.into_raw()))
}

/// Writes an 8-bit RGB PNG (values clamped to [0, 1] and rounded).
pub fn save_rgb8(path: &Path, img: &RgbImage) -> Result<()> {
    let bytes: Vec<u8> = img.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    image::save_buffer(path, &bytes, img.width, img.height, image::ColorType::Rgb8)
        .map_err(|e| data_error(path, "output", format!("cannot write PNG: {e}")))
}

/// Writes a 16-bit single-channel PNG.
pub fn save_gray16(path: &Path, width: u32, height: u32, values: &[u16]) -> Result<()> {
    let buf: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
        image::ImageBuffer::from_raw(width, height, values.to_vec())
            .ok_or_else(|| data_error(path, "output", "buffer size does not match the image size"))?;
    buf.save(path).map_err(|e| data_error(path, "output", format!("cannot write PNG: {e}")))
}
