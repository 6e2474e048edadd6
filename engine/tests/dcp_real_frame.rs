//! The dark-channel-prior baseline on a real foggy/snowy automotive frame (Seeing Through Fog,
//! `shared/data/stf_city_snow_00100.png`). There is no clear ground truth, so the test asserts
//! physical plausibility only: the airlight is brighter than the median pixel and close to grey,
//! the transmission lies in (0, 1], the far street (around the vanishing point) gains local contrast,
//! nothing is NaN, and two runs give identical bits.

use scatternerf::data::image::RgbImage;
use scatternerf::data::image_io::{image_size, load_rgb};
use scatternerf::dehaze;
use std::path::PathBuf;

fn frame() -> Option<RgbImage> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/stf_city_snow_00100.png");
    if !path.exists() {
        assert!(std::env::var("CI").is_err(), "the shared test frame {} is missing in CI", path.display());
        eprintln!("SKIPPED: {} not found (it ships in shared/ beside the repository)", path.display());
        return None;
    }
    let size = image_size(&path, "image").unwrap();
    Some(load_rgb(&path, "image", size).unwrap())
}

fn luminance(img: &RgbImage, i: usize) -> f64 {
    0.2126 * f64::from(img.data[i * 3])
        + 0.7152 * f64::from(img.data[i * 3 + 1])
        + 0.0722 * f64::from(img.data[i * 3 + 2])
}

fn edge_contrast(img: &RgbImage, x0: u32, x1: u32, y0: u32, y1: u32) -> f64 {
    let mut sum = 0.0;
    for y in y0..y1 {
        for x in x0..x1 - 1 {
            let i = (y * img.width + x) as usize;
            sum += (luminance(img, i + 1) - luminance(img, i)).abs();
        }
    }
    sum / (f64::from(y1 - y0) * f64::from(x1 - x0 - 1))
}

#[test]
fn dark_channel_prior_is_plausible_on_the_real_snow_frame() {
    let Some(img) = frame() else { return };
    assert_eq!((img.width, img.height), (1920, 1024));
    let d = dehaze::dehaze(&img);
    let mut lum: Vec<f64> = (0..img.pixels()).map(|i| luminance(&img, i)).collect();
    lum.sort_by(f64::total_cmp);
    let median = lum[lum.len() / 2];
    let a = d.airlight;
    let a_lum = 0.2126 * a[0] + 0.7152 * a[1] + 0.0722 * a[2];
    assert!(a_lum > median, "airlight {a:?} (luminance {a_lum}) not brighter than the median pixel {median}");
    let spread = a.iter().cloned().fold(f64::MIN, f64::max) - a.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread < 0.1, "airlight {a:?} is not close to grey");
    assert!(d.transmission.iter().all(|&t| t > 0.0 && t <= 1.0));
    assert!(d.image.is_finite());
    // The far street around the vanishing point (x 800-1200, y 320-520 of 1920x1024).
    // Local contrast: mean absolute luminance difference between horizontal neighbours in
    // the far street around the vanishing point (x 800-1200, y 320-520 of 1920x1024). Haze
    // scales every detail by the transmission, so removing it must raise this.
    let (before, after) = (edge_contrast(&img, 800, 1200, 320, 520), edge_contrast(&d.image, 800, 1200, 320, 520));
    assert!(after > 1.2 * before, "far-region local contrast {before} -> {after}");
    let again = dehaze::dehaze(&img);
    assert_eq!(again.image, d.image, "not bit-identical between runs");
    eprintln!("STF frame: airlight {a:?}, far-region local contrast {before:.4} -> {after:.4}");
}
