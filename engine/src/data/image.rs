//! A plain RGB image of f32 values in [0, 1] (row-major, top row first), in whatever encoding
//! the caller tracks (sRGB-encoded as loaded, or linear after decoding).

use super::color::{linear_to_srgb, srgb_to_linear, ColorSpace};

/// An RGB image, 3 floats per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` values.
    pub data: Vec<f32>,
}

impl RgbImage {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        RgbImage { width, height, data: vec![0.0; width as usize * height as usize * 3] }
    }

    /// Pixel (x, y) as [r, g, b].
    pub fn get(&self, x: u32, y: u32) -> [f32; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Sets pixel (x, y).
    pub fn set(&mut self, x: u32, y: u32, c: [f32; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&c);
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Every value decoded from sRGB to linear.
    pub fn to_linear(&self) -> RgbImage {
        RgbImage { data: self.data.iter().map(|&v| srgb_to_linear(f64::from(v)) as f32).collect(), ..*self }
    }

    /// Every value as `space` composites it ([`ColorSpace::decode`]).
    pub fn in_space(&self, space: ColorSpace) -> RgbImage {
        match space {
            ColorSpace::Linear => self.to_linear(),
            ColorSpace::Display => self.clone(),
        }
    }

    /// Every value encoded from linear to sRGB.
    pub fn to_srgb(&self) -> RgbImage {
        RgbImage { data: self.data.iter().map(|&v| linear_to_srgb(f64::from(v)) as f32).collect(), ..*self }
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
}
