//! The dark channel prior (He, Sun, Tang, CVPR 2009): the global airlight `c_p0` that the
//! airlight loss (Eq. 20) falls back on, a transmission estimate, and the single-image dehaze
//! used as a baseline. Works on whatever encoding the image is in; the caller decides.
//!
//! Choices: dark channel over 15x15 patches (min over channels, then a separable min filter,
//! edges clamped); airlight = mean input colour of the brightest 0.1% dark-channel pixels (the
//! mean is steadier than He's single brightest pixel on snow and specular highlights);
//! transmission `t = 1 - omega * dark(I / A)` with omega = 0.95, floored at t0 = 0.1; no guided-
//! filter refinement (the baseline is meant to be the plain method). [`dehaze_guided`] is the
//! stronger baseline: the method as He et al. published it with the guided filter's refinement
//! (He, Sun, Tang, ECCV 2010), run in the space the fog was mixed in.

use crate::data::camera::{ray, Intrinsics, Pose};
use crate::data::image::RgbImage;

/// Patch size of the dark channel.
pub const PATCH: u32 = 15;
/// Fraction of haze kept so far objects still look far (He et al.).
pub const OMEGA: f64 = 0.95;
/// Transmission floor for the inversion.
pub const T0: f64 = 0.1;

/// Minimum over a `patch x patch` window of a single-channel image (edges clamped).
fn min_filter(values: &[f64], width: usize, height: usize, patch: usize) -> Vec<f64> {
    let r = patch / 2;
    let mut tmp = vec![0.0; values.len()];
    for y in 0..height {
        for x in 0..width {
            let (x0, x1) = (x.saturating_sub(r), (x + r).min(width - 1));
            tmp[y * width + x] = (x0..=x1).map(|i| values[y * width + i]).fold(f64::INFINITY, f64::min);
        }
    }
    let mut out = vec![0.0; values.len()];
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(r), (y + r).min(height - 1));
        for x in 0..width {
            out[y * width + x] = (y0..=y1).map(|j| tmp[j * width + x]).fold(f64::INFINITY, f64::min);
        }
    }
    out
}

/// Dark channel of `img / scale` (per-channel scale; pass [1, 1, 1] for the plain channel).
pub fn dark_channel(img: &RgbImage, scale: [f64; 3], patch: u32) -> Vec<f64> {
    let per_pixel: Vec<f64> = (0..img.pixels())
        .map(|i| (0..3).map(|c| f64::from(img.data[i * 3 + c]) / scale[c].max(1e-6)).fold(f64::INFINITY, f64::min))
        .collect();
    min_filter(&per_pixel, img.width as usize, img.height as usize, patch as usize)
}

/// Global airlight: mean colour of the brightest 0.1% (at least one) dark-channel pixels.
pub fn estimate_airlight(img: &RgbImage) -> [f64; 3] {
    let dark = dark_channel(img, [1.0; 3], PATCH);
    let mut order: Vec<usize> = (0..dark.len()).collect();
    // Ties broken by index so the result does not depend on the sort's stability.
    order.sort_by(|&a, &b| dark[b].total_cmp(&dark[a]).then(a.cmp(&b)));
    let n = (dark.len() / 1000).max(1);
    let mut a = [0.0; 3];
    for &i in &order[..n] {
        for (c, v) in a.iter_mut().enumerate() {
            *v += f64::from(img.data[i * 3 + c]);
        }
    }
    a.map(|v| v / n as f64)
}

/// Transmission estimate `1 - omega * dark(I / A)`, clamped to [t0, 1].
pub fn transmission(img: &RgbImage, airlight: [f64; 3]) -> Vec<f64> {
    dark_channel(img, airlight, PATCH).into_iter().map(|d| (1.0 - OMEGA * d).clamp(T0, 1.0)).collect()
}

