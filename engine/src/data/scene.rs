//! A loaded scene: frames with their images, cameras, optional depth and ground truth.

use super::camera::{Intrinsics, Pose};
use super::image::RgbImage;
use serde::{Deserialize, Serialize};

/// Train or held-out test frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used for fitting.
    Train,
    /// Held out for evaluation.
    Test,
}

/// The fog a synthetic or fog-chamber scene was made with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FogTruth {
    /// Extinction in 1/(scene unit); for spatially varying fog, the value at height 0.
    pub sigma_p: f64,
    /// Airlight colour in the images' encoding.
    pub airlight: [f64; 3],
    /// `homogeneous` (default) or `height` (sigma_p * exp(-y / height_scale)).
    #[serde(default)]
    pub kind: Option<String>,
    /// Scale height of height fog (scene units).
    #[serde(default)]
    pub height_scale: Option<f64>,
}

/// One frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The image file's stem (output files are named after it).
    pub stem: String,
    /// The image as loaded, values in [0, 1] in the file's encoding (sRGB for 8-bit PNG/JPEG).
    pub image: RgbImage,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera-to-world, OpenGL convention.
    pub pose: Pose,
    /// z-depth in scene units per pixel (0 where there is no measurement).
    pub depth: Option<Vec<f32>>,
    /// Ground-truth clear image (synthetic / fog-chamber data only).
    pub clear: Option<RgbImage>,
    /// Train or test.
    pub split: Split,
}

/// A scene: frames plus what is known about it.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The folder it was loaded from.
    pub root: std::path::PathBuf,
    /// All frames, in file order.
    pub frames: Vec<Frame>,
    /// Fog ground truth, if the scene has one.
    pub fog_truth: Option<FogTruth>,
    /// Depth PNG value times this is metres (nerfstudio's `depth_unit_scale_factor`).
    pub depth_unit_scale: f64,
    /// What the loader ignored or worked around, for the user to see.
    pub warnings: Vec<String>,
    /// Every file the scene was read from (an output folder must not hold any of them).
    pub inputs: Vec<std::path::PathBuf>,
}

/// Where the scene sits for the sampler: contraction centre and radius, sample range.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalization {
    /// Contraction centre (scene units).
    pub centre: [f64; 3],
    /// Inner radius: linear sampling and encoding inside, contracted outside.
    pub radius: f64,
    /// First sample distance.
    pub near: f64,
    /// Last sample distance; the medium continues analytically beyond.
    pub far: f64,
}

/// The smallest spread of the cameras' viewing directions, as the least eigenvalue of the mean
/// of I - d d^T over their optical axes d, above which a capture counts as object-centric
/// (cameras around a subject): about 8 degrees rms either way. A driving clip's axes sway by a
/// degree or two.
pub const OBJECT_CENTRIC_SPREAD: f64 = 0.02;

