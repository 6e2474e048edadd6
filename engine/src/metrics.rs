//! Image and depth metrics: PSNR, SSIM (Wang et al. 2004: 11x11 Gaussian window, sigma 1.5,
//! K1 = 0.01, K2 = 0.03, mean over channels and valid window positions), depth MAE, and
//! relative error of fog parameters.

use crate::data::image::RgbImage;

/// Peak signal-to-noise ratio in dB for values in [0, 1]; `f64::INFINITY` for identical images.
pub fn psnr(a: &RgbImage, b: &RgbImage) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height), "psnr: image sizes differ");
    let mse = a.data.iter().zip(&b.data).map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2)).sum::<f64>()
        / a.data.len().max(1) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    }
}

fn gaussian_window() -> [f64; 11] {
    let mut w = [0.0; 11];
    for (i, v) in w.iter_mut().enumerate() {
        let d = i as f64 - 5.0;
        *v = (-d * d / (2.0 * 1.5 * 1.5)).exp();
    }
    let s: f64 = w.iter().sum();
    w.map(|v| v / s)
}

/// Structural similarity, mean over the three channels. Images smaller than 11x11 use the
/// whole image as one window.
pub fn ssim(a: &RgbImage, b: &RgbImage) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height), "ssim: image sizes differ");
    let (w, h) = (a.width as usize, a.height as usize);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let stats = |mx: f64, my: f64, vx: f64, vy: f64, cxy: f64| {
        ((2.0 * mx * my + c1) * (2.0 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    };
    let mut total = 0.0;
    for ch in 0..3 {
        let px = |img: &RgbImage, x: usize, y: usize| f64::from(img.data[(y * w + x) * 3 + ch]);
        if w < 11 || h < 11 {
            let n = (w * h) as f64;
            let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for y in 0..h {
                for x in 0..w {
                    let (p, q) = (px(a, x, y), px(b, x, y));
                    sx += p;
                    sy += q;
                    sxx += p * p;
                    syy += q * q;
                    sxy += p * q;
                }
            }
            let (mx, my) = (sx / n, sy / n);
            total += stats(mx, my, sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
            continue;
        }
        // Separable filtering of x, y, x^2, y^2, xy: horizontal pass then vertical.
        let g = gaussian_window();
        let ow = w - 10;
        let mut rows = vec![[0.0f64; 5]; ow * h];
        for y in 0..h {
            for x in 0..ow {
                let mut acc = [0.0; 5];
                for (k, gk) in g.iter().enumerate() {
                    let (p, q) = (px(a, x + k, y), px(b, x + k, y));
                    acc[0] += gk * p;
                    acc[1] += gk * q;
                    acc[2] += gk * p * p;
                    acc[3] += gk * q * q;
                    acc[4] += gk * p * q;
                }
                rows[y * ow + x] = acc;
            }
        }
        let oh = h - 10;
        let mut sum = 0.0;
        for y in 0..oh {
            for x in 0..ow {
                let mut m = [0.0; 5];
                for (k, gk) in g.iter().enumerate() {
                    let r = rows[(y + k) * ow + x];
                    for i in 0..5 {
                        m[i] += gk * r[i];
                    }
                }
                sum += stats(m[0], m[1], m[2] - m[0] * m[0], m[3] - m[1] * m[1], m[4] - m[0] * m[1]);
            }
        }
        total += sum / (ow * oh) as f64;
    }
    total / 3.0
}

/// Mean absolute depth error over pixels where both are valid (finite and > 0), and the count.
pub fn depth_mae(estimate: &[f32], truth: &[f32]) -> (f64, usize) {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (&e, &t) in estimate.iter().zip(truth) {
        if e.is_finite() && t.is_finite() && t > 0.0 {
            sum += (f64::from(e) - f64::from(t)).abs();
            n += 1;
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::NAN }, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> f32) -> RgbImage {
        let mut i = RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let v = f(x, y);
                i.set(x, y, [v, v * 0.5, 1.0 - v]);
            }
        }
        i
    }

    #[test]
    fn psnr_by_hand() {
        let a = RgbImage::new(4, 4);
        let mut b = RgbImage::new(4, 4);
        b.data.iter_mut().for_each(|v| *v = 0.1);
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-6); // mse 0.01 (0.1 in f32) -> 20 dB
        assert_eq!(psnr(&a, &a), f64::INFINITY);
    }

    #[test]
    fn ssim_is_one_for_identical_and_drops_with_noise_and_blur() {
        let a = img(40, 30, |x, y| ((x * 7 + y * 13) % 17) as f32 / 17.0);
        assert!((ssim(&a, &a) - 1.0).abs() < 1e-12);
        let mut noisy = a.clone();
        for (i, v) in noisy.data.iter_mut().enumerate() {
            *v = (*v + if i % 2 == 0 { 0.1 } else { -0.1 }).clamp(0.0, 1.0);
        }
        let s_noise = ssim(&a, &noisy);
        let flat = img(40, 30, |_, _| 0.5);
        let s_flat = ssim(&a, &flat);
        assert!(s_noise < 0.99 && s_noise > s_flat, "noise {s_noise} flat {s_flat}");
        assert!(ssim(&a, &noisy) == ssim(&noisy, &a), "symmetric");
        let small = img(5, 5, |x, _| x as f32 / 5.0);
        assert!((ssim(&small, &small) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn depth_mae_ignores_invalid_truth() {
        let (mae, n) = depth_mae(&[1.0, 2.0, 3.0, 9.0], &[1.5, 0.0, 2.0, f32::NAN]);
        assert_eq!(n, 2);
        assert!((mae - 0.75).abs() < 1e-12);
    }
}
