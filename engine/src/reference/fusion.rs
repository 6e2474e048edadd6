//! Multi-view fused dehazing, the specification of `dehaze_fused.comp`: a surface point seen
//! by many frames, from many distances, is recovered from all of them, each observation
//! inverted through its own path's transmission and weighted by the inverse of its variance.
//!
//! For an output pixel with surface distance t (the best depth available), X = o + t d. Every
//! view g whose image contains X, whose own depth there agrees with |X - o_g| (the occlusion
//! test) and whose pixel footprint at X is not much coarser than the output's, gives
//!
//!   J_g = (I_g(X) - A (1 - l_g)) / l_g,   l_g = exp(-tau_g),  tau_g = optical depth o_g -> X,
//!   var_g = (s_obs^2 + (r_g (k_r + m_g))^2) / l_g^2 + ((I_g - A) / l_g)^2 (k_tau tau_g)^2 + s_A^2 ((1 - l_g) / l_g)^2
//!
//! (observation noise and misregistration: the range r_g of the pixels interpolated times k_r
//! plus m_g, the pixels one standard deviation of the output pixel's depth moves the point in
//! view g; all amplified by 1 / l; plus the fog's own uncertainty: a relative error
//! k_tau in tau moves J by (I - A) / l times k_tau tau, an airlight error s_A by s_A (1 - l) / l). The fitted clear render J_fit is one
//! more estimate with variance s_render^2. The output is the inverse-variance mean, per
//! channel, clamped to [0, 1]; its standard deviation is the confidence the caller reports.
//! Pixels with no measured surface (sky, beyond the sensor, a clip without depth) are left to
//! the caller ([`fuse_pixel`] returns None).

use super::height_fog::HeightProfile;
use crate::data::camera::{project, ray, Intrinsics, Pose};
use serde::Serialize;

/// One frame as the fusion reads it.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Its camera.
    pub intrinsics: &'a Intrinsics,
    /// Its pose.
    pub pose: &'a Pose,
    /// Observed colour, compositing space, row-major RGB; None for a camera without an image
    /// (a new pose: only its geometry is used).
    pub image: Option<&'a [f32]>,
    /// Distance along each pixel's ray to the surface, scene units; 0 where nothing is known.
    pub distance: &'a [f32],
    /// Per pixel: whether `distance` was measured (a depth sensor) rather than fitted. Only
    /// measured pixels are fused (and the sensor's holes amid them, [`hole_surface`]): a
    /// fitted surface in the sky or the far field is consistent across views yet wrong, the
    /// views found through it see other things, and its own
    /// inversion is better left to the caller's per-pixel blend with the render's
    /// transmission (measured: fused 14.9 dB on the sky of a dense-fog street, per pixel 20.0).
    pub measured: &'a [bool],
    /// Per pixel: the standard deviation of `distance` (scene units).
    pub distance_std: &'a [f32],
    /// Per pixel: the render's medium transmission to its surface, the path of
    /// [`PathMedium::Rendered`].
    pub transmission: &'a [f32],
}

/// The medium the light crosses between a surface point and a camera.
#[derive(Debug, Clone, Copy)]
pub enum PathMedium {
    /// Constant extinction (1 / scene unit) and airlight (compositing space).
    Homogeneous {
        /// sigma_p.
        sigma_p: f64,
        /// c_p.
        airlight: [f64; 3],
    },
    /// Whatever medium the fit has, as its render saw it: each view's path is the render's
    /// transmission at the pixel that sees the point ([`View::transmission`]), the in-scatter
    /// the airlight times its complement. The fusion of the `field` medium: the grid's
    /// integral along the measured path (tried first, removed) did not match what the fit
    /// renders (0.32 vs 0.39 mean on a ground-fog street, fused 1.4 dB below per pixel),
    /// because the fit fixes the fog and the geometry together; the render is what the
    /// per-pixel inversion, which beat it, already uses.
    Rendered {
        /// c_p.
        airlight: [f64; 3],
    },
    /// Height fog, extinction sigma_p e^{-(h - base) / scale} at height h along `profile.up`,
    /// with one airlight: its in-scatter along any path is still A (1 - l), so only the
    /// optical depth differs from the homogeneous medium's ([`super::height_fog`]).
    Height {
        /// Extinction at the profile's base height.
        sigma_p: f64,
        /// Where and how fast it falls with height.
        profile: HeightProfile,
        /// c_p.
        airlight: [f64; 3],
    },
}

/// What the medium does to light along one path: its optical depth and the airlight it
/// scatters into the path (compositing space): I = J exp(-tau) + inscatter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Path {
    /// Optical depth.
    pub tau: f64,
    /// In-scattered light.
    pub inscatter: [f64; 3],
}

impl PathMedium {
    /// The path from camera `a` to surface point `b`, which `view`'s pixel `pixel` sees.
    pub fn path(&self, a: [f64; 3], b: [f64; 3], view: &View<'_>, pixel: usize) -> Path {
        let len = dist(a, b);
        let homogeneous =
            |tau: f64, airlight: [f64; 3]| Path { tau, inscatter: airlight.map(|c| c * -(-tau).exp_m1()) };
        match *self {
            PathMedium::Homogeneous { sigma_p, airlight } => homogeneous(sigma_p * len, airlight),
            PathMedium::Height { sigma_p, profile, airlight } => homogeneous(sigma_p * profile.length(a, b), airlight),
            PathMedium::Rendered { airlight } => {
                let l = f64::from(view.transmission[pixel]);
                let tau = if l > 0.0 { -l.min(1.0).ln() } else { f64::INFINITY };
                homogeneous(tau, airlight)
            }
        }
    }
}

/// The stated noise model of the fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// Standard deviation of an observed pixel (compositing space).
    pub observation: f64,
    /// Relative uncertainty of a path's optical depth.
    pub optical_depth_rel: f64,
    /// Standard deviation of the airlight (compositing space): an error dA moves an inversion
    /// by dA (1 - l) / l.
    pub airlight: f64,
    /// A resampled observation's misregistration error, as a fraction of the range of the
    /// pixels it interpolates (0 on flat surfaces, large on edges).
    pub resampling: f64,
    /// Standard deviation of the fitted clear render's error where nothing hides the surface:
    /// at a pixel whose path has transmission l, s_render / l (the fit saw the surface only
    /// through that fog, and what it learned of it is scaled by l).
    pub render: f64,
    /// The occlusion test: a view sees X when its own distance there is within this fraction
    /// of |X - o_g|.
    pub occlusion_rel: f64,
    /// Views whose pixel footprint at X exceeds the output's by more than this factor are
    /// skipped: their pixel is a blur of the output's.
    pub max_footprint_ratio: f64,
    /// Views with a transmission below this are skipped (they carry no signal).
    pub min_transmission: f64,
    /// A view is fused only where its inversion lies within this many combined standard
    /// deviations of the target's own (when the target has an observation).
    pub consistency_sigmas: f64,
    /// Scale of the whole misregistration slack (resampling and depth shift): 1 as stated,
    /// or as [`calibrate`] measured it.
    pub misregistration: f64,
    /// The per-pixel blend's weight on the inversion, l^2 / (l^2 + blend^2)
    /// ([`crate::render::blend_observation`]; [`crate::render::OBSERVATION_TAU`]): where no
    /// surface was measured, the inversion's error is the fitted surface's, not the pixel noise
    /// the calibration measures (with the calibrated ratio instead, the far pixels of a ground-fog
    /// street fell from 14.3 to 12.4 dB).
    pub blend: f64,
}

/// One fused pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    /// The clear colour, compositing space.
    pub color: [f64; 3],
    /// Its standard deviation per channel (from the noise model).
    pub std: [f64; 3],
    /// Observations fused (the render not counted).
    pub views: u32,
}

pub(super) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// Bilinear sample of an RGB image at continuous pixel coordinates (centres at +0.5), edges
/// clamped, and the range (max - min) of the four pixels it reads, per channel: how much a
/// small misregistration can move it.
pub fn bilinear(image: &[f32], width: u32, height: u32, u: f64, v: f64) -> ([f64; 3], [f64; 3]) {
    let (x, y) = ((u - 0.5).clamp(0.0, f64::from(width - 1)), (v - 0.5).clamp(0.0, f64::from(height - 1)));
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = (x - f64::from(x0), y - f64::from(y0));
    let at = |xx: u32, yy: u32, c: usize| f64::from(image[((yy * width + xx) * 3) as usize + c]);
    let value = [0, 1, 2].map(|c| {
        let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
        let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
        top * (1.0 - fy) + bottom * fy
    });
    let range = [0, 1, 2].map(|c| {
        let taps = [at(x0, y0, c), at(x1, y0, c), at(x0, y1, c), at(x1, y1, c)];
        taps.iter().fold(f64::MIN, |m, &t| m.max(t)) - taps.iter().fold(f64::MAX, |m, &t| m.min(t))
    });
    (value, range)
}

/// Catmull-Rom (bicubic) interpolation of an RGB image at pixel coordinates (u, v) (pixel
/// centres at +0.5), the taps clamped at the border. Where [`bilinear`] averages its taps, this
/// keeps a texture's contrast: a bilinear sample at fractional offset f has the response
/// 1 - 2 f (1 - f) (1 - cos 2 pi k) at k cycles a pixel, a 4% loss at 9 pixels a period on
/// average, which a fog measurement reads as fog.
pub fn catmull_rom(image: &[f32], width: u32, height: u32, u: f64, v: f64) -> [f64; 3] {
    let (x, y) = ((u - 0.5).clamp(0.0, f64::from(width - 1)), (v - 0.5).clamp(0.0, f64::from(height - 1)));
    let (x0, y0) = (x.floor(), y.floor());
    let weights = |t: f64| {
        let (t2, t3) = (t * t, t * t * t);
        [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2]
    };
    let (wx, wy) = (weights(x - x0), weights(y - y0));
    let tap = |base: f64, k: usize, size: u32| (base as i64 + k as i64 - 1).clamp(0, i64::from(size) - 1) as usize;
    [0, 1, 2].map(|c| {
        let mut sum = 0.0;
        for (j, wyj) in wy.iter().enumerate() {
            let row = tap(y0, j, height) * width as usize;
            for (i, wxi) in wx.iter().enumerate() {
                sum += wxi * wyj * f64::from(image[(row + tap(x0, i, width)) * 3 + c]);
            }
        }
        sum
    })
}