impl Normalization {
    /// Where the scene sits. A driving clip (the cameras look one way): centre = mean camera
    /// position; radius = the path's half extent plus the median measured ray distance, or
    /// without depth twice the path's half extent (scenes in arbitrary units, e.g. COLMAP's,
    /// then still get a radius of their own scale). An object-centric capture ([`look_at`]: the
    /// cameras' axes converge in front of them): centre = the point nearest to every axis,
    /// radius = the median camera distance to it, so that the subject is inside, at the inner
    /// region's full resolution, and the room around it is contracted (instant-ngp's unit cube
    /// and aabb play this part). near = 1% of the radius, far = 20 radii.
    pub fn of(scene: &Scene) -> Normalization {
        if let Some((centre, radius)) = look_at(scene) {
            return Normalization { centre, radius, near: 0.01 * radius, far: 20.0 * radius };
        }
        let n = scene.frames.len().max(1) as f64;
        let mut centre = [0.0; 3];
        for f in &scene.frames {
            for (a, c) in centre.iter_mut().enumerate() {
                *c += f.pose[a][3] / n;
            }
        }
        let spread = scene
            .frames
            .iter()
            .map(|f| (0..3).map(|a| (f.pose[a][3] - centre[a]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        let mut depths: Vec<f64> = scene
            .frames
            .iter()
            .filter_map(|f| f.depth.as_ref())
            .flatten()
            .filter(|d| d.is_finite() && **d > 0.0)
            .map(|&d| f64::from(d))
            .collect();
        // Without depth, twice the path's half extent; a single camera (or cameras at one
        // spot) gives no scale at all: one unit.
        let median = crate::stats::median(&mut depths).unwrap_or(if spread > 0.0 { 2.0 * spread } else { 1.0 });
        let radius = (spread + median).max(1e-3);
        Normalization { centre, radius, near: 0.01 * radius, far: 20.0 * radius }
    }
}

/// For an object-centric capture, the point nearest (least squares) to every camera's optical
/// axis and the median camera distance to it: when the axes spread by more than
/// [`OBJECT_CENTRIC_SPREAD`] and the point lies in front of at least 90% of the cameras. None
/// for a clip whose cameras look one way (the point is then ill-determined) or away from each
/// other.
pub fn look_at(scene: &Scene) -> Option<([f64; 3], f64)> {
    let n = scene.frames.len();
    if n < 3 {
        return None;
    }
    let (mut a, mut b) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
    let axis = |f: &Frame| [0, 1, 2].map(|k| -f.pose[k][2]);
    let origin = |f: &Frame| [0, 1, 2].map(|k| f.pose[k][3]);
    for f in &scene.frames {
        let (d, o) = (axis(f), origin(f));
        for i in 0..3 {
            for j in 0..3 {
                let m = f64::from(u8::from(i == j)) - d[i] * d[j];
                a[i][j] += m / n as f64;
                b[i] += m * o[j] / n as f64;
            }
        }
    }
    if crate::stats::symmetric_min_eigenvalue(a) < OBJECT_CENTRIC_SPREAD {
        return None;
    }
    let x = crate::stats::solve3(a, b)?;
    let mut distances = Vec::with_capacity(n);
    let mut in_front = 0;
    for f in &scene.frames {
        let (d, o) = (axis(f), origin(f));
        let v = [0, 1, 2].map(|k| x[k] - o[k]);
        in_front += usize::from((0..3).map(|k| v[k] * d[k]).sum::<f64>() > 0.0);
        distances.push((0..3).map(|k| v[k] * v[k]).sum::<f64>().sqrt());
    }
    if in_front * 10 < n * 9 {
        return None;
    }
    let radius = crate::stats::median(&mut distances)?;
    (radius.is_finite() && radius > 1e-6).then_some((x, radius))
}

/// The accepted range of `depth_unit_scale_factor` (scene units per depth-PNG step): from a
/// nanometre to a kilometre per step keeps every 16-bit value finite and non-zero in f32.
pub const DEPTH_UNIT_SCALE_RANGE: std::ops::RangeInclusive<f64> = 1e-9..=1e3;

/// Why a depth unit scale is unusable, if it is.
pub fn check_depth_unit_scale(v: f64) -> Result<(), String> {
    if DEPTH_UNIT_SCALE_RANGE.contains(&v) {
        Ok(())
    } else {
        Err(format!(
            "{v} is outside {:e}..={:e} (scene units per step of the 16-bit depth PNG)",
            DEPTH_UNIT_SCALE_RANGE.start(),
            DEPTH_UNIT_SCALE_RANGE.end()
        ))
    }
}

impl Scene {
    /// Frames of one split.
    pub fn split(&self, s: Split) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(move |f| f.split == s)
    }
}

impl Scene {
    /// Total pixels over all frames.
    pub fn pixel_count(&self) -> u64 {
        self.frames.iter().map(|f| u64::from(f.image.width) * u64::from(f.image.height)).sum()
    }

    /// The scene with every frame shrunk by an integer `factor` ([`Frame::downscaled`]).
    /// Factor 1 is a copy.
    pub fn downscaled(&self, factor: u32) -> Scene {
        let mut out = self.clone();
        for f in &mut out.frames {
            *f = f.downscaled(factor);
        }
        out
    }
}

impl Frame {
    /// The frame with its image, clear image and depth map shrunk by an integer `factor` (box
    /// filter over factor x factor blocks; depth averages only measured pixels) and its
    /// intrinsics scaled to match ([`Intrinsics::downscaled`]). Factor 1 is a copy.
    pub fn downscaled(&self, factor: u32) -> Frame {
        let factor = factor.max(1);
        if factor == 1 {
            return self.clone();
        }
        let (src_w, src_h) = (self.image.width, self.image.height);
        let (w, h) = ((src_w / factor).max(1), (src_h / factor).max(1));
        let shrink = |img: &RgbImage| downscale_rgb(img, factor);
        let depth = self.depth.as_ref().map(|d| {
            let mut o = vec![0.0f32; (w * h) as usize];
            for y in 0..h {
                for x in 0..w {
                    let (mut s, mut n) = (0.0f32, 0.0f32);
                    for dy in 0..factor {
                        for dx in 0..factor {
                            let (sx, sy) = ((x * factor + dx).min(src_w - 1), (y * factor + dy).min(src_h - 1));
                            let z = d[(sy * src_w + sx) as usize];
                            if z > 0.0 {
                                s += z;
                                n += 1.0;
                            }
                        }
                    }
                    o[(y * w + x) as usize] = if n > 0.0 { s / n } else { 0.0 };
                }
            }
            o
        });
        Frame {
            stem: self.stem.clone(),
            image: shrink(&self.image),
            intrinsics: self.intrinsics.downscaled(factor),
            pose: self.pose,
            depth,
            clear: self.clear.as_ref().map(shrink),
            split: self.split,
        }
    }
}

/// `img` shrunk by an integer `factor` (box filter over factor x factor blocks, in its own
/// encoding): floor(width / factor) x floor(height / factor), at least 1 x 1, the last partial
/// block of each row and column dropped.
pub fn downscale_rgb(img: &RgbImage, factor: u32) -> RgbImage {
    let factor = factor.max(1);
    let (w, h) = ((img.width / factor).max(1), (img.height / factor).max(1));
    let mut o = RgbImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for dy in 0..factor {
                for dx in 0..factor {
                    let p = img.get((x * factor + dx).min(img.width - 1), (y * factor + dy).min(img.height - 1));
                    for c in 0..3 {
                        acc[c] += p[c];
                    }
                }
            }
            let n = (factor * factor) as f32;
            o.set(x, y, acc.map(|v| v / n));
        }
    }
    o
}

