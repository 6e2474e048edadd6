//! A frame's outputs at its input resolution when the scene was fitted at 1/`factor` of it
//! (large captures are fitted downscaled): a caller gets back frames the size it sent.
//!
//! Every map the fit made (renders, depth, transmission, the dehazed frames) is brought up by
//! joint bilateral upsampling guided by the full-resolution input (Kopf et al. 2007): each
//! output pixel averages the 4x4 fitted pixels around it, weighted by their distance and by how
//! close their input colour is to its own, so that depth and transmission edges follow the
//! image's edges instead of blurring across them. The dehazed frames then get back the detail
//! the downscale removed, through the fog's own physics: with the observation
//! I = J l + A (1 - l) and l smooth at the fitted scale, the full-resolution detail of J is the
//! detail of I over l. It is added with the gain of the per-pixel inverse-variance blend
//! ([`super::blend_observation`]: w / l = l / (l^2 + tau^2)), so that where the fog hides the
//! scene the amplified sensor noise is not added back:
//!
//!   J(p) = U(J_fit)(p) + l(p) / (l(p)^2 + tau^2) (I(p) - U(I_fit)(p)),   l = U(l_fit)
//!
//! in the compositing space, clamped to [0, 1]; U is the guided upsampling and I_fit the
//! downscaled input the fit saw. The part of a dehazed colour that is the observation as it is
//! (weight o, [`crate::reference::fusion::Dehazed::observed`]: a sky returned as observed, a
//! pixel shrunk toward its observation) takes the input's detail as it is: the gain is
//! o + (1 - o) l / (l^2 + tau^2). A frame dehazed as it is (no medium) is the input itself.

use super::{codec, FrameRender};
use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;

/// Spatial standard deviation of the upsampling, in fitted pixels.
const SIGMA_SPACE: f64 = 0.75;
/// Colour standard deviation of the upsampling (input encoding).
const SIGMA_RANGE: f64 = 0.05;
/// A fitted pixel's range weight never falls below this fraction: an output pixel unlike all of
/// its neighbours (a speck of noise, a thin line) gets their spatial average.
const RANGE_FLOOR: f64 = 1e-3;

/// A frame's outputs at the fitted resolution, as the fit made them (input encoding).
pub struct Fitted<'a> {
    /// The downscaled input the fit saw.
    pub input: &'a RgbImage,
    /// Its renders.
    pub render: &'a FrameRender,
    /// The dehazed frame (fused).
    pub dehazed: &'a RgbImage,
    /// The dehazed frame through its own observation alone.
    pub per_pixel: &'a RgbImage,
    /// Per pixel of `dehazed`, the weight of the observation as it is in its colour
    /// ([`crate::reference::fusion::Dehazed::observed`]); empty: none.
    pub observed: &'a [f32],
}

/// The same outputs at the input resolution.
pub struct Upsampled {
    /// Renders, upsampled (depth 0 where most of the neighbourhood hit nothing).
    pub render: FrameRender,
    /// Dehazed frame with the input's detail restored.
    pub dehazed: RgbImage,
    /// Per-pixel dehazed frame, likewise.
    pub per_pixel: RgbImage,
}