/// One view's inversion of surface point `x`: colour and variance per channel.
#[derive(Debug, Clone, Copy)]
struct Observation {
    color: [f64; 3],
    /// The colour observed (compositing space), before the inversion.
    observed: [f64; 3],
    /// Distance from the view's camera to the point.
    distance: f64,
    /// The view's camera.
    origin: [f64; 3],
    /// The path's transmission.
    l: f64,
    /// Misregistration slack per channel (0 for the view's own pixel).
    slack: [f64; 3],
    /// Variance of the error independent between views (the pixel's noise).
    var: [f64; 3],
    /// Standard deviation of the error all views share (the fog's and the airlight's).
    shared: [f64; 3],
}

/// Pixel footprint of `view` at `x`: distance over focal length.
fn footprint_at(view: &View<'_>, x: [f64; 3]) -> f64 {
    dist([view.pose[0][3], view.pose[1][3], view.pose[2][3]], x) / view.intrinsics.fx
}

/// Where a view finds the output pixel's surface point: its own pixel (no projection, no
/// occlusion test), or by projecting it, which a depth error `std` along the output ray
/// `dir` moves.
#[derive(Debug, Clone, Copy)]
enum Finding {
    Own(usize),
    Projected { dir: [f64; 3], std: f64 },
}

/// Inverts `view`'s observation of `x` through its own path: None where it has no image, does
/// not see `x` (outside, behind, occluded: its own distance there disagrees) or the fog hides
/// it.
fn observe(
    view: &View<'_>,
    x: [f64; 3],
    medium: &PathMedium,
    noise: &NoiseModel,
    finding: Finding,
) -> Option<Observation> {
    let image = view.image?;
    let o = [view.pose[0][3], view.pose[1][3], view.pose[2][3]];
    let d = dist(o, x);
    let (obs, slack, pixel) = match finding {
        Finding::Own(i) => ([0, 1, 2].map(|c| f64::from(image[i * 3 + c])), [0.0; 3], i),
        Finding::Projected { dir, std } => {
            let (u, v, _) = project(view.intrinsics, view.pose, x)?;
            let (vw, vh) = (view.intrinsics.width, view.intrinsics.height);
            let pixel = (v as u32 * vw + u as u32) as usize;
            let seen = f64::from(view.distance[pixel]);
            if seen.is_nan() || seen <= 0.0 || (seen - d).abs() > noise.occlusion_rel * d {
                return None;
            }
            // How far (pixels) one standard deviation of depth error moves the point here.
            let moved = [0, 1, 2].map(|k| x[k] + std * dir[k]);
            let shift = match project(view.intrinsics, view.pose, moved) {
                Some((mu, mv, _)) => (mu - u).hypot(mv - v),
                None => view.intrinsics.fx * std / d,
            };
            let (value, range) = bilinear(image, vw, vh, u, v);
            (value, range.map(|r| r * (noise.resampling + shift) * noise.misregistration), pixel)
        }
    };
    let Path { tau, inscatter } = medium.path(o, x, view, pixel);
    let l = (-tau).exp();
    if l < noise.min_transmission {
        return None;
    }
    let mut out = Observation {
        color: [0.0; 3],
        observed: obs,
        distance: d,
        origin: o,
        l,
        slack,
        var: [0.0; 3],
        shared: [0.0; 3],
    };
    for c in 0..3 {
        // (I - S) / l, written as the excess over the path's mean airlight (S = A (1 - l) for
        // a homogeneous medium) so the fog's error term reads (I - A) / l.
        let a = if l < 1.0 { inscatter[c] / (1.0 - l) } else { 0.0 };
        let excess = (obs[c] - a) / l;
        out.color[c] = excess + a;
        out.var[c] = (noise.observation.powi(2) + slack[c].powi(2)) / (l * l);
        out.shared[c] = (excess * noise.optical_depth_rel * tau).hypot(noise.airlight * (1.0 - l) / l);
    }
    Some(out)
}

/// Least measured neighbours (of the 8) for [`hole_surface`] to fill a pixel.
pub const HOLE_MIN_NEIGHBOURS: usize = 6;

/// The surface of a pixel the sensor missed amid pixels it measured (a stereo matching failure,
/// a LiDAR dropout), so that it is fused as they are: at least [`HOLE_MIN_NEIGHBOURS`] of its 8
/// neighbours in `view` measured, all within `occlusion_rel` of their mean m (one surface, no
/// edge), and the pixel's own fitted surface there too (nothing in front). Its distance is m,
/// its standard deviation the neighbours' largest departure from m (at least 1% of m). None
/// otherwise: the sky, the field beyond the sensor's range, an occlusion edge.
pub fn hole_surface(view: &View<'_>, index: usize, occlusion_rel: f64) -> Option<(f64, f64)> {
    let (w, h) = (view.intrinsics.width as i64, view.intrinsics.height as i64);
    let (x, y) = ((index as i64) % w, (index as i64) / w);
    let mut near = [0.0f64; 8];
    let mut n = 0;
    for (dx, dy) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
        let (u, v) = (x + dx, y + dy);
        if u < 0 || v < 0 || u >= w || v >= h {
            continue;
        }
        let k = (v * w + u) as usize;
        let d = f64::from(view.distance[k]);
        if view.measured[k] && d > 0.0 && d.is_finite() {
            near[n] = d;
            n += 1;
        }
    }
    if n < HOLE_MIN_NEIGHBOURS {
        return None;
    }
    let m = near[..n].iter().sum::<f64>() / n as f64;
    let spread = near[..n].iter().map(|d| (d - m).abs()).fold(0.0, f64::max);
    let fitted = f64::from(view.distance[index]);
    if spread > occlusion_rel * m || (fitted - m).abs() > occlusion_rel * m {
        return None;
    }
    Some((m, spread.max(0.01 * m)))
}

/// Fuses pixel `index` of `views[target]`: the inverse-variance mean of every view's
/// inversion at the pixel's surface point and of the fitted clear render `render` (compositing
/// space). None where the pixel has no measured surface distance.
pub fn fuse_pixel(
    views: &[View<'_>],
    target: usize,
    index: usize,
    render: [f64; 3],
    medium: &PathMedium,
    noise: &NoiseModel,
) -> Option<Fused> {
    let t_view = &views[target];
    let t = f64::from(t_view.distance[index]);
    if !(t > 0.0 && t.is_finite()) {
        return None;
    }
    let (t, t_std) = if t_view.measured[index] {
        (t, f64::from(t_view.distance_std[index]))
    } else {
        hole_surface(t_view, index, noise.occlusion_rel)?
    };
    let w = t_view.intrinsics.width as usize;
    let r = ray(t_view.intrinsics, t_view.pose, (index % w) as f64 + 0.5, (index / w) as f64 + 0.5);
    let x = [0, 1, 2].map(|k| r.origin[k] + t * r.dir[k]);
    let footprint = t / t_view.intrinsics.fx;
    // The target's own observation, when it has one, is the anchor of the consistency test.
    let anchor = observe(t_view, x, medium, noise, Finding::Own(index));
    let projected = Finding::Projected { dir: r.dir, std: t_std };
    let (mut sum, mut weight, mut shared) = ([0.0; 3], [0.0; 3], [0.0; 3]);
    let mut used = 0;
    for (g, view) in views.iter().enumerate() {
        let obs = if g == target { anchor } else { observe(view, x, medium, noise, projected) };
        let Some(obs) = obs else { continue };
        if g != target {
            if footprint_at(view, x) > noise.max_footprint_ratio * footprint {
                continue;
            }
            // A view whose inversion disagrees with the anchor beyond the gate sees something
            // else there (a wrong depth, a moving object, a missed occlusion). The shared error
            // moves both alike; only its difference counts.
            if let Some(a) = anchor {
                let k2 = noise.consistency_sigmas.powi(2);
                let off = |c: usize| (obs.color[c] - a.color[c]).powi(2);
                if (0..3).any(|c| off(c) > k2 * (obs.var[c] + a.var[c] + (obs.shared[c] - a.shared[c]).powi(2))) {
                    continue;
                }
            }
        }
        for c in 0..3 {
            sum[c] += obs.color[c] / obs.var[c];
            weight[c] += 1.0 / obs.var[c];
            shared[c] += obs.shared[c] / obs.var[c];
        }
        used += 1;
    }
    // The views' mean: the independent noise falls with their number, the shared error does
    // not (it is the weighted mean of theirs). Then the render joins as one more estimate.
    // The render is gated as the views are: where it disagrees with their mean beyond the
    // gate, it shows something else (a surface the fit got wrong, fog it absorbed) and is
    // left out.
    let views_var = |c: usize| 1.0 / weight[c] + (shared[c] / weight[c]).powi(2);
    let o = [t_view.pose[0][3], t_view.pose[1][3], t_view.pose[2][3]];
    let l = (-medium.path(o, x, t_view, index).tau).exp().max(noise.min_transmission);
    let render_var = (noise.render / l).powi(2);
    let k2 = noise.consistency_sigmas.powi(2);
    let agrees = (0..3)
        .all(|c| weight[c] <= 0.0 || (sum[c] / weight[c] - render[c]).powi(2) <= k2 * (views_var(c) + render_var));
    let render_w = if agrees { 1.0 / render_var } else { 0.0 };
    let (mut color, mut std) = (render, [render_var.sqrt(); 3]);
    for c in 0..3 {
        if weight[c] > 0.0 {
            let (mean, w) = (sum[c] / weight[c], 1.0 / views_var(c));
            color[c] = (mean * w + render[c] * render_w) / (w + render_w);
            std[c] = (w + render_w).recip().sqrt();
        }
        color[c] = color[c].clamp(0.0, 1.0);
    }
    Some(Fused { color, std, views: used })
}

/// The fusion's noise scales measured on the data ([`calibrate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Calibration {
    /// Standard deviation of an observed pixel (compositing space): what two views of one
    /// surface point disagree by where misregistration cannot move them.
    pub observation: f64,
    /// Standard deviation of the fitted clear render's error: what it disagrees with the
    /// frames' own inversions by where the fog hides little.
    pub render: f64,
    /// Scale of the stated misregistration slack ([`NoiseModel::misregistration`]): what the
    /// pairs with the most slack disagree by, beyond the observation noise.
    pub misregistration: f64,
    /// View pairs (per channel) behind `observation`.
    pub pairs: usize,
    /// Pixels (per channel) behind `render`.
    pub pixels: usize,
    /// The fog measured on the same pairs ([`MeasuredFog`]), through which the other scales
    /// were measured: homogeneous for a homogeneous medium; for the `field` medium a height
    /// (or homogeneous) fog, only where it explains the pairs better than the renders'
    /// transmissions ([`super::height_fog::measure`]); None with too few pairs.
    pub fog: Option<MeasuredFog>,
}

/// Median of a chi-square variable with one degree of freedom: a variance from the median of
/// squared Gaussian errors, robust to the outliers (missed occlusions, moving objects) the
/// mean would follow.
const CHI2_1_MEDIAN: f64 = 0.454_936_4;

