//! Images from a fitted scene: foggy re-render at fog scale k (k = 0 is dehazed), clear image,
//! z-depth, transmission and accumulated opacity for any fitted camera, in the input's colour
//! encoding; plus the colour map and contact sheet the command line writes.

pub mod fused;
pub mod upsample;

use crate::data::camera::{ray, Intrinsics, Pose};
use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;
use crate::data::scene::Frame;
use crate::fit::GpuScene;

/// One frame's renders.
#[derive(Debug, Clone)]
pub struct FrameRender {
    /// Foggy render at the requested fog scale, input encoding.
    pub foggy: RgbImage,
    /// The fitted clear scene rendered alone (medium removed), input encoding: not the
    /// frame dehazed through its observation ([`dehaze_observed`] is).
    pub clear: RgbImage,
    /// z-depth (along the camera axis), scene units.
    pub depth: Vec<f32>,
    /// Koschmieder transmission l per pixel.
    pub transmission: Vec<f32>,
    /// Accumulated clear-scene opacity per pixel.
    pub opacity: Vec<f32>,
}

/// z-depth (along the camera axis) of the ray through pixel `index` of a `intr`-camera at
/// `pose` whose expected distance along the ray is `distance`: the one place the kernel's
/// distance becomes the depth a user reads.
pub fn z_depth(intr: &Intrinsics, pose: &Pose, index: usize, distance: f32) -> f32 {
    let w = intr.width as usize;
    let (x, y) = ((index % w) as f64 + 0.5, (index / w) as f64 + 0.5);
    (f64::from(distance) / ray(intr, pose, x, y).z_to_distance) as f32
}

/// Renders frame `index` of the fitted scene with the medium scaled by `fog_scale`.
pub fn render_frame(gpu: &mut GpuScene, frame: &Frame, index: usize, fog_scale: f32) -> crate::Result<FrameRender> {
    render_camera(gpu, &frame.intrinsics, &frame.pose, index as u32, fog_scale)
}