/// A test scene of 10 frames (16x8) on a 100-degree arc of radius 4 around `subject`, 0.5
/// above it, up +z, each looking at it: an object-centric capture.
#[cfg(test)]
pub(crate) fn arc_around(subject: [f64; 3]) -> Scene {
    use crate::data::synthetic::{generate, SyntheticConfig};
    let mut ring = generate(&SyntheticConfig { width: 16, height: 8, frames: 10, ..Default::default() });
    for (k, f) in ring.frames.iter_mut().enumerate() {
        let a = (k as f64 / 9.0 - 0.5) * 100f64.to_radians();
        let o = [subject[0] + 4.0 * a.cos(), subject[1] + 4.0 * a.sin(), subject[2] + 0.5];
        let back = [0, 1, 2].map(|i| o[i] - subject[i]);
        let norm = back.iter().map(|v| v * v).sum::<f64>().sqrt();
        let z = back.map(|v| v / norm);
        let x = [-z[1], z[0], 0.0].map(|v| v / z[0].hypot(z[1]));
        let y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
        f.pose = [[x[0], y[0], z[0], o[0]], [x[1], y[1], z[1], o[1]], [x[2], y[2], z[2], o[2]], [0.0, 0.0, 0.0, 1.0]];
    }
    ring
}

#[cfg(test)]
mod tests {
    use super::{look_at, Normalization};
    use crate::data::synthetic::{generate, SyntheticConfig};

    #[test]
    fn cameras_around_a_subject_centre_on_it_and_a_driving_clip_on_its_path() {
        for seed in 1..=6 {
            let street = generate(&SyntheticConfig { width: 16, height: 8, frames: 12, seed, ..Default::default() });
            assert!(look_at(&street).is_none(), "seed {seed}: a street clip is not object-centric");
        }
        // 10 cameras on a 100-degree arc of radius 4 around (1, 2, -3), up +z, looking at it.
        let subject = [1.0, 2.0, -3.0];
        let mut ring = super::arc_around(subject);
        let (c, r) = look_at(&ring).expect("an arc of cameras around a subject");
        assert!((0..3).all(|k| (c[k] - subject[k]).abs() < 1e-9), "{c:?}");
        assert!((r - 16.25f64.sqrt()).abs() < 1e-9, "{r}");
        let n = Normalization::of(&ring);
        assert_eq!((n.centre, n.radius), (c, r));
        // Turned around (looking away from the centre), they are not.
        for f in &mut ring.frames {
            for row in 0..3 {
                f.pose[row][2] = -f.pose[row][2];
                f.pose[row][0] = -f.pose[row][0];
            }
        }
        assert!(look_at(&ring).is_none());
    }

    #[test]
    fn downscaling_keeps_the_rays_through_block_centres() {
        let s = generate(&SyntheticConfig { width: 40, height: 24, frames: 2, ..Default::default() });
        let d = s.downscaled(4);
        let (a, b) = (&s.frames[0], &d.frames[0]);
        assert_eq!((b.image.width, b.image.height), (10, 6));
        assert_eq!(d.pixel_count(), 120);
        // The centre of low-res pixel (2, 1) is the centre of the 4x4 block starting at (8, 4).
        let r_lo = crate::data::camera::ray(&b.intrinsics, &b.pose, 2.5, 1.5);
        let r_hi = crate::data::camera::ray(&a.intrinsics, &a.pose, 10.0, 6.0);
        for k in 0..3 {
            assert!((r_lo.dir[k] - r_hi.dir[k]).abs() < 1e-12);
        }
        let mean: f32 = (0..4)
            .flat_map(|dy| (0..4).map(move |dx| (dx, dy)))
            .map(|(dx, dy)| a.image.get(8 + dx, 4 + dy)[1])
            .sum::<f32>()
            / 16.0;
        assert!((b.image.get(2, 1)[1] - mean).abs() < 1e-6);
        assert!(b.depth.as_ref().unwrap().iter().all(|z| z.is_finite()));
    }
}