/// Largest misregistration scale [`calibrate`] returns (four times the stated slack): where the
/// views are all flat, the scale is not seen in the data and this bounds it.
pub const MAX_MISREGISTRATION: f64 = 4.0;

/// Fewest samples a calibrated scale is taken from.
pub const MIN_CALIBRATION_SAMPLES: usize = 200;

/// Measures the noise model's free scales on the data instead of assuming them. At every
/// `stride`-th pixel with a measured surface of each view in `renders` (its index and the
/// fitted clear render, compositing space, RGB), the view's own inversion J is compared with
/// each other view's inversion J_g of the same point (found and gated as [`fuse_pixel`] finds
/// them, before the consistency test), whose error model is
/// (J_g - J)^2 = s_obs^2 (1 / l_g^2 + 1 / l^2) + (k m_g / l_g)^2 (m_g: the stated
/// misregistration slack, k its scale). s_obs comes from the flattest quarter of the pairs
/// (least slack), k from the half with the most, the render's error s_render from
/// (J_fit - J)^2 = (s_render^2 + s_obs^2) / l^2 ([`NoiseModel::render`]). Each scale is
/// the one whose normalised squared errors have the chi-square median (robust to the
/// outliers, missed occlusions and moving objects, the mean would follow). The fog itself is
/// measured on the same pairs ([`Calibration::fog`]) and the scales again through it. None
/// where there are fewer than [`MIN_CALIBRATION_SAMPLES`] samples of either kind.
pub fn calibrate(
    views: &[View<'_>],
    renders: &[(usize, &[f32])],
    medium: &PathMedium,
    noise: &NoiseModel,
    stride: usize,
) -> Option<Calibration> {
    let (first, fog_pairs) = measure_scales(views, renders, medium, noise, stride)?;
    let (observation, misregistration) = (first.observation, first.misregistration);
    let fog = match *medium {
        PathMedium::Homogeneous { sigma_p, airlight } => {
            measure_fog(&fog_pairs, airlight, noise.airlight, sigma_p, observation, misregistration)
        }
        // A medium the fusion cannot integrate is replaced only where a height fog measured on
        // the same pairs explains them better than the render's own paths do.
        PathMedium::Rendered { airlight } => {
            let axis = HeightProfile::of_poses(views.iter().map(|v| v.pose), 1.0)?;
            super::height_fog::measure(&fog_pairs, airlight, noise.airlight, axis, observation, misregistration)
                .filter(|f| f.gain_over_render.is_some_and(|g| g > 0.0))
        }
        PathMedium::Height { .. } => None,
    };
    let Some(fog) = fog else { return Some(first) };
    // The render's error and the pairs' disagreement were measured through the fitted fog,
    // whose error they then include: measured again through the fog the fusion will use.
    let (again, _) = measure_scales(views, renders, &fog.medium(), noise, stride)?;
    Some(Calibration { fog: Some(fog), ..again })
}

impl PathMedium {
    /// Its airlight.
    pub fn airlight(&self) -> [f64; 3] {
        match *self {
            PathMedium::Homogeneous { airlight, .. }
            | PathMedium::Rendered { airlight }
            | PathMedium::Height { airlight, .. } => airlight,
        }
    }
}

/// One surface point seen by an anchor view and another view, for [`measure_fog`].
#[derive(Debug, Clone, Copy)]
pub struct FogPair {
    /// The colour each view observed (compositing space).
    pub observed: [[f64; 3]; 2],
    /// Each camera's distance to the point.
    pub distance: [f64; 2],
    /// Each camera's centre.
    pub cameras: [[f64; 3]; 2],
    /// The point.
    pub point: [f64; 3],
    /// Each path's transmission through the medium the pairs were found with.
    pub transmission: [f64; 2],
    /// The second observation's squared misregistration slack per channel (0 for an exact
    /// pixel of both).
    pub slack2: [f64; 3],
    /// The view the point was taken from (the standard error comes from the anchors' separate
    /// estimates).
    pub anchor: usize,
}

/// The scales of [`calibrate`] measured through `medium`, and the pairs of observations of
/// one point a fog measurement can use.
fn measure_scales(
    views: &[View<'_>],
    renders: &[(usize, &[f32])],
    medium: &PathMedium,
    noise: &NoiseModel,
    stride: usize,
) -> Option<(Calibration, Vec<FogPair>)> {
    let stated = NoiseModel { misregistration: 1.0, ..*noise };
    // (squared difference, noise gain 1 / l_g^2 + 1 / l^2, squared slack / l_g^2)
    let (mut pairs, mut fits, mut fog_pairs) = (Vec::new(), Vec::new(), Vec::new());
    for (anchor, &(t, render)) in renders.iter().enumerate() {
        let view = views.get(t)?;
        let w = view.intrinsics.width as usize;
        for index in (0..view.distance.len()).step_by(stride.max(1)) {
            let d = f64::from(view.distance[index]);
            if !(d > 0.0 && d.is_finite() && view.measured[index]) {
                continue;
            }
            let r = ray(view.intrinsics, view.pose, (index % w) as f64 + 0.5, (index / w) as f64 + 0.5);
            let x = [0, 1, 2].map(|k| r.origin[k] + d * r.dir[k]);
            let Some(own) = observe(view, x, medium, &stated, Finding::Own(index)) else { continue };
            let footprint = d / view.intrinsics.fx;
            let found = Finding::Projected { dir: r.dir, std: f64::from(view.distance_std[index]) };
            for (g, other) in views.iter().enumerate() {
                if g == t || footprint_at(other, x) > stated.max_footprint_ratio * footprint {
                    continue;
                }
                let Some(obs) = observe(other, x, medium, &stated, found) else { continue };
                for c in 0..3 {
                    let gain = obs.l.powi(-2) + own.l.powi(-2);
                    pairs.push(((obs.color[c] - own.color[c]).powi(2), gain, (obs.slack[c] / obs.l).powi(2)));
                }
                // The fog is read from the contrast between the two: resampled without losing it.
                let sharp = match (other.image, project(other.intrinsics, other.pose, x)) {
                    (Some(img), Some((u, v, _))) => {
                        catmull_rom(img, other.intrinsics.width, other.intrinsics.height, u, v)
                    }
                    _ => obs.observed,
                };
                fog_pairs.push(FogPair {
                    observed: [own.observed, sharp],
                    distance: [own.distance, obs.distance],
                    cameras: [own.origin, obs.origin],
                    point: x,
                    transmission: [own.l, obs.l],
                    slack2: obs.slack.map(|s| s * s),
                    anchor,
                });
            }
            for c in 0..3 {
                fits.push((f64::from(render[index * 3 + c]) - own.color[c]).powi(2) * own.l * own.l);
            }
        }
    }
    if pairs.len() < 4 * MIN_CALIBRATION_SAMPLES || fits.len() < MIN_CALIBRATION_SAMPLES {
        return None;
    }
    pairs.sort_by(|a, b| a.2.total_cmp(&b.2));
    let n = pairs.len();
    let (flat, textured) = (&pairs[..n / 4], &pairs[n / 2..]);
    let floor = 0.5 / 255.0;
    // The median of e / v(scale) as the scale grows: it falls, and the scale sought is where
    // it meets the chi-square median.
    let normalised_median = |v: &dyn Fn(&(f64, f64, f64)) -> f64, set: &[(f64, f64, f64)]| {
        let mut r: Vec<f64> = set.iter().map(|p| p.0 / v(p).max(1e-30)).collect();
        crate::stats::median(&mut r).unwrap_or(0.0)
    };
    let solve = |f: &dyn Fn(f64) -> f64, hi: f64| {
        if f(0.0) <= CHI2_1_MEDIAN {
            return 0.0;
        }
        let (mut lo, mut hi) = (0.0, hi);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > CHI2_1_MEDIAN {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    };
    let mut observation = floor;
    let mut misregistration = 1.0;
    for _ in 0..2 {
        let k2 = misregistration * misregistration;
        observation = solve(&|s: f64| normalised_median(&|p| s * s * p.1 + k2 * p.2, flat), 1.0).max(floor);
        let s2 = observation * observation;
        misregistration =
            solve(&|k: f64| normalised_median(&|p| s2 * p.1 + k * k * p.2, textured), MAX_MISREGISTRATION);
    }
    let scaled = crate::stats::median(&mut fits)? / CHI2_1_MEDIAN;
    let render = (scaled - observation * observation).max(0.0).sqrt().max(observation);
    let c = Calibration { observation, render, misregistration, pairs: pairs.len(), pixels: fits.len(), fog: None };
    Some((c, fog_pairs))
}

/// A homogeneous fog measured on the pairs of views the fusion fuses ([`calibrate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeasuredFog {
    /// Extinction (1 / scene unit).
    pub sigma_p: f64,
    /// Its relative standard error: the spread of the estimates made from each anchor view's
    /// pairs alone, over the square root of their number, the change one standard deviation of
    /// the airlight makes, and half the difference between the pairs whose resampled view is
    /// the farther and those where it is the nearer, in quadrature.
    pub rel_std: f64,
    /// Pairs of views of one point (per channel) behind it.
    pub pairs: usize,
    /// Where it is a height fog: its profile (sigma_p is then the extinction at the base);
    /// None: homogeneous.
    pub profile: Option<HeightProfile>,
    /// Where it was measured to replace the render's paths: how much better it explains the
    /// pairs than they do (their truncated chi-square cost minus its own); None otherwise.
    pub gain_over_render: Option<f64>,
    /// The airlight, compositing space: measured on the pairs with the fog ([`measure_fog`],
    /// [`super::height_fog::measure`]) from the one given as a prior (exactly that one where
    /// the prior's standard deviation is 0).
    pub airlight: [f64; 3],
    /// That airlight's standard error (the largest of the channels').
    pub airlight_std: f64,
}

impl MeasuredFog {
    /// The medium the fusion inverts through.
    pub fn medium(&self) -> PathMedium {
        let airlight = self.airlight;
        match self.profile {
            Some(profile) => PathMedium::Height { sigma_p: self.sigma_p, profile, airlight },
            None => PathMedium::Homogeneous { sigma_p: self.sigma_p, airlight },
        }
    }
}

/// Pairs [`measure_fog`] uses at most (each gives three channels).
pub const MAX_FOG_PAIRS: usize = 20_000;

/// `pairs` evenly thinned to at most [`MAX_FOG_PAIRS`]: more moves a fog estimate by less than
/// its error.
pub(super) fn thinned(pairs: &[FogPair]) -> Vec<FogPair> {
    pairs.iter().step_by(pairs.len().div_ceil(MAX_FOG_PAIRS).max(1)).copied().collect()
}

/// `pairs` grouped by anchor view, the groups of at least [`MIN_CALIBRATION_SAMPLES`]
/// residuals: the separate estimates a fog's standard error is read from.
pub(super) fn anchor_groups(pairs: &[FogPair]) -> Vec<Vec<&FogPair>> {
    let anchors = pairs.iter().map(|p| p.anchor + 1).max().unwrap_or(0);
    (0..anchors)
        .map(|a| pairs.iter().filter(|p| p.anchor == a).collect())
        .filter(|g: &Vec<_>| g.len() * 3 >= MIN_CALIBRATION_SAMPLES)
        .collect()
}

/// Normalised squared residual above which a pair counts as an outlier (a missed occlusion, a
/// moving object) and adds only this to [`measure_fog`]'s cost: three standard deviations.
const FOG_OUTLIER_CHI2: f64 = 9.0;

/// The homogeneous extinction that best explains `pairs`, searched within a factor of 4 of
/// `start`, and the airlight with it: per pair and channel, the excesses over the airlight
/// e_k = I_k - A = J l_k + n_k (l_k = exp(-sigma D_k)) share one unknown clear colour J, and
/// minimising over J leaves (e_0 l_1 - e_1 l_0)^2 / (l_1^2 v_0 + l_0^2 v_1) (v_k: the
/// observation's variance, `observation`^2 plus the misregistration slack scaled by
/// `misregistration`), the profile likelihood, truncated at [`FOG_OUTLIER_CHI2`]; the
/// variances are then rescaled to the residuals' own median and the search run again, so a
/// rough `observation` (or 1, unknown) only sets the first pass. At each extinction the
/// airlight is the one the pairs and the prior `airlight` (standard deviation `airlight_std`;
/// 0: that airlight exactly) make most likely ([`fit_airlight`]): a point seen from two
/// distances extrapolates to the airlight at zero transmission, so the pairs measure it too,
/// and an airlight error is read as fog by far, dim pairs (on a noise-free dense street the
/// fitted airlight, 0.0013-0.0023 below the truth, put sigma_p 2.5% off; measured with it, 0.1%).
/// The median of the pairs' log ratios (the start's estimate) divides by a noisy excess and
/// comes out 0.2-5.7% high on the generated streets (sensor noise 0.01, true airlight);
/// this, within 1%. Its standard error: the anchors' separate estimates' spread, the change
/// the measured airlight's standard error makes and what resampling leaves
/// ([`airlight_and_error`]), together; None with fewer than two
/// anchors of [`MIN_CALIBRATION_SAMPLES`] pairs (per channel) each.
pub fn measure_fog(
    pairs: &[FogPair],
    airlight: [f64; 3],
    airlight_std: f64,
    start: f64,
    observation: f64,
    misregistration: f64,
) -> Option<MeasuredFog> {
    if !(start > 0.0 && start.is_finite()) {
        return None;
    }
    let pairs = thinned(pairs);
    if anchor_groups(&pairs).len() < 2 {
        return None;
    }
    let all: Vec<&FogPair> = pairs.iter().collect();
    let prior = AirlightPrior { mean: airlight, std: airlight_std };
    let (first, noise) = FogNoise::rescaled(&all, prior, observation, misregistration, start)?;
    let sigma_p = fit_sigma(&all, prior, noise, first, 1.3, 8);
    let m = airlight_and_error(&pairs, prior, noise, sigma_p);
    Some(MeasuredFog {
        sigma_p,
        rel_std: relative_std(&pairs, m.airlight, m.airlight_std, noise, sigma_p).hypot(m.sigma_std / sigma_p),
        pairs: pairs.len() * 3,
        profile: None,
        gain_over_render: None,
        airlight: m.airlight,
        airlight_std: m.airlight_std,
    })
}

/// What [`airlight_and_error`] measures.
pub(super) struct JointAirlight {
    /// The airlight.
    pub airlight: [f64; 3],
    /// Its standard error (the largest channel's; 0 for an exact prior).
    pub airlight_std: f64,
    /// The error resampling leaves in sigma_p (absolute), which the anchors' spread does not see.
    pub sigma_std: f64,
}

/// The airlight of `pairs` through extinction `sigma_p` ([`fit_airlight`]) and its errors.
/// The airlight and the fog trade against each other along the pairs, so its error is read
/// from the anchors' separate joint estimates, not from the pairs at the one sigma_p. And a
/// view resampled at another's point keeps less of the texture's contrast than the other's own
/// pixel, which reads as more fog where the resampled view is the farther and as less where it
/// is the nearer: half the difference of the two sets' sigma_p (through the one airlight) is an
/// error the anchors' spread does not see (on the textured wall of the unit tests, with the
/// airlight free, 4.1% high and 2.5% low with bilinear samples, which is why the pairs take
/// Catmull-Rom ones).
pub(super) fn airlight_and_error(
    pairs: &[FogPair],
    prior: AirlightPrior,
    noise: FogNoise,
    sigma_p: f64,
) -> JointAirlight {
    let all: Vec<&FogPair> = pairs.iter().collect();
    let (airlight, conditional) = fit_airlight(&all, prior, noise, sigma_p);
    let each: Vec<[f64; 3]> = anchor_groups(pairs)
        .iter()
        .map(|g| fit_airlight(g, prior, noise, fit_sigma(g, prior, noise, sigma_p, 1.3, 8)).0)
        .collect();
    let spread = (0..3)
        .map(|c| crate::stats::standard_error(&each.iter().map(|a| a[c]).collect::<Vec<_>>()))
        .fold(0.0, f64::max);
    let farther: Vec<&FogPair> = all.iter().copied().filter(|p| p.distance[1] > p.distance[0]).collect();
    let nearer: Vec<&FogPair> = all.iter().copied().filter(|p| p.distance[1] < p.distance[0]).collect();
    let mut sigma_std = 0.0;
    if farther.len().min(nearer.len()) * 3 >= MIN_CALIBRATION_SAMPLES {
        // Through the one airlight: each half's own would add its noise along the valley.
        let exact = AirlightPrior::exact(airlight);
        let one = |set: &[&FogPair]| fit_sigma(set, exact, noise, sigma_p, 1.3, 8);
        sigma_std = 0.5 * (one(&farther) - one(&nearer)).abs();
    }
    let airlight_std = if prior.std > 0.0 { spread.max(conditional) } else { 0.0 };
    JointAirlight { airlight, airlight_std, sigma_std }
}

/// An airlight known to within a standard deviation (compositing space; 0: exactly).
#[derive(Debug, Clone, Copy)]
pub(super) struct AirlightPrior {
    /// The airlight.
    pub mean: [f64; 3],
    /// Its standard deviation, every channel.
    pub std: f64,
}

impl AirlightPrior {
    /// `airlight` exactly.
    pub fn exact(airlight: [f64; 3]) -> AirlightPrior {
        AirlightPrior { mean: airlight, std: 0.0 }
    }
}

/// Pairs [`fit_airlight`]'s robust start is the weighted median of at most.
const AIRLIGHT_START_PAIRS: usize = 1024;

/// The airlight `set` and `prior` make most likely through extinction `sigma`, and its
/// standard error (the largest channel's): the residual e_0 l_1 - e_1 l_0 =
/// (I_0 l_1 - I_1 l_0) - A (l_1 - l_0) is linear in A, so per channel A is the
/// inverse-variance mean of the pairs' extrapolations and the prior, over the pairs within
/// [`FOG_OUTLIER_CHI2`] of the current estimate (three rounds from the weighted median of the
/// extrapolations, at most [`AIRLIGHT_START_PAIRS`] of them, and the prior, by the same
/// inverse variances). With an exact
/// prior, the prior and 0.
pub(super) fn fit_airlight(set: &[&FogPair], prior: AirlightPrior, noise: FogNoise, sigma: f64) -> ([f64; 3], f64) {
    if prior.std.is_nan() || prior.std <= 0.0 {
        return (prior.mean, 0.0);
    }
    let p2 = prior.std * prior.std;
    let ls: Vec<[f64; 2]> = set.iter().map(|p| p.distance.map(|x| (-sigma * x).exp())).collect();
    let mut den = [1.0 / p2; 3];
    // The gate is centred on a robust start, not the prior: on precise data every pair that
    // could move the airlight lies beyond the gate of a prior a few thousandths off, and the
    // estimate stayed at the prior (noise-free extreme fog: 0.0035 off, fused 3 dB worse).
    // Evenly thinned: a start only has to fall well inside the gate.
    // Pair p's residual in channel c is x - A b.
    let xb = |p: &FogPair, l: [f64; 2], c: usize| (p.observed[0][c] * l[1] - p.observed[1][c] * l[0], l[1] - l[0]);
    let every = set.len().div_ceil(AIRLIGHT_START_PAIRS).max(1);
    let mut a = [0, 1, 2].map(|c| {
        let mut each: Vec<(f64, f64)> = set
            .iter()
            .zip(&ls)
            .step_by(every)
            .filter(|(_, l)| l[1] != l[0])
            .map(|(p, &l)| {
                let (x, b) = xb(p, l, c);
                (x / b, b * b / noise.variance(p, c, l))
            })
            .chain(std::iter::once((prior.mean[c], 1.0 / p2)))
            .collect();
        crate::stats::weighted_median(&mut each).unwrap_or(prior.mean[c])
    });
    for _ in 0..3 {
        for c in 0..3 {
            let (mut num, mut d) = (prior.mean[c] / p2, 1.0 / p2);
            for (p, &l) in set.iter().zip(&ls) {
                let (x, b) = xb(p, l, c);
                let v = noise.variance(p, c, l);
                if (x - a[c] * b).powi(2) / v > FOG_OUTLIER_CHI2 {
                    continue;
                }
                num += x * b / v;
                d += b * b / v;
            }
            (a[c], den[c]) = (num / d, d);
        }
    }
    (a, den.iter().map(|d| 1.0 / d.sqrt()).fold(0.0, f64::max))
}

/// The relative standard error of extinction `sigma_p` fitted on `pairs`: the spread of the
/// estimates each anchor view's pairs make alone over the square root of their number, and
/// the change one standard deviation of the airlight makes, in quadrature.
pub(super) fn relative_std(
    pairs: &[FogPair],
    airlight: [f64; 3],
    airlight_std: f64,
    noise: FogNoise,
    sigma_p: f64,
) -> f64 {
    let exact = AirlightPrior::exact(airlight);
    let each: Vec<f64> = anchor_groups(pairs).iter().map(|g| fit_sigma(g, exact, noise, sigma_p, 1.3, 8)).collect();
    let spread = crate::stats::standard_error(&each);
    // The airlight it assumes is uncertain too: far, dim pairs read an airlight error as fog
    // (on a noise-free dense street the estimate was 2% off with an airlight 0.0018 off and an
    // anchor spread of 0.3%).
    let all: Vec<&FogPair> = pairs.iter().collect();
    let shifted = |d: f64| fit_sigma(&all, AirlightPrior::exact(airlight.map(|a| a + d)), noise, sigma_p, 1.3, 8);
    let from_airlight =
        if airlight_std > 0.0 { 0.5 * (shifted(airlight_std) - shifted(-airlight_std)).abs() } else { 0.0 };
    spread.hypot(from_airlight) / sigma_p
}

/// The variances of [`measure_fog`]'s residuals: the observation's (squared), the
/// misregistration scale's (squared), and a factor on both.
#[derive(Debug, Clone, Copy)]
pub(super) struct FogNoise {
    s2: f64,
    k2: f64,
    q: f64,
}

impl FogNoise {
    /// A first homogeneous fit of `set` from `start` (within a factor of 4) at the stated
    /// variances, and the variances rescaled to its residuals' median: the sigma and the noise
    /// every later fit of the same pairs uses. None without residuals.
    pub(super) fn rescaled(
        set: &[&FogPair],
        airlight: AirlightPrior,
        observation: f64,
        misregistration: f64,
        start: f64,
    ) -> Option<(f64, FogNoise)> {
        let noise = FogNoise { s2: observation * observation, k2: misregistration * misregistration, q: 1.0 };
        let first = fit_sigma(set, airlight, noise, start, 4.0, 32);
        let a = fit_airlight(set, airlight, noise, first).0;
        let mut r: Vec<f64> = set.iter().flat_map(|p| (0..3).map(move |c| noise.residual(p, c, a, first))).collect();
        let q = crate::stats::median(&mut r)? / CHI2_1_MEDIAN;
        Some((first, FogNoise { q: if q > 0.0 && q.is_finite() { q } else { 1.0 }, ..noise }))
    }

    /// Normalised squared residual of pair `p`, channel `c`, through `airlight` and `sigma`.
    fn residual(&self, p: &FogPair, c: usize, airlight: [f64; 3], sigma: f64) -> f64 {
        let l = p.distance.map(|d| (-sigma * d).exp());
        let e = [p.observed[0][c] - airlight[c], p.observed[1][c] - airlight[c]];
        (e[0] * l[1] - e[1] * l[0]).powi(2) / self.variance(p, c, l)
    }

    /// The variance of pair `p`'s residual e_0 l_1 - e_1 l_0 in channel `c`, at transmissions `l`.
    fn variance(&self, p: &FogPair, c: usize, l: [f64; 2]) -> f64 {
        (self.q * (l[1] * l[1] * self.s2 + l[0] * l[0] * (self.s2 + self.k2 * p.slack2[c]))).max(1e-30)
    }
}

/// The sigma of least truncated cost over `set`: a scan in log sigma over centre / span ..
/// centre * span, then a golden-section search around its best point.
pub(super) fn fit_sigma(
    set: &[&FogPair],
    airlight: AirlightPrior,
    noise: FogNoise,
    centre: f64,
    span: f64,
    steps: usize,
) -> f64 {
    let cost = |sigma: f64| joint_cost(set, airlight, noise, sigma);
    let (lo, hi) = ((centre / span).ln(), (centre * span).ln());
    let at = |k: usize| lo + (hi - lo) * k as f64 / steps as f64;
    let scan: Vec<f64> = (0..=steps).map(|k| cost(at(k).exp())).collect();
    let best = (0..=steps).min_by(|&a, &b| scan[a].total_cmp(&scan[b])).unwrap_or(0);
    let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(steps)));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut c1, mut c2) = (cost(x1.exp()), cost(x2.exp()));
    // 20 rounds shrink the bracket (two scan steps) by 1.5e4.
    for _ in 0..20 {
        if c1 < c2 {
            (b, x2, c2) = (x2, x1, c1);
            x1 = b - g * (b - a);
            c1 = cost(x1.exp());
        } else {
            (a, x1, c1) = (x1, x2, c2);
            x2 = a + g * (b - a);
            c2 = cost(x2.exp());
        }
    }
    (0.5 * (a + b)).exp()
}

