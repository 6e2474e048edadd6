//! Images from a fitted scene: foggy re-render at fog scale k (k = 0 is dehazed), clear image,
//! z-depth, transmission and accumulated opacity for any fitted camera, in the input's colour
//! encoding; plus the colour map and contact sheet the command line writes.

use crate::data::camera::ray;
use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;
use crate::data::scene::Frame;
use crate::fit::GpuScene;
use crate::kernels::render_loss::RAY_OUT;

/// One frame's renders.
#[derive(Debug, Clone)]
pub struct FrameRender {
    /// Foggy render at the requested fog scale, input encoding.
    pub foggy: RgbImage,
    /// Dehazed render (medium removed), input encoding.
    pub dehazed: RgbImage,
    /// z-depth (along the camera axis), scene units.
    pub depth: Vec<f32>,
    /// Koschmieder transmission l per pixel.
    pub transmission: Vec<f32>,
    /// Accumulated clear-scene opacity per pixel.
    pub opacity: Vec<f32>,
}

/// Renders frame `index` of the fitted scene with the medium scaled by `fog_scale`.
pub fn render_frame(gpu: &mut GpuScene, frame: &Frame, index: usize, fog_scale: f32) -> crate::Result<FrameRender> {
    let r = gpu.render_frame(index, fog_scale)?;
    let (w, h) = (r.width, r.height);
    let mut foggy = RgbImage::new(w, h);
    let mut dehazed = RgbImage::new(w, h);
    let n = (w * h) as usize;
    let (mut depth, mut transmission, mut opacity) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        let o = &r.ray_out[i * RAY_OUT..(i + 1) * RAY_OUT];
        foggy.data[i * 3..i * 3 + 3].copy_from_slice(&o[0..3]);
        dehazed.data[i * 3..i * 3 + 3].copy_from_slice(&o[3..6]);
        let (x, y) = (i as u32 % w, i as u32 / w);
        let zf = ray(&frame.intrinsics, &frame.pose, f64::from(x) + 0.5, f64::from(y) + 0.5).z_to_distance;
        depth[i] = (f64::from(o[6]) / zf) as f32;
        transmission[i] = o[7];
        opacity[i] = o[8];
    }
    if gpu.config.color_space == ColorSpace::Linear {
        foggy = foggy.to_srgb();
        dehazed = dehazed.to_srgb();
    }
    Ok(FrameRender { foggy, dehazed, depth, transmission, opacity })
}

/// A perceptual-ish colour map of inverse depth (near = warm, far = dark blue).
pub fn depth_color(depth: &[f32], width: u32, height: u32) -> RgbImage {
    let mut inv: Vec<f32> = depth.iter().map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 }).collect();
    let mut sorted: Vec<f32> = inv.iter().copied().filter(|v| *v > 0.0).collect();
    sorted.sort_by(f32::total_cmp);
    let hi = sorted.get(sorted.len() * 98 / 100).copied().unwrap_or(1.0).max(1e-6);
    inv.iter_mut().for_each(|v| *v = (*v / hi).clamp(0.0, 1.0));
    let mut img = RgbImage::new(width, height);
    for (i, &v) in inv.iter().enumerate() {
        let stops = [[0.05, 0.03, 0.2], [0.2, 0.2, 0.7], [0.1, 0.7, 0.6], [0.9, 0.85, 0.2], [0.95, 0.3, 0.1]];
        let x = v * 4.0;
        let k = (x.floor() as usize).min(3);
        let t = x - k as f32;
        for c in 0..3 {
            img.data[i * 3 + c] = stops[k][c] * (1.0 - t) + stops[k + 1][c] * t;
        }
    }
    img
}

/// A gray image of a [0, 1] map.
pub fn gray(values: &[f32], width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    for (i, &v) in values.iter().enumerate() {
        let v = v.clamp(0.0, 1.0);
        img.data[i * 3..i * 3 + 3].copy_from_slice(&[v, v, v]);
    }
    img
}

/// Tiles rows of equally sized images into one sheet (2-pixel white gutters).
pub fn contact_sheet(rows: &[Vec<RgbImage>]) -> RgbImage {
    let (w, h) = rows.first().and_then(|r| r.first()).map(|i| (i.width, i.height)).unwrap_or((1, 1));
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(1) as u32;
    let g = 2;
    let mut sheet = RgbImage::new(cols * (w + g) + g, rows.len() as u32 * (h + g) + g);
    sheet.data.iter_mut().for_each(|v| *v = 1.0);
    for (ri, row) in rows.iter().enumerate() {
        for (ci, img) in row.iter().enumerate() {
            for y in 0..img.height.min(h) {
                for x in 0..img.width.min(w) {
                    sheet.set(g + ci as u32 * (w + g) + x, g + ri as u32 * (h + g) + y, img.get(x, y));
                }
            }
        }
    }
    sheet
}