/// Renders the camera `intr`, `pose` held in frame slot `slot` (a frame's, or
/// [`GpuScene::new_camera_slot`] after [`GpuScene::set_new_camera`]).
pub fn render_camera(
    gpu: &mut GpuScene,
    intr: &Intrinsics,
    pose: &Pose,
    slot: u32,
    fog_scale: f32,
) -> crate::Result<FrameRender> {
    let (w, h) = (intr.width, intr.height);
    let mut foggy = RgbImage::new(w, h);
    let mut clear = RgbImage::new(w, h);
    let n = (w * h) as usize;
    let (mut depth, mut transmission, mut opacity) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    gpu.render_into(slot, fog_scale, &mut |i, o| {
        foggy.data[i * 3..i * 3 + 3].copy_from_slice(&o.foggy);
        clear.data[i * 3..i * 3 + 3].copy_from_slice(&o.clear);
        depth[i] = z_depth(intr, pose, i, o.distance);
        transmission[i] = o.transmission;
        opacity[i] = o.opacity;
    })?;
    if gpu.config.color_space == ColorSpace::Linear {
        foggy = foggy.to_srgb();
        clear = clear.to_srgb();
    }
    Ok(FrameRender { foggy, clear, depth, transmission, opacity })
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

/// Default `tau` of [`dehaze_observed`]: the observation is trusted over the fitted clear render
/// while the fog passes more than about a tenth of the surface's light (w = 0.5 at l = 0.1).
pub const OBSERVATION_TAU: f64 = 0.1;

/// Dehazes an observed frame through the fitted fog and geometry: per pixel
/// [`blend_observation`] of the frame and the fitted clear render, in the compositing space;
/// `airlight` in the input encoding (as [`crate::fit::FogEstimate`] reports it).
pub fn dehaze_observed(
    observed: &RgbImage,
    render: &FrameRender,
    airlight: [f64; 3],
    color_space: ColorSpace,
    tau: f64,
) -> RgbImage {
    let (dec, enc) = codec(color_space);
    let a = airlight.map(dec);
    let mut out = RgbImage::new(observed.width, observed.height);
    for (i, &l) in render.transmission.iter().enumerate() {
        let px = |img: &RgbImage| [0, 1, 2].map(|c| dec(f64::from(img.data[i * 3 + c])));
        let j = blend_observation(px(observed), px(&render.clear), f64::from(l), a, tau);
        for c in 0..3 {
            out.data[i * 3 + c] = enc(j[c]) as f32;
        }
    }
    out
}

/// A per-channel value conversion.
pub type Convert = fn(f64) -> f64;

/// Decoding into and encoding out of a compositing space.
pub fn codec(color_space: ColorSpace) -> (Convert, Convert) {
    use crate::data::color::{linear_to_srgb, srgb_to_linear};
    match color_space {
        ColorSpace::Linear => (srgb_to_linear, linear_to_srgb),
        ColorSpace::Display => (|v| v, |v| v),
    }
}

/// One pixel of a dehazed frame, in the compositing space: inverts the observation
/// I = J l + A (1 - l) (l: the fitted medium transmission to the surface, A: the fitted
/// airlight), and where the fog hides the scene, so that the inversion amplifies the
/// observation's error by 1 / l, leans on the fitted clear render J_fit instead:
/// J = w J_inverted + (1 - w) J_fit with w = l^2 / (l^2 + tau^2), the inverse-variance blend for
/// an observation error tau times the render's. Clamped to [0, 1].
pub fn blend_observation(observed: [f64; 3], fitted: [f64; 3], l: f64, airlight: [f64; 3], tau: f64) -> [f64; 3] {
    let l = if l.is_finite() { l.clamp(0.0, 1.0) } else { 0.0 };
    let w = if l > 0.0 { l * l / (l * l + tau * tau) } else { 0.0 };
    [0, 1, 2].map(|c| {
        let inverted = if w > 0.0 { (observed[c] - airlight[c] * (1.0 - l)) / l } else { fitted[c] };
        (w * inverted + (1.0 - w) * fitted[c]).clamp(0.0, 1.0)
    })
}

#[cfg(test)]
mod tests {
    use super::blend_observation;

    #[test]
    fn observation_blend_inverts_the_fog_and_falls_back_where_it_hides_the_scene() {
        let (j, a) = ([0.2, 0.5, 0.9], [0.7, 0.75, 0.8]);
        let fog = |l: f64| [0, 1, 2].map(|c| j[c] * l + a[c] * (1.0 - l));
        // No fog: the observation, with weight 1 / (1 + tau^2), whatever the render says.
        let got = blend_observation(j, [0.0; 3], 1.0, a, 0.1);
        assert!(got.iter().zip(&j).all(|(g, w)| (g - w / 1.01).abs() < 1e-12), "{got:?}");
        // Light fog, a render that agrees: the exact clear colour.
        for l in [0.9, 0.5, 0.2] {
            let got = blend_observation(fog(l), j, l, a, 0.1);
            for c in 0..3 {
                assert!((got[c] - j[c]).abs() < 1e-12, "l = {l}: {got:?} vs {j:?}");
            }
        }
        // Light fog, a wrong render: mostly the inverted observation (w = 0.81 / 0.82).
        let got = blend_observation(fog(0.9), [0.0; 3], 0.9, a, 0.1);
        assert!((got[2] - 0.9 * 0.81 / 0.82).abs() < 1e-9, "{got:?}");
        // Dense fog: the observation says nothing; the render is used; no NaN anywhere.
        assert_eq!(blend_observation(fog(0.0), j, 0.0, a, 0.1), j);
        assert_eq!(blend_observation([0.5; 3], j, f64::NAN, a, 0.1), j);
        let deep = blend_observation([1.0; 3], j, 1e-9, a, 0.1);
        assert!(deep.iter().zip(&j).all(|(g, w)| (g - w).abs() < 1e-6), "{deep:?}");
        // Out-of-range inversions are clamped.
        assert!(blend_observation([1.0; 3], [1.0; 3], 0.5, [0.0; 3], 0.1).iter().all(|v| *v <= 1.0));
    }
}