/// The cost [`fit_sigma`] minimises: [`truncated_cost`] through `sigma` and the airlight
/// [`fit_airlight`] finds there, with the prior's own term.
pub(super) fn joint_cost(set: &[&FogPair], prior: AirlightPrior, noise: FogNoise, sigma: f64) -> f64 {
    let (a, _) = fit_airlight(set, prior, noise, sigma);
    let off = if prior.std > 0.0 { (0..3).map(|c| ((a[c] - prior.mean[c]) / prior.std).powi(2)).sum() } else { 0.0 };
    truncated_cost(set, a, noise, sigma) + off
}

/// The normalised squared residuals of `set` through `airlight` and `sigma`, each truncated
/// at [`FOG_OUTLIER_CHI2`].
pub(super) fn truncated_cost(set: &[&FogPair], airlight: [f64; 3], noise: FogNoise, sigma: f64) -> f64 {
    set.iter().map(|p| (0..3).map(|c| noise.residual(p, c, airlight, sigma).min(FOG_OUTLIER_CHI2)).sum::<f64>()).sum()
}

/// A fitted surface is taken where the fitted clear opacity is at least this.
pub const MIN_OPACITY: f64 = 0.5;

/// One pixel's surface for the fusion (the spec of `render_surface.comp`): its distance along
/// the ray, the measured one (`measured`: the depth sensor's, as a distance; None for a hole)
/// where there is one, else the fitted one where the fitted clear scene is opaque, else 0
/// (nothing); and that distance's standard deviation: where both exist, their disagreement
/// (at least 1%, the sensor's own floor); where only one does, 5% of it.
pub fn surface(measured: Option<f64>, fitted: f64, opacity: f64) -> (f64, f64) {
    let opaque = opacity >= MIN_OPACITY;
    match measured.filter(|m| *m > 0.0 && m.is_finite()) {
        Some(m) if opaque => (m, m * ((m - fitted) / m).abs().max(0.01)),
        Some(m) => (m, 0.05 * m),
        None if opaque => (fitted, 0.05 * fitted),
        None => (0.0, 0.0),
    }
}