/// Brings `fitted` (made from `input` shrunk by `factor`, [`crate::data::scene::downscale_rgb`])
/// to the size of `input`, the frame as the caller gave it. `as_is`: the frame was not dehazed
/// (no medium): both dehazed frames are `input` itself. `tau` as in [`super::dehaze_observed`].
pub fn to_input_resolution(
    input: &RgbImage,
    factor: u32,
    fitted: &Fitted,
    color_space: ColorSpace,
    tau: f64,
    as_is: bool,
) -> Upsampled {
    let (w, h) = (input.width, input.height);
    let (dec, _) = codec(color_space);
    let decoded = |img: &RgbImage| img.data.iter().map(|&v| dec(f64::from(v))).collect::<Vec<f64>>();
    let sources = Sources {
        input,
        fitted,
        input_fit: decoded(fitted.input),
        dehazed_fit: decoded(fitted.dehazed),
        per_pixel_fit: decoded(fitted.per_pixel),
        factor: f64::from(factor.max(1)),
        color_space,
        tau,
        as_is,
    };
    let n = (w * h) as usize;
    let mut out = Upsampled {
        render: FrameRender {
            foggy: RgbImage::new(w, h),
            clear: RgbImage::new(w, h),
            depth: vec![0.0; n],
            transmission: vec![0.0; n],
            opacity: vec![0.0; n],
        },
        dehazed: RgbImage::new(w, h),
        per_pixel: RgbImage::new(w, h),
    };
    // Bands of rows, one per core: a camera-resolution frame is millions of pixels.
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(h as usize).max(1);
    let rows = (h as usize).div_ceil(threads);
    let (o, r) = (&mut out, rows * w as usize);
    let bands = o
        .render
        .foggy
        .data
        .chunks_mut(3 * r)
        .zip(o.render.clear.data.chunks_mut(3 * r))
        .zip(o.render.depth.chunks_mut(r))
        .zip(o.render.transmission.chunks_mut(r))
        .zip(o.render.opacity.chunks_mut(r))
        .zip(o.dehazed.data.chunks_mut(3 * r))
        .zip(o.per_pixel.data.chunks_mut(3 * r))
        .enumerate()
        .map(|(i, ((((((foggy, clear), depth), transmission), opacity), dehazed), per_pixel))| Band {
            y0: (i * rows) as u32,
            foggy,
            clear,
            depth,
            transmission,
            opacity,
            dehazed,
            per_pixel,
        });
    std::thread::scope(|scope| {
        for band in bands {
            let sources = &sources;
            scope.spawn(move || sources.fill(band));
        }
    });
    if as_is {
        out.dehazed = input.clone();
        out.per_pixel = input.clone();
    }
    out
}

/// `img` (a render at 1/`factor` of `width` x `height`) brought to that size by bilinear
/// interpolation between fitted pixel centres (clamped at the borders): the guide for
/// upsampling a new camera's render, which has no input image to follow.
pub fn bilinear(img: &RgbImage, factor: u32, width: u32, height: u32) -> RgbImage {
    let k = f64::from(factor.max(1));
    let (lw, lh) = (i64::from(img.width), i64::from(img.height));
    let mut out = RgbImage::new(width, height);
    for y in 0..height {
        let v = ((f64::from(y) + 0.5) / k - 0.5).clamp(0.0, (lh - 1) as f64);
        let (y0, fy) = (v.floor() as i64, v.fract());
        let y1 = (y0 + 1).min(lh - 1);
        for x in 0..width {
            let u = ((f64::from(x) + 0.5) / k - 0.5).clamp(0.0, (lw - 1) as f64);
            let (x0, fx) = (u.floor() as i64, u.fract());
            let x1 = (x0 + 1).min(lw - 1);
            let at = |xx: i64, yy: i64, c: usize| f64::from(img.data[((yy * lw + xx) * 3) as usize + c]);
            let mut p = [0.0f32; 3];
            for (c, pc) in p.iter_mut().enumerate() {
                let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
                let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
                *pc = (top * (1.0 - fy) + bottom * fy) as f32;
            }
            out.set(x, y, p);
        }
    }
    out
}

/// What every band reads.
struct Sources<'a> {
    input: &'a RgbImage,
    fitted: &'a Fitted<'a>,
    /// The fitted input and dehazed frames, decoded to the compositing space.
    input_fit: Vec<f64>,
    dehazed_fit: Vec<f64>,
    per_pixel_fit: Vec<f64>,
    factor: f64,
    color_space: ColorSpace,
    tau: f64,
    as_is: bool,
}

/// Rows `y0..` of every output (as many as the slices hold).
struct Band<'a> {
    y0: u32,
    foggy: &'a mut [f32],
    clear: &'a mut [f32],
    depth: &'a mut [f32],
    transmission: &'a mut [f32],
    opacity: &'a mut [f32],
    dehazed: &'a mut [f32],
    per_pixel: &'a mut [f32],
}

