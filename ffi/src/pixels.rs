//! Caller images in and out: the pixel formats of the header, row strides, and the checks
//! that keep every read and write inside the caller's buffer.

use crate::status::{invalid, Outcome};
use crate::types::snf_image;
use scatternerf::data::image::RgbImage;

/// RGB, 8 bits per channel.
pub const SNF_FORMAT_RGB8: u32 = 1;
/// RGBA, 8 bits per channel.
pub const SNF_FORMAT_RGBA8: u32 = 2;
/// BGR, 8 bits per channel.
pub const SNF_FORMAT_BGR8: u32 = 3;
/// RGB float32, encoded values.
pub const SNF_FORMAT_RGB_F32: u32 = 4;
/// One float32 per pixel.
pub const SNF_FORMAT_F32: u32 = 16;
/// Depth in millimetres, uint16.
pub const SNF_FORMAT_U16_MM: u32 = 17;

fn bytes_per_pixel(format: u32) -> Option<usize> {
    match format {
        SNF_FORMAT_RGB8 | SNF_FORMAT_BGR8 => Some(3),
        SNF_FORMAT_RGBA8 => Some(4),
        SNF_FORMAT_RGB_F32 => Some(12),
        SNF_FORMAT_F32 => Some(4),
        SNF_FORMAT_U16_MM => Some(2),
        _ => None,
    }
}

/// Checked geometry of a caller image: bytes per pixel and row stride.
struct Geometry {
    bpp: usize,
    stride: usize,
    len: usize,
}

fn geometry(img: &snf_image, what: &str, allowed: &[u32], size: (u32, u32)) -> Outcome<Geometry> {
    if !allowed.contains(&img.format) {
        return Err(invalid(format!("{what}.format {} is not one of {allowed:?} (SNF_FORMAT_*)", img.format)));
    }
    if (img.width, img.height) != size {
        return Err(invalid(format!(
            "{what} is {}x{}, expected {}x{} (the camera's size)",
            img.width, img.height, size.0, size.1
        )));
    }
    let bpp = bytes_per_pixel(img.format).unwrap_or(1);
    let row = bpp * img.width as usize;
    let stride = if img.row_stride == 0 { row } else { img.row_stride };
    if stride < row {
        return Err(invalid(format!("{what}.row_stride {stride} is less than a row ({row} bytes)")));
    }
    let align = if bpp >= 4 {
        4
    } else if bpp == 2 {
        2
    } else {
        1
    };
    if !(img.data as usize).is_multiple_of(align) || !stride.is_multiple_of(align) {
        return Err(invalid(format!("{what}: data and row_stride must be {align}-byte aligned for this format")));
    }
    let len = stride * (img.height as usize - 1) + row;
    Ok(Geometry { bpp, stride, len })
}

fn input_bytes<'a>(img: &snf_image, g: &Geometry) -> &'a [u8] {
    // SAFETY: the caller's contract: `data` points to height rows of row_stride bytes; `len`
    // stops at the end of the last row's pixels.
    unsafe { std::slice::from_raw_parts(img.data.cast::<u8>(), g.len) }
}