/// Whether pixel `index` of `view`, whose surface is a fitted one (a clip without depth: the
/// depth the fit was given was read from the haze, a prior, not a measurement), is fused as a
/// measured one would be: where its own observation of that surface outweighs the render in
/// the per-pixel blend (transmission at least `noise.blend`). Deeper in the fog the fitted
/// surface is the far field's guess, and fused there the far pixels of the dense no-depth
/// streets came out 4 dB below per pixel (8.4 vs 12.7 dB, `bench dehaze` 60 s, seeds 1-2)
/// while the rest gained 1.2 dB.
pub fn fitted_surface_fused(view: &View<'_>, index: usize, medium: &PathMedium, noise: &NoiseModel) -> bool {
    let d = f64::from(view.distance[index]);
    d > 0.0 && d.is_finite() && surface_transmission(view, index, medium) >= noise.blend
}

/// The transmission through `medium` from `view`'s camera to pixel `index`'s surface (at its
/// distance in `view`).
fn surface_transmission(view: &View<'_>, index: usize, medium: &PathMedium) -> f64 {
    let w = view.intrinsics.width as usize;
    let r = ray(view.intrinsics, view.pose, (index % w) as f64 + 0.5, (index / w) as f64 + 0.5);
    let d = f64::from(view.distance[index]);
    let x = [0, 1, 2].map(|k| r.origin[k] + d * r.dir[k]);
    (-medium.path(r.origin, x, view, index).tau).exp()
}

/// What [`dehaze_pixel`] does with a pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The observation as it is (no fog modelled: nothing to remove).
    AsIs,
    /// Per pixel: the observation inverted through the render's transmission, blended with
    /// the render where the fog hides the surface ([`crate::render::blend_observation`]).
    PerPixel,
    /// Fused from every view where the pixel has a measured surface ([`fuse_pixel`]), per
    /// pixel elsewhere.
    Fused,
}

/// A pixel is taken for the airlight when its squared distance from it, over the variance of
/// an observation and of the airlight, is at most this: the 1% tail of chi-square with 3
/// degrees of freedom (one per channel), so 1 in 100 pixels of pure airlight is still dehazed.
pub const AIRLIGHT_LIKE_CHI2: f64 = 11.34;

/// Whether `obs` cannot be told from `airlight` within the noise model
/// ([`AIRLIGHT_LIKE_CHI2`]).
pub fn airlight_like(obs: [f64; 3], airlight: [f64; 3], noise: &NoiseModel) -> bool {
    let e2: f64 = (0..3).map(|c| (obs[c] - airlight[c]).powi(2)).sum();
    e2 <= AIRLIGHT_LIKE_CHI2 * (noise.observation.powi(2) + noise.airlight.powi(2))
}

/// One dehazed pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dehazed {
    /// The clear colour, compositing space.
    pub color: [f64; 3],
    /// Its standard deviation, mean over the channels (from the noise model).
    pub std: f64,
    /// Observations fused (0 unless fused).
    pub views: u32,
    /// Whether it went through the fusion (a measured surface).
    pub fused: bool,
    /// The weight of the observation as it is in `color` (`color` = observed x obs + (1 -
    /// observed) x an estimate): 1 where the pixel is returned as observed, 1 - k where
    /// [`shrink_to_observation`] moved it, else 0. Whoever holds the observation more exactly
    /// than the kernel's 8-bit copy puts that part back exactly.
    pub observed: f64,
}