/// Result of the single-image baseline.
#[derive(Debug, Clone)]
pub struct Dehazed {
    /// `J = (I - A) / t + A`, clamped to [0, 1].
    pub image: RgbImage,
    /// The airlight used.
    pub airlight: [f64; 3],
    /// Per-pixel transmission.
    pub transmission: Vec<f64>,
}

/// Dehazes one image with the dark channel prior.
pub fn dehaze(img: &RgbImage) -> Dehazed {
    let airlight = estimate_airlight(img);
    let t = transmission(img, airlight);
    Dehazed { image: invert(img, airlight, &t, |v| v), airlight, transmission: t }
}

/// `J = (I - A) / t + A` per pixel, clamped to [0, 1], then `encode`d.
fn invert(img: &RgbImage, airlight: [f64; 3], t: &[f64], encode: impl Fn(f64) -> f64) -> RgbImage {
    let mut out = RgbImage::new(img.width, img.height);
    for (i, ti) in t.iter().enumerate() {
        for (c, a) in airlight.iter().enumerate() {
            let v = ((f64::from(img.data[i * 3 + c]) - a) / ti + a).clamp(0.0, 1.0);
            out.data[i * 3 + c] = encode(v) as f32;
        }
    }
    out
}

/// Box mean over a `(2r + 1)^2` window of a single-channel image, edges clamped to the image
/// (the mean over the window's part inside it), by a summed-area table.
fn box_mean(values: &[f64], width: usize, height: usize, r: usize) -> Vec<f64> {
    let mut sat = vec![0.0; (width + 1) * (height + 1)];
    for y in 0..height {
        let mut row = 0.0;
        for x in 0..width {
            row += values[y * width + x];
            sat[(y + 1) * (width + 1) + x + 1] = sat[y * (width + 1) + x + 1] + row;
        }
    }
    let mut out = vec![0.0; values.len()];
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(height));
        for x in 0..width {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(width));
            let at = |yy: usize, xx: usize| sat[yy * (width + 1) + xx];
            let sum = at(y1, x1) - at(y0, x1) - at(y1, x0) + at(y0, x0);
            out[y * width + x] = sum / ((y1 - y0) * (x1 - x0)) as f64;
        }
    }
    out
}

/// The guided filter (He, Sun, Tang, ECCV 2010) of `src` by the grey `guide`: per window of
/// radius `r`, the linear fit src ~ a guide + b regularised by `eps`, the fits' mean
/// coefficients applied at each pixel. It keeps the guide's edges in the output: a
/// transmission smoothed by it follows the image's depth edges instead of the dark channel's
/// blocky patches.
pub fn guided_filter(guide: &[f64], src: &[f64], width: usize, height: usize, r: usize, eps: f64) -> Vec<f64> {
    let mean = |v: &[f64]| box_mean(v, width, height, r);
    let (mi, mp) = (mean(guide), mean(src));
    let ii: Vec<f64> = guide.iter().map(|g| g * g).collect();
    let ip: Vec<f64> = guide.iter().zip(src).map(|(g, p)| g * p).collect();
    let (mii, mip) = (mean(&ii), mean(&ip));
    let a: Vec<f64> = (0..guide.len()).map(|k| (mip[k] - mi[k] * mp[k]) / (mii[k] - mi[k] * mi[k] + eps)).collect();
    let b: Vec<f64> = (0..guide.len()).map(|k| mp[k] - a[k] * mi[k]).collect();
    let (ma, mb) = (mean(&a), mean(&b));
    (0..guide.len()).map(|k| ma[k] * guide[k] + mb[k]).collect()
}

/// The guided filter's regularisation for the transmission (He et al.'s 1e-4, intensities in
/// [0, 1]).
pub const GUIDED_EPS: f64 = 1e-4;

/// The guided filter's radius for a `width` x `height` image: He et al.'s 60 pixels on images
/// of about 600 x 400, as the same fraction (0.15) of the shorter side, at least 1.
pub fn guided_radius(width: u32, height: u32) -> usize {
    ((0.15 * f64::from(width.min(height))).round() as usize).max(1)
}