fn output_bytes<'a>(img: &snf_image, g: &Geometry) -> &'a mut [u8] {
    // SAFETY: as `input_bytes`, and the buffer is the caller's, writable, for this call.
    unsafe { std::slice::from_raw_parts_mut(img.data.cast::<u8>(), g.len) }
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_ne_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Reads a colour image (sRGB-encoded) into an [`RgbImage`]. Non-finite float values are an
/// error naming the pixel.
pub fn read_color(img: &snf_image, what: &str, size: (u32, u32)) -> Outcome<RgbImage> {
    if img.data.is_null() {
        return Err(invalid(format!("{what}.data is NULL")));
    }
    let g = geometry(img, what, &[SNF_FORMAT_RGB8, SNF_FORMAT_RGBA8, SNF_FORMAT_BGR8, SNF_FORMAT_RGB_F32], size)?;
    let b = input_bytes(img, &g);
    let mut out = RgbImage::new(size.0, size.1);
    for y in 0..size.1 as usize {
        for x in 0..size.0 as usize {
            let at = y * g.stride + x * g.bpp;
            let c = match img.format {
                SNF_FORMAT_RGB8 | SNF_FORMAT_RGBA8 => [b[at], b[at + 1], b[at + 2]].map(|v| f32::from(v) / 255.0),
                SNF_FORMAT_BGR8 => [b[at + 2], b[at + 1], b[at]].map(|v| f32::from(v) / 255.0),
                _ => {
                    let c = [f32_at(b, at), f32_at(b, at + 4), f32_at(b, at + 8)];
                    if c.iter().any(|v| !v.is_finite()) {
                        return Err(invalid(format!("{what}: pixel ({x}, {y}) is not finite: {c:?}")));
                    }
                    c.map(|v| v.clamp(0.0, 1.0))
                }
            };
            out.set(x as u32, y as u32, c);
        }
    }
    Ok(out)
}

/// Reads a depth image into scene units (metres); holes (and non-finite values) become 0.
pub fn read_depth(img: &snf_image, what: &str, size: (u32, u32)) -> Outcome<Vec<f32>> {
    let g = geometry(img, what, &[SNF_FORMAT_F32, SNF_FORMAT_U16_MM], size)?;
    let b = input_bytes(img, &g);
    let mut out = Vec::with_capacity(size.0 as usize * size.1 as usize);
    for y in 0..size.1 as usize {
        for x in 0..size.0 as usize {
            let at = y * g.stride + x * g.bpp;
            let z = match img.format {
                SNF_FORMAT_F32 => f32_at(b, at),
                _ => f32::from(u16::from_ne_bytes([b[at], b[at + 1]])) / 1000.0,
            };
            out.push(if z.is_finite() && z > 0.0 { z } else { 0.0 });
        }
    }
    Ok(out)
}

/// An output image checked against the camera size, ready to be written pixel by pixel.
pub struct Writer<'a> {
    format: u32,
    bpp: usize,
    stride: usize,
    width: usize,
    bytes: &'a mut [u8],
}

impl Writer<'_> {
    /// None when the caller did not ask for this output (data NULL).
    pub fn new(img: &snf_image, what: &str, allowed: &[u32], size: (u32, u32)) -> Outcome<Option<Self>> {
        if img.data.is_null() {
            return Ok(None);
        }
        let g = geometry(img, what, allowed, size)?;
        let bytes = output_bytes(img, &g);
        Ok(Some(Writer { format: img.format, bpp: g.bpp, stride: g.stride, width: size.0 as usize, bytes }))
    }

    /// Writes an sRGB-encoded colour.
    pub fn color(&mut self, pixel: usize, c: [f32; 3]) {
        let at = (pixel / self.width) * self.stride + (pixel % self.width) * self.bpp;
        let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        let b = &mut self.bytes[at..at + self.bpp];
        match self.format {
            SNF_FORMAT_RGB8 => b.copy_from_slice(&[q(c[0]), q(c[1]), q(c[2])]),
            SNF_FORMAT_RGBA8 => b.copy_from_slice(&[q(c[0]), q(c[1]), q(c[2]), 255]),
            SNF_FORMAT_BGR8 => b.copy_from_slice(&[q(c[2]), q(c[1]), q(c[0])]),
            _ => {
                for (k, v) in c.iter().enumerate() {
                    b[4 * k..4 * k + 4].copy_from_slice(&v.to_ne_bytes());
                }
            }
        }
    }

    /// Writes a scalar: metres (or transmission) as F32, millimetres (saturating) as U16_MM.
    pub fn scalar(&mut self, pixel: usize, v: f32) {
        let at = (pixel / self.width) * self.stride + (pixel % self.width) * self.bpp;
        match self.format {
            SNF_FORMAT_U16_MM => {
                let mm = (f64::from(v) * 1000.0).round().clamp(0.0, 65535.0) as u16;
                self.bytes[at..at + 2].copy_from_slice(&mm.to_ne_bytes());
            }
            _ => self.bytes[at..at + 4].copy_from_slice(&v.to_ne_bytes()),
        }
    }
}

/// The colour formats.
pub const COLOR_FORMATS: [u32; 4] = [SNF_FORMAT_RGB8, SNF_FORMAT_RGBA8, SNF_FORMAT_BGR8, SNF_FORMAT_RGB_F32];