/// Dehazes pixel `index` of `views[target]` (the spec of `dehaze_fused.comp`): `render` is
/// the fitted clear render there and `transmission` the render's medium transmission to its
/// surface (compositing space), `airlight` the fitted airlight. A pixel dehazed per pixel has
/// the standard deviation of the blend of its inversion (variance s^2 / l^2) with the render
/// (s_render^2): 1 / sqrt(l^2 / s^2 + 1 / s_render^2).
#[allow(clippy::too_many_arguments)]
pub fn dehaze_pixel(
    views: &[View<'_>],
    target: usize,
    index: usize,
    render: [f64; 3],
    transmission: f64,
    airlight: [f64; 3],
    medium: &PathMedium,
    noise: &NoiseModel,
    mode: Mode,
) -> Dehazed {
    let obs = views[target].image.map(|img| [0, 1, 2].map(|c| f64::from(img[index * 3 + c])));
    if mode == Mode::AsIs {
        return Dehazed {
            color: obs.unwrap_or(render),
            std: 0.0,
            views: 0,
            fused: false,
            observed: f64::from(u8::from(obs.is_some())),
        };
    }
    let homogeneous = mode == Mode::Fused && matches!(medium, PathMedium::Homogeneous { .. });
    // Every medium's fused pixels are shrunk toward the observation (ground fog, 160 steps,
    // seeds 1-2: exact depth +0.84 / +0.75 dB, stereo +0.30 / +0.51; far pixels within 0.01 dB,
    // `docs/bench/dehaze_shrink_2026-12-25.md`), and the unfused ones of a homogeneous fog only.
    if mode == Mode::Fused {
        if let Some(f) = fuse_pixel(views, target, index, render, medium, noise) {
            let var = f.std.iter().map(|s| s * s).sum::<f64>() / 3.0;
            let (color, observed) = match obs {
                Some(obs) => shrink_to_observation(f.color, obs, var),
                _ => (f.color, 0.0),
            };
            return Dehazed { color, std: var.sqrt(), views: f.views, fused: true, observed };
        }
    }
    let Some(obs) = obs else {
        return Dehazed { color: render, std: noise.render, views: 0, fused: false, observed: 0.0 };
    };
    // No surface, measured or fitted (the sky, a far field the fit left empty), or, fused
    // through a homogeneous fog, an observation that cannot be told from the airlight (its sky,
    // whatever lies deep in it): nothing of the scene to see through, and the render there is
    // a guess the fog never constrained. Dehaze less: the observation as it is.
    let like_airlight = homogeneous && airlight_like(obs, airlight, noise);
    if views[target].distance[index] <= 0.0 || like_airlight {
        return Dehazed { color: obs, std: noise.render, views: 0, fused: false, observed: 1.0 };
    }
    let rendered = if transmission.is_finite() { transmission.clamp(0.0, 1.0) } else { 0.0 };
    let l = match (mode, medium) {
        // Fused through a fog the kernel integrates: along the pixel's fitted surface (the
        // airlight-like pixels of a homogeneous fog kept as observed, above). The fitted
        // surface alone painted a dense-fog sky with the render (15.1 vs 20.1 dB,
        // `tests/tests/fused_dehazing.rs`); the render's transmission rescaled to the measured
        // fog, which spared that sky,
        // under-dehazed the far field of light fog (15.59 / 15.21 vs 16.22 / 15.67 dB now, `bench
        // dehaze` light exact seeds 1 and 2; DCP 15.93 / 15.46). A height fog's sky is seen
        // through a finite fog, and the test cost its far pixels 1.4-2.4 dB on the ground-fog
        // streets (what looks like the airlight there is the far road deep in the ground fog,
        // which the measured profile sees through): not applied.
        (Mode::Fused, PathMedium::Homogeneous { .. } | PathMedium::Height { .. }) => {
            surface_transmission(&views[target], index, medium)
        }
        _ => rendered,
    };
    let tau = noise.blend;
    let color = crate::render::blend_observation(obs, render, l, airlight, tau);
    if homogeneous {
        // Not in a height fog or through the render's transmission: there the far road deep in
        // the fog, which the fitted medium sees through, was pulled back toward its observation
        // (ground fog's far pixels 19.50 / 19.03 -> 16.44 / 16.02 dB, exact depth, seeds 1-2).
        // The blend's error: its weights are the blend's, not inverse variances, and the
        // render's error grows as 1 / l here as where it is fused ([`NoiseModel::render`]).
        let lr = l.max(noise.min_transmission);
        let w = if l > 0.0 { l * l / (l * l + tau * tau) } else { 0.0 };
        let var = (w * noise.observation / lr).powi(2) + ((1.0 - w) * noise.render / lr).powi(2);
        let (color, observed) = shrink_to_observation(color, obs, var);
        return Dehazed { color, std: var.sqrt(), views: 0, fused: false, observed };
    }
    let std = ((l / noise.observation).powi(2) + noise.render.powi(-2)).sqrt().recip();
    Dehazed { color, std, views: 0, fused: false, observed: 0.0 }
}

/// Moves a dehazed colour `estimate` (error variance `var` per channel) toward the pixel's
/// observation `obs` by the positive-part James-Stein factor max(0, 1 - var / |estimate - obs|^2)
/// (three channels: p - 2 = 1). Where the estimate's departure from the observation is not
/// larger than its own noise (deep fog, a render the fog never constrained), the evidence for
/// dehazing is weak and the output stays near the input; where the fog measurably changed
/// the pixel, the estimate stands. Shrunk toward a point independent of the estimate, the
/// James-Stein estimate has a lower expected squared error than the estimate itself, whatever
/// the truth; the observation is nearly independent of it exactly where the shrinkage acts
/// (where the estimate rests on the render and other views, not on the observation's inversion).
/// Returns the colour and the observation's weight in it, 1 - k.
pub fn shrink_to_observation(estimate: [f64; 3], obs: [f64; 3], var: f64) -> ([f64; 3], f64) {
    let d2: f64 = (0..3).map(|c| (estimate[c] - obs[c]).powi(2)).sum();
    let k = if d2 > 0.0 && var.is_finite() { (1.0 - var / d2).max(0.0) } else { 0.0 };
    ([0, 1, 2].map(|c| obs[c] + k * (estimate[c] - obs[c])), 1.0 - k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(z: f64) -> (Intrinsics, Pose) {
        let intr = Intrinsics { width: 32, height: 24, fx: 30.0, fy: 30.0, cx: 16.0, cy: 12.0, distortion: None };
        (intr, [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])
    }

    /// Cameras at z = 0, -5, -10 facing a wall at z = -30 of colour J, in fog sigma: every
    /// view's distance map and image exact.
    fn wall(sigma: f64, j: [f64; 3], a: [f64; 3], noise: f64) -> Vec<(Intrinsics, Pose, Vec<f32>, Vec<f32>)> {
        let mut rng = crate::rng::Lcg(7);
        [0.0, -5.0, -10.0]
            .iter()
            .map(|&z| {
                let (intr, pose) = camera(z);
                let n = (intr.width * intr.height) as usize;
                let (mut dist, mut img) = (vec![0.0f32; n], vec![0.0f32; n * 3]);
                for i in 0..n {
                    let r = ray(&intr, &pose, (i % 32) as f64 + 0.5, (i / 32) as f64 + 0.5);
                    let t = (z + 30.0) * r.z_to_distance;
                    dist[i] = t as f32;
                    let l = (-sigma * t).exp();
                    for c in 0..3 {
                        img[i * 3 + c] = (j[c] * l + a[c] * (1.0 - l) + noise * rng.next_signed()) as f32;
                    }
                }
                (intr, pose, dist, img)
            })
            .collect()
    }

    fn views(w: &[(Intrinsics, Pose, Vec<f32>, Vec<f32>)]) -> Vec<View<'_>> {
        w.iter()
            .map(|(intr, pose, d, img)| View {
                intrinsics: intr,
                pose,
                image: Some(img),
                distance: d,
                measured: &[true; 768],
                distance_std: &[0.0; 768],
                transmission: &[1.0; 768],
            })
            .collect()
    }

    fn model() -> NoiseModel {
        NoiseModel {
            observation: 0.01,
            optical_depth_rel: 0.0,
            airlight: 0.0,
            resampling: 0.0,
            render: 1.0,
            occlusion_rel: 0.05,
            max_footprint_ratio: 1.5,
            min_transmission: 1e-3,
            consistency_sigmas: 3.0,
            misregistration: 1.0,
            blend: 0.1,
        }
    }

    #[test]
    fn exact_observations_fuse_to_the_clear_colour_and_closer_views_weigh_more() {
        let (j, a) = ([0.2, 0.5, 0.7], [0.8, 0.8, 0.85]);
        let w = wall(0.05, j, a, 0.0);
        let v = views(&w);
        let medium = PathMedium::Homogeneous { sigma_p: 0.05, airlight: a };
        let f = fuse_pixel(&v, 0, 12 * 32 + 16, [0.0; 3], &medium, &model()).unwrap();
        assert_eq!(f.views, 3);
        for c in 0..3 {
            // The render (variance 1) pulls by about 1e-4 / (1 + 1e-4 ...): negligible.
            assert!((f.color[c] - j[c]).abs() < 1e-3, "{:?}", f.color);
        }
        // The std is that of the three inversions combined: 1 / sqrt(sum l_g^2) x 0.01.
        let expect = 0.01 / [30.0, 25.0, 20.0].iter().map(|d: &f64| (-0.1 * d).exp()).sum::<f64>().sqrt();
        assert!((f.std[0] - expect).abs() < 0.02 * expect, "{} vs {expect}", f.std[0]);
    }

    #[test]
    fn unfused_pixels_go_along_their_fitted_surface_unless_they_look_like_the_airlight() {
        let (j, a) = ([0.2, 0.5, 0.7], [0.8, 0.8, 0.85]);
        let render = [0.5; 3];
        let i = 12 * 32 + 16;
        for (sigma, kept) in [(0.02, false), (0.4, true)] {
            let w = wall(sigma, j, a, 0.0);
            let mut v = views(&w);
            // Nothing measured: the fitted surfaces (here exact) are all there is.
            for view in &mut v {
                view.measured = &[false; 768];
            }
            let medium = PathMedium::Homogeneous { sigma_p: sigma, airlight: a };
            let obs = [0, 1, 2].map(|c| f64::from(w[0].3[i * 3 + c]));
            let d = dehaze_pixel(&v, 0, i, render, 1.0, a, &medium, &model(), Mode::Fused);
            assert!(!d.fused && d.views == 0, "{d:?}");
            assert_eq!(airlight_like(obs, a, &model()), kept, "sigma {sigma}: {obs:?}");
            if kept {
                // l = e^-12: the render would have been returned; the observation is.
                assert_eq!(d.color, obs, "sigma {sigma}");
            } else {
                // l = e^-0.6: the blend leans on the inversion, which is exact here, and its
                // departure from the observation (|d|^2 0.09) is far beyond its noise (variance
                // 0.004, most of it the render's 1 / l): shrunk by 4%.
                let l = (-sigma * f64::from(w[0].2[i])).exp();
                let wb = l * l / (l * l + 0.01);
                let blend = [0, 1, 2].map(|c| wb * j[c] + (1.0 - wb) * render[c]);
                let n = model();
                let var = (wb * n.observation / l).powi(2) + ((1.0 - wb) * n.render / l).powi(2);
                assert!((d.std - var.sqrt()).abs() < 1e-12, "{} vs {}", d.std, var.sqrt());
                let (want, observed) = shrink_to_observation(blend, obs, var);
                assert!((d.observed - observed).abs() < 1e-6 && observed > 0.0, "{d:?} vs {observed}");
                for c in 0..3 {
                    assert!((d.color[c] - want[c]).abs() < 1e-6, "{:?} vs {want:?}", d.color);
                    assert!((want[c] - blend[c]).abs() < 0.05 * (blend[c] - obs[c]).abs(), "{want:?} vs {blend:?}");
                }
            }
        }
    }

    #[test]
    fn shrinking_toward_the_observation_lowers_the_error_and_spares_clear_evidence() {
        // Estimates of random truths with known noise, shrunk toward a point apart from them:
        // lower mean squared error than the estimates, by most where the noise dwarfs the
        // distance to the point, and nothing moved where the departure is far beyond the noise.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for (sd, spread) in [(0.3, 0.1), (0.1, 0.1), (0.02, 0.3)] {
            let (mut raw, mut shrunk) = (0.0, 0.0);
            for _ in 0..20_000 {
                let obs = [0, 1, 2].map(|_| uniform());
                let truth = obs.map(|o| o + spread * (2.0 * uniform() - 1.0));
                // A Gaussian from the sum of four uniforms (variance 4 / 12), scaled to sd.
                let est = truth.map(|t| t + sd * ((0..4).map(|_| uniform()).sum::<f64>() - 2.0) * 3f64.sqrt());
                let out = shrink_to_observation(est, obs, sd * sd).0;
                raw += (0..3).map(|c| (est[c] - truth[c]).powi(2)).sum::<f64>();
                shrunk += (0..3).map(|c| (out[c] - truth[c]).powi(2)).sum::<f64>();
            }
            assert!(shrunk < raw, "sd {sd}, spread {spread}: {shrunk} vs {raw}");
            // With three channels plain James-Stein saves about a third of the error there
            // (1 - sd^2 / (3 (sd^2 + spread^2 / 3))); the positive part saves more.
            if sd > spread {
                assert!(shrunk < 0.66 * raw, "sd {sd}, spread {spread}: {shrunk} vs {raw}");
            }
        }
        let (obs, est) = ([0.5, 0.5, 0.5], [0.1, 0.2, 0.3]);
        assert_eq!(shrink_to_observation(est, obs, 1.0), (obs, 1.0));
        assert_eq!(shrink_to_observation(est, obs, f64::INFINITY), (obs, 1.0));
        assert_eq!(shrink_to_observation(obs, obs, 0.0), (obs, 1.0));
        let (kept, observed) = shrink_to_observation(est, obs, 1e-6);
        assert!(observed < 1e-4, "{observed}");
        assert!((0..3).all(|c| (kept[c] - est[c]).abs() < 1e-5), "{kept:?}");
    }

    #[test]
    fn a_hole_amid_measured_pixels_takes_their_surface_but_not_at_an_edge_or_with_too_few() {
        let w = wall(0.05, [0.2, 0.5, 0.7], [0.8, 0.8, 0.85], 0.0);
        let i = 12 * 32 + 16;
        let mut measured = [true; 768];
        measured[i] = false;
        let mut v = views(&w)[0];
        v.measured = &measured;
        let (m, sd) = hole_surface(&v, i, 0.05).unwrap();
        let truth = f64::from(w[0].2[i]);
        assert!((m - truth).abs() < 1e-3 * truth && sd >= 0.01 * m && sd < 0.011 * m, "{m} {sd} vs {truth}");
        // Three neighbours missing too: 5 of 8 is too few.
        let mut sparse = measured;
        for k in [i - 33, i - 32, i - 31] {
            sparse[k] = false;
        }
        v.measured = &sparse;
        assert_eq!(hole_surface(&v, i, 0.05), None);
        // A pole in front of half the neighbours: an edge, not one surface.
        let mut dist = w[0].2.clone();
        for k in [i - 31, i + 1, i + 33] {
            dist[k] *= 0.5;
        }
        v.measured = &measured;
        v.distance = &dist;
        assert_eq!(hole_surface(&v, i, 0.05), None);
        // The pixel's own fitted surface in front of its neighbours': not theirs.
        let mut front = w[0].2.clone();
        front[i] *= 0.8;
        v.distance = &front;
        assert_eq!(hole_surface(&v, i, 0.05), None);
    }

    #[test]
    fn fusion_beats_the_single_frame_inversion_on_noisy_views() {
        let (j, a) = ([0.2, 0.5, 0.7], [0.8, 0.8, 0.85]);
        let w = wall(0.06, j, a, 0.02);
        let v = views(&w);
        let medium = PathMedium::Homogeneous { sigma_p: 0.06, airlight: a };
        let (mut fused, mut single) = (0.0, 0.0);
        for y in 6..18 {
            for x in 8..24 {
                let i = y * 32 + x;
                let f = fuse_pixel(&v, 0, i, [0.5; 3], &medium, &model()).unwrap();
                let l = (-0.06 * f64::from(w[0].2[i])).exp();
                for c in 0..3 {
                    fused += (f.color[c] - j[c]).powi(2);
                    single += ((f64::from(w[0].3[i * 3 + c]) - a[c] * (1.0 - l)) / l - j[c]).powi(2);
                }
            }
        }
        // Views at 30, 25 and 20 m: the variance falls by sum(l^2) / l_0^2 = 1 + e^0.6 + e^1.2.
        assert!(fused < single / 3.0, "fused {fused} vs single {single}");
    }

    #[test]
    fn occluded_and_unseen_points_are_not_fused() {
        let (j, a) = ([0.2, 0.5, 0.7], [0.8, 0.8, 0.85]);
        let mut w = wall(0.05, j, a, 0.0);
        // View 1 sees something 10 m in front of the wall everywhere: an occluder.
        w[1].2.iter_mut().for_each(|d| *d -= 10.0);
        let medium = PathMedium::Homogeneous { sigma_p: 0.05, airlight: a };
        let f = fuse_pixel(&views(&w), 0, 12 * 32 + 16, [0.0; 3], &medium, &model()).unwrap();
        assert_eq!(f.views, 2);
        // A corner pixel of view 0 lies outside the closer views' images.
        let f = fuse_pixel(&views(&w), 0, 0, [0.0; 3], &medium, &model()).unwrap();
        assert_eq!(f.views, 1);
        // No surface: left to the caller.
        w[0].2[5] = 0.0;
        assert!(fuse_pixel(&views(&w), 0, 5, [0.0; 3], &medium, &model()).is_none());
    }

    #[test]
    fn the_rendered_path_fuses_as_the_homogeneous_medium_it_renders() {
        // Every view's rendered transmission is the homogeneous one to its pixel's surface:
        // the fusion through the renders is the fusion through the medium.
        let (j, a, sigma) = ([0.2, 0.5, 0.7], [0.8, 0.8, 0.85], 0.05);
        let w = wall(sigma, j, a, 0.01);
        let l: Vec<Vec<f32>> =
            w.iter().map(|v| v.2.iter().map(|&t| (-sigma * f64::from(t)).exp() as f32).collect()).collect();
        let mut vs = views(&w);
        for (v, l) in vs.iter_mut().zip(&l) {
            v.transmission = l;
        }
        // The largest change of distance between neighbouring pixels of any view.
        let mut step = 0.0f32;
        for v in &w {
            for (y, x) in (0..23).flat_map(|y| (0..31).map(move |x| (y, x))) {
                let i = y * 32 + x;
                step = step.max((v.2[i + 1] - v.2[i]).abs()).max((v.2[i + 32] - v.2[i]).abs());
            }
        }
        let dtau = sigma * f64::from(step);
        let (mut noise, mut fused) = (model(), 0);
        noise.optical_depth_rel = 0.1;
        for i in [12 * 32 + 16, 5 * 32 + 9, 20 * 32 + 30] {
            let want =
                fuse_pixel(&vs, 0, i, [0.3; 3], &PathMedium::Homogeneous { sigma_p: sigma, airlight: a }, &noise);
            let got = fuse_pixel(&vs, 0, i, [0.3; 3], &PathMedium::Rendered { airlight: a }, &noise);
            let (want, got) = (want.unwrap(), got.unwrap());
            assert_eq!(got.views, want.views, "pixel {i}");
            for c in 0..3 {
                // The rendered path is the one to the centre of the pixel that sees X, not to X:
                // its optical depth is off by at most sigma times one pixel's change of distance,
                // which moves J = A + (I - A) / L by |J - A| dtau and its std by a factor e^dtau.
                let bound = (j[c] - a[c]).abs() * dtau + 1e-9;
                assert!((got.color[c] - want.color[c]).abs() < bound, "pixel {i}: {got:?} vs {want:?}");
                assert!((got.std[c] / want.std[c] - 1.0).abs() < dtau.exp_m1(), "pixel {i}: {got:?} vs {want:?}");
            }
            fused += usize::from(want.views >= 2);
        }
        assert!(fused >= 2, "the pixels must be seen by several views");
        // A view whose render lets nothing through is not used.
        let dark = vec![0.0f32; 768];
        vs[1].transmission = &dark;
        let f = fuse_pixel(&vs, 0, 12 * 32 + 16, [0.3; 3], &PathMedium::Rendered { airlight: a }, &noise).unwrap();
        assert_eq!(f.views, 2);
    }

    /// One camera of [`textured_wall`]: intrinsics, pose, distances, image, clear render.
    type WallView = (Intrinsics, Pose, Vec<f32>, Vec<f32>, Vec<f32>);

    /// A textured wall seen by four cameras through fog sigma, with Gaussian-like pixel noise
    /// `noise` (sum of three uniforms), and each camera's clear render off by `render_err / l`
    /// (l: its path's transmission).
    fn textured_wall(sigma: f64, noise: f64, render_err: f64) -> Vec<WallView> {
        textured_wall_in(sigma, None, noise, render_err)
    }

    /// [`textured_wall`] through a height fog of `profile` (sigma at its base) where given.
    fn textured_wall_in(sigma: f64, profile: Option<HeightProfile>, noise: f64, render_err: f64) -> Vec<WallView> {
        let mut rng = crate::rng::Lcg(11);
        let a = [0.8, 0.8, 0.85];
        let mut gauss = move || rng.next_signed() + rng.next_signed() + rng.next_signed();
        [0.0, -3.0, -6.0, -9.0]
            .iter()
            .map(|&z| {
                let (intr, pose) = camera(z);
                let n = (intr.width * intr.height) as usize;
                let (mut dist, mut img, mut render) = (vec![0.0f32; n], vec![0.0f32; n * 3], vec![0.0f32; n * 3]);
                for i in 0..n {
                    let r = ray(&intr, &pose, (i % 32) as f64 + 0.5, (i / 32) as f64 + 0.5);
                    let t = (z + 30.0) * r.z_to_distance;
                    dist[i] = t as f32;
                    let p = [0, 1, 2].map(|k| r.origin[k] + t * r.dir[k]);
                    let l = (-sigma * profile.map_or(t, |h| h.length(r.origin, p))).exp();
                    for c in 0..3 {
                        let j = 0.45 + 0.3 * (0.7 * p[0] + 0.4 * c as f64).sin() * (0.5 * p[1]).cos();
                        img[i * 3 + c] = (j * l + a[c] * (1.0 - l) + noise * gauss()) as f32;
                        render[i * 3 + c] = (j + render_err / l * gauss()) as f32;
                    }
                }
                (intr, pose, dist, img, render)
            })
            .collect()
    }

    /// The views of [`textured_wall`], its depth measured or not.
    fn wall_views(w: &[WallView], measured: bool) -> Vec<View<'_>> {
        w.iter()
            .map(|(intrinsics, pose, distance, img, _)| View {
                intrinsics,
                pose,
                image: Some(img),
                distance,
                measured: if measured { &[true; 768] } else { &[false; 768] },
                distance_std: &[0.0; 768],
                transmission: &[1.0; 768],
            })
            .collect()
    }

    #[test]
    fn calibration_measures_the_pixel_noise_and_the_render_error() {
        for (noise, render_err) in [(0.01, 0.03), (0.03, 0.1)] {
            let w = textured_wall(0.03, noise, render_err);
            let vs = wall_views(&w, true);
            let medium = PathMedium::Homogeneous { sigma_p: 0.03, airlight: [0.8, 0.8, 0.85] };
            let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
            let c = calibrate(&vs, &renders, &medium, &model(), 1).unwrap();
            // A resampled view averages up to four pixels' noise, so pairs disagree by a little
            // less than two independent pixels would: the scale the model applies to both.
            assert!(c.observation > 0.7 * noise && c.observation < 1.15 * noise, "{c:?} vs {noise}");
            assert!((c.render / render_err - 1.0).abs() < 0.2, "{c:?} vs {render_err}");
            assert!(c.misregistration <= 4.0, "{c:?}");
        }
    }

    #[test]
    fn calibration_measures_the_fog_from_a_wrong_start() {
        for noise in [0.01, 0.003] {
            let w = textured_wall(0.03, noise, 0.03);
            let vs = wall_views(&w, true);
            let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
            for start in [0.015, 0.03, 0.06] {
                let medium = PathMedium::Homogeneous { sigma_p: start, airlight: [0.8, 0.8, 0.85] };
                let c = calibrate(&vs, &renders, &medium, &model(), 1).unwrap();
                let fog = c.fog.expect("four anchors with measured surfaces");
                // Within its stated standard error (three of them), which falls with the noise.
                let err = (fog.sigma_p / 0.03 - 1.0).abs();
                assert!(err < 3.0 * fog.rel_std && fog.rel_std < 8.0 * noise, "noise {noise}, from {start}: {fog:?}");
                // The render's error, measured again through the measured fog, is the one made.
                assert!((c.render / 0.03 - 1.0).abs() < 0.2, "from {start}: {c:?}");
            }
        }
    }

    #[test]
    fn calibration_measures_the_airlight_with_the_fog() {
        let truth = [0.8, 0.8, 0.85];
        for (sigma, noise) in [(0.03, 0.01), (0.06, 0.003)] {
            let w = textured_wall(sigma, noise, 0.03);
            let vs = wall_views(&w, true);
            let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
            for off in [-0.01, 0.01] {
                let given = truth.map(|a| a + off);
                let medium = PathMedium::Homogeneous { sigma_p: sigma, airlight: given };
                // The given airlight exactly: the far, dim pairs read its error as fog (3.4-13%
                // off here, measured with it 1.0-3.1%).
                let exact = calibrate(&vs, &renders, &medium, &model(), 1).unwrap().fog.unwrap();
                assert_eq!(exact.airlight, given);
                // Known to 0.01: both measured, each within three of its standard errors, and
                // nearer than through the given airlight.
                let loose = NoiseModel { airlight: 0.01, ..model() };
                let fog = calibrate(&vs, &renders, &medium, &loose, 1).unwrap().fog.unwrap();
                let err = |f: &MeasuredFog| (f.sigma_p / sigma - 1.0).abs();
                assert!(
                    err(&fog) < 3.0 * fog.rel_std && err(&fog) < err(&exact),
                    "{sigma} {off}: {fog:?} vs {exact:?}"
                );
                for c in 0..3 {
                    let e = (fog.airlight[c] - truth[c]).abs();
                    assert!(e < 3.0 * fog.airlight_std && e < 0.6 * off.abs(), "{sigma} {off}: {fog:?}");
                }
            }
        }
    }

    #[test]
    fn fitted_surfaces_are_fused_where_the_fog_lets_them_through() {
        let a = [0.8, 0.8, 0.85];
        let i = 12 * 32 + 16;
        // The wall 30-40 m from the first camera: transmission e^-1.5 at 0.05/m, e^-3 at 0.1/m.
        for (sigma, fused) in [(0.05, true), (0.1, false)] {
            let w = wall(sigma, [0.2, 0.5, 0.7], a, 0.0);
            let v = views(&w);
            let medium = PathMedium::Homogeneous { sigma_p: sigma, airlight: a };
            assert_eq!(fitted_surface_fused(&v[0], i, &medium, &model()), fused, "sigma {sigma}");
        }
        // No surface, nothing to fuse.
        let w = wall(0.01, [0.2, 0.5, 0.7], a, 0.0);
        let mut v = views(&w);
        let none = [0.0f32; 768];
        v[0].distance = &none;
        let medium = PathMedium::Homogeneous { sigma_p: 0.01, airlight: a };
        assert!(!fitted_surface_fused(&v[0], i, &medium, &model()));
    }

    #[test]
    fn precise_pairs_move_the_airlight_from_a_prior_far_beyond_their_noise() {
        // Noise 1e-4 and a prior 0.004 off (its stated std): every pair that fixes the airlight
        // is beyond the outlier gate of the prior, so the gate must start from the pairs.
        let truth = [0.8, 0.8, 0.85];
        for sigma in [0.06, 0.15] {
            let w = textured_wall(sigma, 1e-4, 0.03);
            let vs = wall_views(&w, true);
            let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
            for off in [-0.004, 0.004] {
                let medium = PathMedium::Homogeneous { sigma_p: sigma, airlight: truth.map(|a| a + off) };
                let loose = NoiseModel { airlight: off.abs(), ..model() };
                let fog = calibrate(&vs, &renders, &medium, &loose, 1).unwrap().fog.unwrap();
                for c in 0..3 {
                    assert!((fog.airlight[c] - truth[c]).abs() < 0.1 * off.abs(), "{sigma} {off}: {fog:?}");
                }
                assert!((fog.sigma_p / sigma - 1.0).abs() < 0.01, "{sigma} {off}: {fog:?}");
            }
        }
    }

    /// Views of `w` whose renders saw transmission exp(-`sigma` t) to their surfaces.
    fn rendered_transmissions(w: &[WallView], sigma: f64) -> Vec<Vec<f32>> {
        w.iter().map(|v| v.2.iter().map(|&t| (-sigma * f64::from(t)).exp() as f32).collect()).collect()
    }

    #[test]
    fn calibration_replaces_wrong_rendered_paths_by_the_fog_the_pairs_measure() {
        let airlight = [0.8, 0.8, 0.85];
        let up = HeightProfile { up: [0.0, 1.0, 0.0], base: 0.0, scale: 8.0 };
        for (profile, rendered_sigma) in [(Some(up), 0.05), (Some(up), 0.02), (None, 0.015), (None, 0.06)] {
            let w = textured_wall_in(0.05, profile, 0.01, 0.03);
            let l = rendered_transmissions(&w, rendered_sigma);
            let vs: Vec<View<'_>> =
                wall_views(&w, true).into_iter().zip(&l).map(|(v, l)| View { transmission: l, ..v }).collect();
            let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
            let c = calibrate(&vs, &renders, &PathMedium::Rendered { airlight }, &model(), 1).unwrap();
            let fog =
                c.fog.unwrap_or_else(|| panic!("{profile:?} rendered at {rendered_sigma}: kept the render's paths"));
            let err = (fog.sigma_p / 0.05 - 1.0).abs();
            assert!(err < 0.05 && err < 3.0 * fog.rel_std.max(0.01), "{profile:?}: {fog:?}");
            assert!(fog.gain_over_render.is_some_and(|g| g > 0.0), "{fog:?}");
            match (profile, fog.profile) {
                (Some(want), Some(got)) => {
                    assert!((got.scale / want.scale - 1.0).abs() < 0.15, "{got:?} vs {want:?}");
                    assert!(got.base.abs() < 1e-9 && (got.up[1] - 1.0).abs() < 1e-12, "{got:?}");
                }
                (None, None) => {}
                (want, got) => panic!("fog with profile {want:?} measured as {got:?}: {fog:?}"),
            }
        }
        // Where the render's paths are the true fog's, nothing measured explains the pairs better.
        let w = textured_wall_in(0.05, Some(up), 0.01, 0.03);
        let l: Vec<Vec<f32>> = w
            .iter()
            .map(|(intr, pose, dist, _, _)| {
                (0..dist.len())
                    .map(|i| {
                        let r = ray(intr, pose, (i % 32) as f64 + 0.5, (i / 32) as f64 + 0.5);
                        let t = f64::from(dist[i]);
                        let p = [0, 1, 2].map(|k| r.origin[k] + t * r.dir[k]);
                        (-0.05 * up.length(r.origin, p)).exp() as f32
                    })
                    .collect()
            })
            .collect();
        let vs: Vec<View<'_>> =
            wall_views(&w, true).into_iter().zip(&l).map(|(v, l)| View { transmission: l, ..v }).collect();
        let renders: Vec<(usize, &[f32])> = w.iter().enumerate().map(|(k, v)| (k, v.4.as_slice())).collect();
        let c = calibrate(&vs, &renders, &PathMedium::Rendered { airlight }, &model(), 1).unwrap();
        assert!(c.fog.is_none_or(|f| f.profile.is_some_and(|p| (p.scale / 8.0 - 1.0).abs() < 0.15)), "{c:?}");
    }

    #[test]
    fn calibration_needs_measured_surfaces() {
        let w = textured_wall(0.03, 0.01, 0.03);
        let vs = wall_views(&w, false);
        let medium = PathMedium::Homogeneous { sigma_p: 0.03, airlight: [0.8; 3] };
        assert!(calibrate(&vs, &[(0, w[0].4.as_slice())], &medium, &model(), 1).is_none());
    }
}