impl Sources<'_> {
    fn fill(&self, band: Band) {
        let (w, fit) = (self.input.width, self.fitted.input);
        let (lw, lh) = (fit.width, fit.height);
        let (dec, enc) = codec(self.color_space);
        let r = self.fitted.render;
        let mut taps = [(0usize, 0.0f64); 16];
        for i in 0..band.depth.len() {
            let (x, y) = (i as u32 % w, band.y0 + i as u32 / w);
            // Output pixel centres in fitted pixel coordinates: fitted pixel x covers input
            // pixels [x f, (x + 1) f), so x_fit = (x + 0.5) / f - 0.5 (the dropped last
            // partial block clamps).
            let u = (f64::from(x) + 0.5) / self.factor - 0.5;
            let v = (f64::from(y) + 0.5) / self.factor - 0.5;
            let p = (y * w + x) as usize;
            let guide = &self.input.data[p * 3..p * 3 + 3];
            let mut total = 0.0;
            let (x0, y0) = (u.floor() as i64 - 1, v.floor() as i64 - 1);
            for (k, tap) in taps.iter_mut().enumerate() {
                let (tx, ty) = (x0 + (k % 4) as i64, y0 + (k / 4) as i64);
                let (cx, cy) = (tx.clamp(0, i64::from(lw) - 1), ty.clamp(0, i64::from(lh) - 1));
                let q = (cy * i64::from(lw) + cx) as usize;
                let d2 = (tx as f64 - u).powi(2) + (ty as f64 - v).powi(2);
                let c2: f64 = (0..3).map(|c| (f64::from(guide[c]) - f64::from(fit.data[q * 3 + c])).powi(2)).sum();
                let range = (-c2 / (2.0 * SIGMA_RANGE * SIGMA_RANGE)).exp().max(RANGE_FLOOR);
                let wt = (-d2 / (2.0 * SIGMA_SPACE * SIGMA_SPACE)).exp() * range;
                *tap = (q, wt);
                total += wt;
            }
            for tap in taps.iter_mut() {
                tap.1 /= total;
            }
            let mix = |values: &[f32], stride: usize, c: usize| -> f64 {
                taps.iter().map(|&(q, wt)| wt * f64::from(values[q * stride + c])).sum()
            };
            let mix64 = |values: &[f64], c: usize| -> f64 { taps.iter().map(|&(q, wt)| wt * values[q * 3 + c]).sum() };
            for c in 0..3 {
                band.foggy[i * 3 + c] = mix(&r.foggy.data, 3, c) as f32;
                band.clear[i * 3 + c] = mix(&r.clear.data, 3, c) as f32;
            }
            let l = mix(&r.transmission, 1, 0);
            band.transmission[i] = l as f32;
            band.opacity[i] = mix(&r.opacity, 1, 0) as f32;
            // Depth: the average of the neighbours that hit something, where most of them did.
            let (mut z, mut hit) = (0.0, 0.0);
            for &(q, wt) in &taps {
                if r.depth[q] > 0.0 {
                    z += wt * f64::from(r.depth[q]);
                    hit += wt;
                }
            }
            band.depth[i] = if hit >= 0.5 { (z / hit) as f32 } else { 0.0 };
            if self.as_is {
                continue;
            }
            let l = if l.is_finite() { l.clamp(0.0, 1.0) } else { 0.0 };
            let gain = l / (l * l + self.tau * self.tau);
            // The part of the dehazed colour that is the observation as it is takes the input's
            // detail as it is (gain 1).
            let ob =
                if self.fitted.observed.is_empty() { 0.0 } else { mix(self.fitted.observed, 1, 0).clamp(0.0, 1.0) };
            for c in 0..3 {
                let detail = dec(f64::from(guide[c])) - mix64(&self.input_fit, c);
                let dehazed = mix64(&self.dehazed_fit, c) + (ob + (1.0 - ob) * gain) * detail;
                band.dehazed[i * 3 + c] = enc(dehazed.clamp(0.0, 1.0)) as f32;
                band.per_pixel[i * 3 + c] = enc((mix64(&self.per_pixel_fit, c) + gain * detail).clamp(0.0, 1.0)) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::color::{linear_to_srgb, srgb_to_linear};
    use crate::data::scene::downscale_rgb;
    use crate::metrics::psnr;
    use crate::rng::Lcg;

    /// A clear street-like frame: a warm textured wall on the left (near, l = 0.8), a dark blue
    /// road on the right (farther, l = 0.4), with a sharp edge between them that the fog leaves
    /// visible (where the fog makes both sides one colour, no guide can place the edge).
    fn scene(w: u32, h: u32, seed: u64) -> (RgbImage, Vec<f32>) {
        let mut rng = Lcg(seed);
        let mut clear = RgbImage::new(w, h);
        let mut l = vec![0.0f32; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let left = x * 5 < w * 2 + y;
                let t = 0.5 + 0.5 * ((f64::from(x) * 0.9).sin() * (f64::from(y) * 0.7).cos());
                let base = if left { [0.9, 0.55, 0.3] } else { [0.1, 0.15, 0.35] };
                let j = base.map(|b| (b * (0.6 + 0.4 * t) + 0.02 * rng.next_signed()).clamp(0.0, 1.0));
                clear.set(x, y, j.map(|v| v as f32));
                l[(y * w + x) as usize] = if left { 0.8 } else { 0.4 };
            }
        }
        (clear, l)
    }

    fn fog(clear: &RgbImage, l: &[f32], a: [f64; 3]) -> RgbImage {
        let mut out = clear.clone();
        for (i, &t) in l.iter().enumerate() {
            for c in 0..3 {
                let j = srgb_to_linear(f64::from(clear.data[i * 3 + c]));
                out.data[i * 3 + c] = linear_to_srgb(j * f64::from(t) + a[c] * (1.0 - f64::from(t))) as f32;
            }
        }
        out
    }

    #[test]
    fn an_exact_fit_comes_back_at_full_resolution_with_its_detail_and_edges() {
        let a = [0.7, 0.72, 0.75];
        for (seed, factor) in [(1u64, 2u32), (2, 3), (3, 4)] {
            let (w, h) = (24 * factor, 16 * factor);
            let (clear, l) = scene(w, h, seed);
            let foggy = fog(&clear, &l, a);
            // What an exact fit at 1/factor would hand back: the downscaled frames, its own
            // transmission, and as dehazed frame the downscaled clear frame.
            let (fit_foggy, fit_clear) = (downscale_rgb(&foggy, factor), downscale_rgb(&clear, factor));
            let (lw, lh) = (fit_foggy.width, fit_foggy.height);
            let fit_l: Vec<f32> =
                (0..lw * lh).map(|i| l[((i / lw) * factor * w + (i % lw) * factor) as usize]).collect();
            let render = FrameRender {
                foggy: fit_foggy.clone(),
                clear: fit_clear.clone(),
                depth: vec![10.0; (lw * lh) as usize],
                transmission: fit_l,
                opacity: vec![1.0; (lw * lh) as usize],
            };
            let fitted = Fitted {
                input: &fit_foggy,
                render: &render,
                dehazed: &fit_clear,
                per_pixel: &fit_clear,
                observed: &[],
            };
            let up = to_input_resolution(&foggy, factor, &fitted, ColorSpace::Linear, 0.02, false);
            assert_eq!((up.dehazed.width, up.dehazed.height), (w, h));
            let ours = psnr(&up.dehazed, &clear);
            // The fitted frame blown up without the detail, for comparison.
            let plain = to_input_resolution(&foggy, factor, &fitted, ColorSpace::Linear, 0.02, true).render.clear;
            let blown_up = psnr(&plain, &clear);
            assert!(
                ours > 35.0 && ours > blown_up + 6.0,
                "1/{factor}: {ours:.2} dB vs {blown_up:.2} without the detail"
            );
            assert!(up.render.transmission.iter().zip(&l).all(|(a, b)| (a - b).abs() < 0.26));
            // The transmission follows the edge: few pixels land between the two values.
            let mixed = up.render.transmission.iter().filter(|&&t| t > 0.45 && t < 0.75).count();
            assert!(mixed * 50 < l.len(), "1/{factor}: {mixed} of {} pixels straddle the edge", l.len());
            assert!(up.render.depth.iter().all(|&z| (z - 10.0).abs() < 1e-4));
            // Not dehazed: the input exactly.
            let same = to_input_resolution(&foggy, factor, &fitted, ColorSpace::Linear, 0.02, true);
            assert_eq!(same.dehazed.data, foggy.data);
        }
    }

    #[test]
    fn where_the_fog_hides_the_scene_its_noise_is_not_amplified_and_nothing_is_nan() {
        let (w, h, factor) = (32u32, 32u32, 4u32);
        let mut rng = Lcg(9);
        let mut input = RgbImage::new(w, h);
        for v in &mut input.data {
            *v = (0.75 + 0.1 * rng.next_signed()) as f32;
        }
        let fit_input = downscale_rgb(&input, factor);
        let n = (fit_input.width * fit_input.height) as usize;
        let mut depth = vec![0.0f32; n];
        depth[..n / 2].fill(5.0);
        let render = FrameRender {
            foggy: fit_input.clone(),
            clear: fit_input.clone(),
            depth,
            transmission: vec![1e-6; n],
            opacity: vec![0.0; n],
        };
        let fitted =
            Fitted { input: &fit_input, render: &render, dehazed: &fit_input, per_pixel: &fit_input, observed: &[] };
        let up = to_input_resolution(&input, factor, &fitted, ColorSpace::Display, 0.1, false);
        let spread = |img: &RgbImage| img.data.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let (lo, hi) = spread(&up.dehazed);
        assert!(up.dehazed.data.iter().all(|v| v.is_finite()));
        assert!(hi - lo < 0.2, "noise amplified: {lo}..{hi}");
        // Half the fitted pixels hit nothing: the upsampled depth is 5 or 0, never in between.
        assert!(up.render.depth.iter().all(|&z| z == 0.0 || (z - 5.0).abs() < 1e-5));
        assert!(up.render.depth.contains(&0.0) && up.render.depth.iter().any(|&z| z > 0.0));
    }

    #[test]
    fn pixels_returned_as_observed_come_back_as_the_input_at_full_resolution() {
        // Deep fog (l = 1e-6, where the blend's gain would drop the detail), the fitted frame
        // returned as observed: at full resolution the input, detail and noise included.
        let (w, h, factor) = (30u32, 24u32, 3u32);
        let mut rng = Lcg(4);
        let mut input = RgbImage::new(w, h);
        for v in &mut input.data {
            *v = (0.7 + 0.2 * rng.next_signed()) as f32;
        }
        let fit_input = downscale_rgb(&input, factor);
        let n = (fit_input.width * fit_input.height) as usize;
        let render = FrameRender {
            foggy: fit_input.clone(),
            clear: fit_input.clone(),
            depth: vec![50.0; n],
            transmission: vec![1e-6; n],
            opacity: vec![1.0; n],
        };
        let observed = vec![1.0f32; n];
        for cs in [ColorSpace::Linear, ColorSpace::Display] {
            let fitted = Fitted {
                input: &fit_input,
                render: &render,
                dehazed: &fit_input,
                per_pixel: &fit_input,
                observed: &observed,
            };
            let up = to_input_resolution(&input, factor, &fitted, cs, 0.1, false);
            let worst = up.dehazed.data.iter().zip(&input.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "{cs:?}: {worst}");
            // Without the weight, the blend's gain: the detail is gone.
            let blend = to_input_resolution(&input, factor, &Fitted { observed: &[], ..fitted }, cs, 0.1, false);
            let lost = blend.dehazed.data.iter().zip(&input.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(lost > 0.05, "{cs:?}: {lost}");
        }
    }

    #[test]
    fn bilinear_reproduces_a_ramp_between_pixel_centres_and_clamps_at_the_borders() {
        let (lw, lh, factor) = (6u32, 4u32, 3u32);
        let mut low = RgbImage::new(lw, lh);
        for y in 0..lh {
            for x in 0..lw {
                low.set(x, y, [x as f32, y as f32, 1.0]);
            }
        }
        let up = bilinear(&low, factor, lw * factor, lh * factor);
        for y in 0..lh * factor {
            for x in 0..lw * factor {
                // Input pixel x sits at fitted coordinate (x + 0.5) / 3 - 0.5, clamped.
                let u = ((x as f32 + 0.5) / 3.0 - 0.5).clamp(0.0, (lw - 1) as f32);
                let v = ((y as f32 + 0.5) / 3.0 - 0.5).clamp(0.0, (lh - 1) as f32);
                let p = up.get(x, y);
                assert!(
                    (p[0] - u).abs() < 1e-5 && (p[1] - v).abs() < 1e-5 && (p[2] - 1.0).abs() < 1e-6,
                    "{x},{y}: {p:?}"
                );
            }
        }
    }
}