/// The dark channel prior with the guided filter's refinement of the transmission (He et al.
/// as published), in `space`: `img` (input encoding) is decoded to it, dehazed there with its
/// own airlight and encoded back. On the bench's streets (noise 0.01, fitted in linear) it
/// was 0.1-4.7 dB above the plain [`dehaze`] on the input encoding in homogeneous fog and
/// 0.1-0.9 dB below it in ground fog (`docs/bench/dcp_guided_2026-12-24.md`).
pub fn dehaze_guided(img: &RgbImage, space: crate::data::color::ColorSpace) -> Dehazed {
    let decoded = img.in_space(space);
    let airlight = estimate_airlight(&decoded);
    let raw = transmission(&decoded, airlight);
    let grey: Vec<f64> =
        decoded.data.chunks_exact(3).map(|c| c.iter().map(|&v| f64::from(v)).sum::<f64>() / 3.0).collect();
    let (w, h) = (img.width as usize, img.height as usize);
    let t: Vec<f64> = guided_filter(&grey, &raw, w, h, guided_radius(img.width, img.height), GUIDED_EPS)
        .into_iter()
        .map(|t| t.clamp(T0, 1.0))
        .collect();
    Dehazed { image: invert(&decoded, airlight, &t, |v| space.encode(v)), airlight, transmission: t }
}

/// The transmissions between which the haze is read as depth ([`depth_from_haze`]): below,
/// the airlight itself (the sky, fog too dense to see through) or a surface of its colour;
/// above, a patch too close or too dark for the reading to say more than "near".
pub const HAZE_DEPTH_T: (f64, f64) = (0.15, 0.98);

/// z-depth read from the haze of one frame (`img` in the space the fog composites in):
/// Koschmieder's t = exp(-sigma_p d) with the dark-channel transmission t = 1 - dark(I / A),
/// omega = 1 (the 5% of haze He et al. keep for the look of depth is depth here, and keeping
/// it read dense-fog streets 10% near), where t lies inside [`HAZE_DEPTH_T`]; 0 (no reading)
/// elsewhere. The fog's sigma_p sets the scale.
pub fn depth_from_haze(img: &RgbImage, airlight: [f64; 3], intr: &Intrinsics, pose: &Pose, sigma_p: f64) -> Vec<f32> {
    let dark = dark_channel(img, airlight, PATCH);
    let w = img.width as usize;
    dark.iter()
        .enumerate()
        .map(|(i, &d)| {
            let t = 1.0 - d;
            let reads = t > HAZE_DEPTH_T.0 && t < HAZE_DEPTH_T.1 && sigma_p > 0.0;
            if !reads {
                return 0.0;
            }
            let r = ray(intr, pose, (i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            (-t.ln() / sigma_p / r.z_to_distance) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_filter_by_hand() {
        let v = vec![5.0, 1.0, 7.0, 3.0, 9.0, 2.0];
        // 3x2 image, 3x3 window: every output sees its clamped neighbourhood.
        assert_eq!(min_filter(&v, 3, 2, 3), vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(min_filter(&v, 6, 1, 3), vec![1.0, 1.0, 1.0, 3.0, 2.0, 2.0]);
    }

    #[test]
    fn recovers_airlight_and_transmission_of_a_synthetic_haze() {
        // A dark textured scene with depth increasing upwards, hazed by Koschmieder.
        let (w, h) = (64u32, 48u32);
        let a = [0.8, 0.82, 0.85];
        let mut img = RgbImage::new(w, h);
        let mut t_true = vec![0.0; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let depth = 2.0 + 60.0 * (1.0 - f64::from(y) / f64::from(h));
                let t = (-0.05 * depth).exp();
                // Each patch holds a dark pixel (one channel near zero): the prior's assumption.
                let j = if (x + y) % 3 == 0 { [0.02, 0.3, 0.2] } else { [0.4, 0.1, 0.5] };
                let c: Vec<f32> = (0..3).map(|k| (t * j[k] + (1.0 - t) * a[k]) as f32).collect();
                img.set(x, y, [c[0], c[1], c[2]]);
                t_true[(y * w + x) as usize] = t;
            }
        }
        let d = dehaze(&img);
        for c in 0..3 {
            assert!((d.airlight[c] - a[c]).abs() < 0.1, "airlight {:?} vs {a:?}", d.airlight);
        }
        // Away from the top rows (where the window sees the haziest pixels) t is close.
        let mid = (w * h / 2 + w / 2) as usize;
        assert!((d.transmission[mid] - t_true[mid]).abs() < 0.12, "{} vs {}", d.transmission[mid], t_true[mid]);
        assert!(d.image.is_finite());
    }

    #[test]
    fn the_guided_filter_keeps_what_is_linear_in_the_guide_and_smooths_the_rest() {
        let (w, h) = (40usize, 30usize);
        let guide: Vec<f64> =
            (0..w * h).map(|k| if (k % w) < 20 { 0.2 } else { 0.8 } + 0.01 * (k / w) as f64).collect();
        // A linear function of the guide comes back as it is (the window fits are exact) ...
        let linear: Vec<f64> = guide.iter().map(|g| 0.5 * g + 0.1).collect();
        let out = guided_filter(&guide, &linear, w, h, 4, 1e-6);
        assert!(out.iter().zip(&linear).all(|(o, l)| (o - l).abs() < 1e-4), "a linear function of the guide moved");
        // ... and noise that the guide does not explain is smoothed, the guide's edge kept.
        let mut rng = crate::rng::Lcg(3);
        let noisy: Vec<f64> = linear.iter().map(|l| l + 0.05 * rng.next_signed()).collect();
        let out = guided_filter(&guide, &noisy, w, h, 4, 1e-4);
        let err =
            |v: &[f64]| (v.iter().zip(&linear).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(err(&out) < 0.4 * err(&noisy), "rms {} from {}", err(&out), err(&noisy));
        let (left, right) = (out[15 * w + 15], out[15 * w + 24]);
        assert!((right - left - 0.3).abs() < 0.03, "the edge of the guide: {left} | {right}");
    }

    #[test]
    fn the_guided_dark_channel_prior_removes_a_haze_mixed_in_linear_radiance() {
        // A textured scene receding with the rows, hazed in linear radiance and stored in
        // display encoding, with the dark pixel of every patch (the prior's assumption).
        use crate::data::color::ColorSpace;
        let (w, h) = (64u32, 48u32);
        let a = [0.8, 0.82, 0.85];
        let (mut img, mut clear) = (RgbImage::new(w, h), RgbImage::new(w, h));
        let mut t_true = vec![0.0; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                // The top rows are the sky: the airlight alone.
                let t = if y < 4 { 0.0 } else { (-0.03 * (2.0 + 50.0 * (1.0 - f64::from(y) / f64::from(h)))).exp() };
                let j = if (x + y) % 3 == 0 { [0.02, 0.3, 0.2] } else { [0.4, 0.15, 0.5] };
                let hazed: Vec<f32> =
                    (0..3).map(|k| ColorSpace::Linear.encode(t * j[k] + (1.0 - t) * a[k]) as f32).collect();
                img.set(x, y, [hazed[0], hazed[1], hazed[2]]);
                let c: Vec<f32> = (0..3).map(|k| ColorSpace::Linear.encode(j[k]) as f32).collect();
                clear.set(x, y, [c[0], c[1], c[2]]);
                t_true[(y * w + x) as usize] = t;
            }
        }
        let d = dehaze_guided(&img, ColorSpace::Linear);
        assert!(d.image.is_finite() && d.transmission.iter().all(|t| (T0..=1.0).contains(t)));
        for c in 0..3 {
            assert!((d.airlight[c] - a[c]).abs() < 0.05, "airlight {:?} vs {a:?}", d.airlight);
        }
        // Away from the sky t is close, and the haze is gone: several dB above the input.
        let rows = (w * 12) as usize..(w * h) as usize;
        let t_err = rows.clone().map(|i| (d.transmission[i] - t_true[i]).abs()).sum::<f64>() / rows.len() as f64;
        // Each patch reads the least haze in it, its nearest row's: about 0.1 high on this
        // steep depth gradient (1 m a row), before the guided filter and after it.
        assert!(t_err < 0.15, "mean transmission error {t_err}");
        let (dehazed, input) = (crate::metrics::psnr(&d.image, &clear), crate::metrics::psnr(&img, &clear));
        assert!(dehazed > input + 3.0, "dehazed {dehazed:.2} dB vs input {input:.2}");
    }

    #[test]
    fn depth_read_from_the_haze_is_the_depth_where_the_dark_channel_holds() {
        // A wall receding from 4 to 30 z-units across the frame, every patch with a dark pixel:
        // the depth comes back at the fog's scale, the airlight-coloured rows get no reading.
        let intr = Intrinsics { width: 64, height: 48, fx: 48.0, fy: 48.0, cx: 32.0, cy: 24.0, distortion: None };
        let pose = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        let (a, sigma) = ([0.8, 0.82, 0.85], 0.05);
        let mut img = RgbImage::new(64, 48);
        let mut z_true = vec![0.0; 64 * 48];
        for y in 0..48u32 {
            for x in 0..64u32 {
                let z = 4.0 + 26.0 * f64::from(x) / 63.0;
                let dist = z * ray(&intr, &pose, f64::from(x) + 0.5, f64::from(y) + 0.5).z_to_distance;
                let t = if y < 8 { 0.0 } else { (-sigma * dist).exp() };
                let j = if (x + y) % 4 == 0 { [0.01, 0.3, 0.2] } else { [0.4, 0.2, 0.5] };
                let c: Vec<f32> = (0..3).map(|k| (t * j[k] + (1.0 - t) * a[k]) as f32).collect();
                img.set(x, y, [c[0], c[1], c[2]]);
                z_true[(y * 64 + x) as usize] = z;
            }
        }
        let z = depth_from_haze(&img, a, &intr, &pose, sigma);
        for x in 0..64 {
            assert_eq!(z[x], 0.0, "the airlight rows are no reading");
        }
        // The reading is the window's least haze, t (1 - min_c J_c / A_c), at its own pixel's
        // ray; never beyond the pixel's own depth by more than the dark pixel's own colour
        // adds (t 1.25% low: 0.0126 / sigma_p = 0.25 units of distance): the patch reads its
        // nearest surface.
        let m = |x: u32, y: u32| if (x + y) % 4 == 0 { 0.01 / 0.8 } else { 0.2 / 0.82 };
        for y in 16..48u32 {
            for x in 0..64u32 {
                let mut t_read = 0.0f64;
                for (wy, wx) in (y.saturating_sub(7)..=(y + 7).min(47))
                    .flat_map(|wy| (x.saturating_sub(7)..=(x + 7).min(63)).map(move |wx| (wy, wx)))
                {
                    let dist = z_true[(wy * 64 + wx) as usize]
                        * ray(&intr, &pose, f64::from(wx) + 0.5, f64::from(wy) + 0.5).z_to_distance;
                    t_read = t_read.max((-sigma * dist).exp() * (1.0 - m(wx, wy)));
                }
                let want =
                    -t_read.ln() / sigma / ray(&intr, &pose, f64::from(x) + 0.5, f64::from(y) + 0.5).z_to_distance;
                let i = (y * 64 + x) as usize;
                assert!((f64::from(z[i]) - want).abs() < 1e-4 * want, "({x}, {y}): {} vs {want}", z[i]);
                assert!(f64::from(z[i]) < z_true[i] + 0.26, "({x}, {y}): {} beyond {}", z[i], z_true[i]);
            }
        }
    }
}
