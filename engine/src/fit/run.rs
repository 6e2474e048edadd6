//! The fitting loop and its initialisation.

use super::config::FitConfig;
use super::gpu_scene::{GpuScene, StepReport};
use crate::data::camera::{project, ray};
use crate::data::color::{linear_to_srgb, ColorSpace};
use crate::data::scene::{Scene, Split};
use crate::dehaze;
use crate::error::Result;
use crate::gpu::Context;
pub use crate::model::medium::{field_initial_grid, readout as fog_estimate, FogEstimate};
use crate::model::{medium, FieldLayout, MediumKind};
use crate::rng::Lcg;
use crate::stats::median;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// A progress event, sent after every submit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Progress {
    /// Steps applied so far (skipped steps not counted).
    pub step: u32,
    /// Steps requested.
    pub steps: u32,
    /// Mean loss of the last batch.
    pub loss: f64,
    /// PSNR (dB) of the last batch's foggy render against its pixels, in compositing space.
    pub psnr: f64,
    /// Seconds since the loop started.
    pub seconds: f64,
    /// Steps skipped for non-finite gradients so far.
    pub skipped: u32,
}

/// What the progress callback wants.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Keep going.
    Continue,
    /// Stop after this submit.
    Cancel,
}

/// How the loop ended.
#[derive(Debug, Clone, Serialize)]
pub struct FitOutcome {
    /// Applied steps.
    pub steps: u32,
    /// Skipped (non-finite) steps.
    pub skipped: u32,
    /// Wall-clock seconds of the loop.
    pub seconds: f64,
    /// Whether the callback cancelled.
    pub cancelled: bool,
    /// Whether the time limit stopped it.
    pub time_limited: bool,
    /// Last reported progress.
    pub last: Progress,
    /// The initial sigma_p from the data (METHOD.md 2b), scene units: the multi-view
    /// estimate where depth and parallax allow, else the dark-channel one.
    pub sigma_init: f64,
    /// The multi-view Koschmieder estimate, if the scene allowed one.
    pub sigma_multiview: Option<f64>,
    /// The dark-channel estimate (median of -ln t / distance).
    pub sigma_dcp: f64,
    /// The dark-channel airlight prior c_p0, input encoding.
    pub airlight_prior: [f64; 3],
    /// sigma_p measured on the fitted geometry after the warm-up, when the fit did not start
    /// from a measurement (a given sigma_p_init, or none from the sensor's depth).
    pub sigma_remeasured: Option<f64>,
}

/// A fitted scene.
pub struct Fitted {
    /// The GPU state (render from it).
    pub gpu: GpuScene,
    /// How the fit went.
    pub outcome: FitOutcome,
}

/// Dark-channel airlight c_p0 (mean over training frames, in the compositing space) and an
/// initial sigma_p: the median over training pixels with depth of -ln(t_dcp) / distance, using
/// pixels whose DCP transmission lies in (0.05, 0.95) and distance above 1% of the scene
/// radius. The prior runs on the values the fit composites (linearised frames by default), so
/// its transmission is the one of the fitted model. When no frame has depth, 1 / radius
/// (visibility of three scene radii).
pub fn fog_prior(scene: &Scene, radius: f64, color_space: ColorSpace) -> ([f64; 3], f64) {
    let mut a = [0.0; 3];
    let mut n = 0.0f64;
    let mut ratios: Vec<f64> = Vec::new();
    for f in scene.split(Split::Train) {
        let d = dehaze::dehaze(&f.image.in_space(color_space));
        for (ac, dc) in a.iter_mut().zip(d.airlight) {
            *ac += dc;
        }
        n += 1.0;
        if let Some(depth) = &f.depth {
            let w = f.image.width;
            for (i, (&t, &z)) in d.transmission.iter().zip(depth).enumerate() {
                if z > 0.0 && t > 0.05 && t < 0.95 {
                    let (x, y) = (i as u32 % w, i as u32 / w);
                    let dist = f64::from(z)
                        * ray(&f.intrinsics, &f.pose, f64::from(x) + 0.5, f64::from(y) + 0.5).z_to_distance;
                    if dist > 0.01 * radius {
                        ratios.push(-t.ln() / dist);
                    }
                }
            }
        }
    }
    let a = a.map(|v| v / n.max(1.0));
    let sigma = median(&mut ratios).unwrap_or(1.0 / radius);
    (a, sigma)
}

/// Multi-view Koschmieder estimate of a homogeneous sigma_p (METHOD.md 2b): the same surface
/// point seen from two distances D_i, D_j obeys (C_i - A) = exp(-sigma (D_i - D_j)) (C_j - A)
/// in the compositing space. Points come from the depth maps of training frames, are
/// projected into the neighbouring frames (up to 4 apart), kept when that frame's depth agrees
/// within 2% (not occluded) and the distances differ by more than 5% of the scene radius; per
/// channel with |C_j - A| > 0.05 the ratio gives one sigma. The median of at least 200 such
/// estimates starts the profile likelihood over the same pairs ([`profile_sigma`]), which
/// returns the estimate (clamped to >= 1e-6); None when the scene lacks depth or parallax.
pub fn multiview_sigma(scene: &Scene, color_space: ColorSpace, airlight: [f64; 3], radius: f64) -> Option<f64> {
    sigma_of_estimates(scene, color_space, airlight, radius, &multiview_estimates(scene, color_space, airlight, radius))
}

/// [`multiview_sigma`] from the estimates already made: their median starts the profile
/// likelihood.
fn sigma_of_estimates(
    scene: &Scene,
    color_space: ColorSpace,
    airlight: [f64; 3],
    radius: f64,
    estimates: &[(f64, [f64; 3])],
) -> Option<f64> {
    median_sigma(estimates).map(|m| profile_sigma(scene, color_space, airlight, radius, m))
}

/// The median of multi-view estimates (clamped to >= 1e-6), or None with fewer than 200.
fn median_sigma(estimates: &[(f64, [f64; 3])]) -> Option<f64> {
    let mut estimates: Vec<f64> = estimates.iter().map(|e| e.0).filter(|s| s.is_finite()).collect();
    if estimates.len() < 200 {
        return None;
    }
    median(&mut estimates).map(|s| s.max(1e-6))
}

/// One surface point seen by two training frames with depth: pixel `i` of `fi` at distance
/// `d_i` along its ray and pixel `j` of `fj` at distance `d_j` (not occluded there, distances
/// apart by more than 5% of the scene radius), with `mid`, the midpoint of the two light paths.
pub struct ViewPair<'a> {
    /// The first frame's index among the training frames with depth.
    pub anchor: usize,
    /// The first frame and its pixel.
    pub fi: &'a crate::data::Frame,
    /// Pixel index in `fi`.
    pub i: usize,
    /// The second frame.
    pub fj: &'a crate::data::Frame,
    /// Pixel index in `fj`.
    pub j: usize,
    /// Distances from each camera to the point.
    pub d_i: f64,
    /// See `d_i`.
    pub d_j: f64,
    /// Midpoint of the two light paths (world coordinates).
    pub mid: [f64; 3],
    /// The point both see, and each camera's centre (world coordinates).
    pub point: [f64; 3],
    /// See `point`.
    pub cameras: [[f64; 3]; 2],
}

/// Every [`ViewPair`] of `scene`: points from the depth maps of training frames (every second
/// pixel), projected into the neighbouring frames (up to 4 apart), kept when that frame's depth
/// agrees within 2% and the distances differ by more than 5% of the scene radius.
pub fn view_pairs(scene: &Scene, radius: f64, visit: &mut dyn FnMut(&ViewPair)) {
    let frames: Vec<_> = scene.split(Split::Train).filter(|f| f.depth.is_some()).collect();
    for (a, fi) in frames.iter().enumerate() {
        let Some(di) = fi.depth.as_ref() else { continue };
        let (w, h) = (fi.image.width, fi.image.height);
        for fj in frames.iter().skip(a + 1).take(4) {
            let Some(dj) = fj.depth.as_ref() else { continue };
            let pj = &fj.pose;
            let oj = [pj[0][3], pj[1][3], pj[2][3]];
            for y in (0..h).step_by(2) {
                for x in (0..w).step_by(2) {
                    let i = (y * w + x) as usize;
                    if di[i] <= 0.0 {
                        continue;
                    }
                    let r = ray(&fi.intrinsics, &fi.pose, f64::from(x) + 0.5, f64::from(y) + 0.5);
                    let d_i = f64::from(di[i]) * r.z_to_distance;
                    let p = [0, 1, 2].map(|k| r.origin[k] + d_i * r.dir[k]);
                    let Some((u, v, z)) = project(&fj.intrinsics, pj, p) else { continue };
                    let j = (v as u32 * fj.image.width + u as u32) as usize;
                    if dj[j] <= 0.0 || (f64::from(dj[j]) - z).abs() > 0.02 * z {
                        continue;
                    }
                    let q = [0, 1, 2].map(|k| p[k] - oj[k]);
                    let d_j = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                    if (d_i - d_j).abs() < 0.05 * radius {
                        continue;
                    }
                    // The light travels from p to each camera: the midpoint of the two paths.
                    let mid = [0, 1, 2].map(|k| 0.5 * p[k] + 0.25 * (r.origin[k] + oj[k]));
                    visit(&ViewPair { anchor: a, fi, i, fj, j, d_i, d_j, mid, point: p, cameras: [r.origin, oj] });
                }
            }
        }
    }
}

/// A frame's value of pixel `i`, channel `c`, in `color_space`.
pub fn composited(f: &crate::data::Frame, i: usize, c: usize, color_space: ColorSpace) -> f64 {
    color_space.decode(f64::from(f.image.data[i * 3 + c]))
}

/// The individual estimates behind [`multiview_sigma`]: (sigma, midpoint of the two viewing
/// positions' surface point and cameras, world coordinates), from every [`view_pairs`] pair
/// and channel with |C_j - A| > 0.05.
pub fn multiview_estimates(
    scene: &Scene,
    color_space: ColorSpace,
    airlight: [f64; 3],
    radius: f64,
) -> Vec<(f64, [f64; 3])> {
    let mut estimates = Vec::new();
    view_pairs(scene, radius, &mut |p| {
        for c in 0..3 {
            let ei = composited(p.fi, p.i, c, color_space) - airlight[c];
            let ej = composited(p.fj, p.j, c, color_space) - airlight[c];
            if ej.abs() > 0.05 && ei * ej > 0.0 {
                estimates.push((-(ei / ej).ln() / (p.d_i - p.d_j), p.mid));
            }
        }
    });
    estimates
}

/// Initial parameters: grid entries uniform in +-1e-4 (instant-ngp), MLP weights He-uniform,
/// biases 0, medium sigma_p and airlight from the data, background = airlight.
pub fn initial_params(layout: &FieldLayout, seed: u64, sigma_p: f64, airlight: [f64; 3]) -> Vec<f32> {
    let mut rng = Lcg(seed ^ 0x5eed);
    let mut p = vec![0.0f32; layout.param_floats as usize];
    for v in &mut p[..layout.density_offset as usize] {
        *v = (1e-4 * rng.next_signed()) as f32;
    }
    for (base, mlp) in [(layout.density_offset, &layout.density), (layout.color_offset, &layout.color)] {
        for l in &mlp.layers {
            let scale = (6.0 / f64::from(l.n_in)).sqrt();
            for k in l.weight_offset..l.bias_offset {
                if !mlp.is_padding(k) {
                    p[(base + k) as usize] = (scale * rng.next_signed()) as f32;
                }
            }
        }
    }
    medium::start(layout, &mut p, sigma_p, airlight);
    p
}

/// Fits `scene` with the configured medium, steps and time limit, through a [`super::Session`]
/// sized for it. `progress` is called after every submit and may cancel.
pub fn fit(
    ctx: &Arc<Context>,
    scene: &Scene,
    config: &FitConfig,
    progress: &mut dyn FnMut(&Progress) -> Control,
) -> Result<Fitted> {
    use super::session::{BudgetPolicy, Medium, Session};
    let medium = Medium::Fixed(config.field.medium);
    let mut session = Session::from_scene(ctx, scene.clone(), config, medium, BudgetPolicy::Exact)?;
    let end = session.fit(Some(config.steps), config.time_limit_s, progress)?;
    let outcome = session.outcome(end)?;
    Ok(Fitted { gpu: session.into_parts().0, outcome })
}

/// What [`initialise`] estimated from the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Initialisation {
    /// Initial sigma_p (scene units).
    pub sigma_init: f64,
    /// The multi-view estimate, if the scene allowed one.
    pub sigma_multiview: Option<f64>,
    /// The dark-channel estimate.
    pub sigma_dcp: f64,
    /// The airlight prior, input encoding.
    pub airlight_prior: [f64; 3],
    /// sigma_p measured on the fitted geometry after the warm-up, when the fit did not start
    /// from a measurement (a given sigma_p_init, or none from the sensor's depth).
    pub sigma_remeasured: Option<f64>,
}

/// How a [`train`] call ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainEnd {
    /// Last progress.
    pub last: Progress,
    /// Seconds of the call.
    pub seconds: f64,
    /// The callback cancelled.
    pub cancelled: bool,
    /// The time limit stopped it.
    pub time_limited: bool,
}

impl FitOutcome {
    /// From a training run and the initialisation it started from.
    pub fn new(end: TrainEnd, init: Initialisation) -> FitOutcome {
        FitOutcome {
            steps: end.last.step,
            skipped: end.last.skipped,
            seconds: end.seconds,
            cancelled: end.cancelled,
            time_limited: end.time_limited,
            last: end.last,
            sigma_init: init.sigma_init,
            sigma_multiview: init.sigma_multiview,
            sigma_dcp: init.sigma_dcp,
            airlight_prior: init.airlight_prior,
            sigma_remeasured: init.sigma_remeasured,
        }
    }
}

/// What the frames say about the fog before any fit (METHOD.md 2b), computed once per change
/// of frames and shared by the medium choice and the initialisation.
#[derive(Debug, Clone)]
pub struct Priors {
    /// Sampler normalisation of the frames.
    pub norm: super::Normalization,
    /// Dark-channel airlight c_p0 in the compositing space.
    pub airlight: [f64; 3],
    /// The dark-channel sigma_p estimate.
    pub sigma_dcp: f64,
    /// The individual multi-view estimates (sigma, path midpoint).
    pub estimates: Vec<(f64, [f64; 3])>,
    /// The multi-view estimate where there are enough ([`multiview_sigma`]).
    pub sigma_multiview: Option<f64>,
}

impl Priors {
    /// The priors of `scene`'s training frames, composited in `color_space`.
    pub fn of(scene: &Scene, color_space: ColorSpace) -> Priors {
        let mut p = Priors::unmeasured(scene, color_space);
        p.sigma_multiview = sigma_of_estimates(scene, color_space, p.airlight, p.norm.radius, &p.estimates);
        p
    }

    /// [`Priors::of`] without the multi-view estimate (`sigma_multiview` None), for a caller
    /// that sets its own.
    fn unmeasured(scene: &Scene, color_space: ColorSpace) -> Priors {
        let norm = super::Normalization::of(scene);
        let (airlight, sigma_dcp) = fog_prior(scene, norm.radius, color_space);
        let estimates = multiview_estimates(scene, color_space, airlight, norm.radius);
        Priors { norm, airlight, sigma_dcp, estimates, sigma_multiview: None }
    }
}

/// The multi-view fog of `scene` by the profile likelihood over its [`view_pairs`]
/// ([`crate::reference::fusion::measure_fog`]: the median of the pairs' log ratios, `median`,
/// came out 0.2-5.7% high on generated streets with 0.01 sensor noise, this within 1.6%
/// through the dark-channel airlight), or `median` where too few frames have pairs.
fn profile_sigma(scene: &Scene, color_space: ColorSpace, airlight: [f64; 3], radius: f64, median: f64) -> f64 {
    use crate::reference::fusion::{measure_fog, FogPair};
    let mut pairs = Vec::new();
    view_pairs(scene, radius, &mut |p| {
        let observed = |f, i| [0, 1, 2].map(|c| composited(f, i, c, color_space));
        pairs.push(FogPair {
            observed: [observed(p.fi, p.i), observed(p.fj, p.j)],
            distance: [p.d_i, p.d_j],
            cameras: p.cameras,
            point: p.point,
            // Not used: the fog is measured here, not compared with a render's.
            transmission: [1.0; 2],
            slack2: [0.0; 3],
            anchor: p.anchor,
        });
    });
    measure_fog(&pairs, airlight, 0.0, median, 1.0, 0.0).map_or(median, |f| f.sigma_p.max(1e-6))
}

/// Refuses a frame with a non-finite colour, naming the frame and the pixel (non-finite depth
/// values are holes, masked on upload).
pub fn check_frame(f: &crate::data::scene::Frame) -> Result<()> {
    if f.image.is_finite() {
        return Ok(());
    }
    let i = f.image.data.iter().position(|v| !v.is_finite()).unwrap_or(0) / 3;
    Err(crate::Error::Data {
        file: f.stem.clone(),
        field: "image".into(),
        msg: format!("pixel ({}, {}) is not finite", i as u32 % f.image.width, i as u32 / f.image.width),
    })
}

/// Uploads `scene`'s frames to `gpu` (each checked by [`check_frame`]) and sets the sampler's
/// normalisation from them.
pub fn upload_frames(gpu: &mut GpuScene, scene: &Scene) -> Result<()> {
    scene.frames.iter().try_for_each(check_frame)?;
    gpu.set_frames(scene)
}

/// Uploads `scene`'s frames to `gpu` and starts its parameters from the data (METHOD.md 2b).
/// Clears the optimiser. Allocates no device memory.
pub fn initialise(gpu: &mut GpuScene, scene: &Scene) -> Result<Initialisation> {
    upload_frames(gpu, scene)?;
    let priors = Priors::of(scene, gpu.config.color_space);
    start_from_priors(gpu, &priors)
}

/// Starts `gpu`'s parameters from the priors of its frames: the dark-channel airlight, the
/// multi-view sigma_p (or the configured `sigma_p_init`, or the dark-channel one) and, for the
/// field medium, its per-vertex estimates. Clears the optimiser.
pub fn start_from_priors(gpu: &mut GpuScene, priors: &Priors) -> Result<Initialisation> {
    let layout = gpu.layout.clone();
    let init = initialisation(gpu, priors);
    let mut params = initial_params(&layout, gpu.config.seed, init.sigma_init, priors.airlight);
    if layout.config.medium == MediumKind::Field {
        let grid =
            medium::field_initial_grid(&priors.estimates, &priors.norm, layout.config.medium_grid, init.sigma_init);
        medium::start_grid(&layout, &mut params, &grid);
    }
    gpu.set_params(&params, priors.airlight)?;
    Ok(init)
}

/// [`start_from_priors`] for the medium alone: the clear scene the parameters hold (a warm-up
/// fit's geometry) is kept, the medium starts from `priors` and the optimiser anew. A clip
/// without depth whose depth was read from its haze continues from its warm-up instead of
/// fitting from scratch: its warm-up is inside the time budget, and a 30 s fit of a
/// moderate-fog street that restarted after it had 10 steps left and came out below its
/// input (11.45 dB vs 14.41; continued, 14.96). At 60 s (seeds 1, 2; `bench dehaze`,
/// docs/bench/dehaze_no_depth_continued_2026-12-22.md) moderate fog went from 17.98 / 17.31
/// to 18.71 / 18.11 dB, its sigma_p error from 9.4 / 6.7% to 0.3 / 0.3%; dense fog from
/// 15.22 / 15.02 to 15.66 / 14.79 dB (SSIM 0.527 / 0.530 to 0.563 / 0.573).
pub fn restart_medium(gpu: &mut GpuScene, priors: &Priors) -> Result<Initialisation> {
    let layout = gpu.layout.clone();
    let init = initialisation(gpu, priors);
    let mut params = gpu.params()?;
    medium::start(&layout, &mut params, init.sigma_init, priors.airlight);
    gpu.set_params(&params, priors.airlight)?;
    Ok(init)
}

/// Where a fit starts its medium from `priors`.
fn initialisation(gpu: &GpuScene, priors: &Priors) -> Initialisation {
    let config = gpu.config;
    let a_space = priors.airlight;
    let sigma_init = config.sigma_p_init.or(priors.sigma_multiview).unwrap_or(priors.sigma_dcp);
    let a_enc = match config.color_space {
        ColorSpace::Linear => a_space.map(linear_to_srgb),
        ColorSpace::Display => a_space,
    };
    Initialisation {
        sigma_init,
        sigma_multiview: priors.sigma_multiview,
        sigma_remeasured: None,
        sigma_dcp: priors.sigma_dcp,
        airlight_prior: a_enc,
    }
}

/// A fit's budget as its learning-rate schedule sees it: a time budget, which may span several
/// calls of [`train`], and the step budget of the same fit where it has one (the schedule
/// ends with whichever ends first).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Horizon {
    /// Seconds of the time budget.
    pub total_s: f64,
    /// Seconds of it spent when the [`train`] call starts.
    pub spent_s: f64,
    /// The fit's first step and the step it ends at, where it has a step budget.
    pub steps: Option<(u32, u32)>,
}

impl Horizon {
    /// The fraction of the budget gone `elapsed_s` into the call at `step`, and per step of
    /// `step_seconds`.
    fn fraction(&self, elapsed_s: f64, step: u32, step_seconds: f64) -> (f64, f64) {
        let by_time = ((self.spent_s + elapsed_s) / self.total_s, step_seconds / self.total_s);
        match self.steps {
            Some((first, end)) if end > first => {
                let n = f64::from(end - first);
                let by_steps = (f64::from(step.saturating_sub(first)) / n, 1.0 / n);
                if by_steps.0 > by_time.0 {
                    by_steps
                } else {
                    by_time
                }
            }
            _ => by_time,
        }
    }
}

/// Trains until the optimiser has applied `until_step` steps in all (or `time_limit_s` seconds
/// pass, 0 = none, or `progress` cancels). With a `horizon`, the learning rate follows the
/// fit's budget ([`crate::fit::gpu_scene::budget_progress`]), its steps planned before every
/// submit from the seconds per step measured so far; else the configured pace
/// (`decay_steps`). Calling it again continues where it stopped. The loop allocates nothing.
pub fn train(
    gpu: &mut GpuScene,
    until_step: u32,
    time_limit_s: f64,
    horizon: Option<Horizon>,
    progress: &mut dyn FnMut(&Progress) -> Control,
) -> Result<TrainEnd> {
    let start = Instant::now();
    let first = gpu.steps_done();
    let (mut previous, mut stalled) = (first, 0);
    let mut last =
        Progress { step: first, steps: until_step, loss: f64::NAN, psnr: f64::NAN, seconds: 0.0, skipped: 0 };
    let (mut cancelled, mut time_limited) = (false, false);
    let mut submitted = 0u64;
    while last.step < until_step {
        // The budget holds exactly: its remainder runs as single steps.
        let single = until_step - last.step < gpu.config.steps_per_submit;
        // Until a submit was timed, its steps take the rate of its start.
        let budget =
            horizon.map(|h| h.fraction(start.elapsed().as_secs_f64(), last.step, gpu.step_seconds.unwrap_or(0.0)));
        let StepReport { loss, rgb_mse, state } = gpu.run_steps(single, budget)?;
        submitted += u64::from(if single { 1 } else { gpu.config.steps_per_submit });
        last = Progress {
            step: state.step,
            steps: until_step,
            loss,
            psnr: -10.0 * rgb_mse.max(1e-12).log10(),
            seconds: start.elapsed().as_secs_f64(),
            skipped: state.skipped,
        };
        let cancel = progress(&last) == Control::Cancel;
        // Everything a submit of this loop costs, the callback's time included.
        gpu.step_seconds = Some(start.elapsed().as_secs_f64() / submitted as f64);
        if cancel {
            cancelled = true;
            break;
        }
        if time_limit_s > 0.0 && last.seconds >= time_limit_s {
            time_limited = true;
            break;
        }
        // Three submits in a row without one finite step: the fit has diverged (the parameters
        // are still the last finite ones, but no step will apply again).
        stalled = if state.step == previous { stalled + 1 } else { 0 };
        previous = state.step;
        if stalled >= 3 {
            let when = if state.step == first {
                "every step so far".to_string()
            } else {
                format!("every step since step {}", state.step)
            };
            return Err(crate::Error::Diverged(format!(
                "{when} had non-finite gradients ({} skipped in all): the fit diverged; lower the learning rate",
                state.skipped
            )));
        }
    }
    Ok(TrainEnd { last, seconds: start.elapsed().as_secs_f64(), cancelled, time_limited })
}

/// Steps of the warm-up that gives a clip without depth its geometry, from which its fog is
/// then measured ([`fog_from_geometry`]).
pub const GEOMETRY_WARMUP_STEPS: u32 = 60;

/// The priors of a clip without depth, from the geometry a short fit found: `gpu` is fitted
/// [`GEOMETRY_WARMUP_STEPS`] with a homogeneous medium at the dark-channel sigma_p; the
/// training frames are rendered and their fitted depth (where the fitted scene is opaque)
/// stands in for a sensor's in the multi-view Koschmieder estimate (METHOD.md 2b), with the
/// fitted airlight. The same surface seen from two distances fixes sigma_p whether its depth
/// was measured or fitted, and the estimate does not depend on the sigma_p the warm-up
/// assumed (on the built-in street, a 1/radius = 0.04 start gave 0.066 for 0.08, 0.036 for
/// 0.04, 0.018 for 0.015). At most [`GEOMETRY_MEASURE_PIXELS`] pixels are rendered for it (and
/// never fewer than [`MEASURED_FOG_FRAMES`](super::session::MEASURED_FOG_FRAMES) frames). `progress` hears the warm-up's submits; a cancel ends the
/// warm-up there.
pub fn fog_from_geometry(
    gpu: &mut GpuScene,
    scene: &Scene,
    priors: Priors,
    progress: &mut dyn FnMut(&Progress) -> Control,
) -> Result<Priors> {
    if gpu.config.field.medium != MediumKind::Homogeneous {
        gpu.set_medium(MediumKind::Homogeneous)?;
    }
    start_from_priors(gpu, &priors)?;
    train(gpu, GEOMETRY_WARMUP_STEPS, 0.0, None, progress)?;
    let frame_pixels =
        scene.frames.first().map_or(1, |f| (u64::from(f.image.width) * u64::from(f.image.height)).max(1));
    let frames = (GEOMETRY_MEASURE_PIXELS / frame_pixels).max(super::session::MEASURED_FOG_FRAMES as u64) as usize;
    measure_on_geometry(gpu, scene, priors, frames)
}

/// Pixels rendered at most to measure the fog on a warm-up's geometry (each costs a render:
/// 2.3 s for a 108x192 frame on lavapipe, and rendering all 43 training frames of instant-ngp's
/// fox at 1/10 took 98 s); the built-in street's 11 training frames of 128x80 are all rendered.
pub const GEOMETRY_MEASURE_PIXELS: u64 = 1 << 17;

/// The priors with the multi-view Koschmieder estimates measured on the fitted geometry of
/// `gpu`: at most `max_frames` training frames, evenly spread over the clip (each is rendered),
/// their depth the sensor's where measured and the fitted one where the fitted scene is
/// opaque, with the fitted airlight.
pub fn measure_on_geometry(gpu: &mut GpuScene, scene: &Scene, mut priors: Priors, max_frames: usize) -> Result<Priors> {
    let fog = gpu.fog()?;
    let mut fitted = Scene {
        root: scene.root.clone(),
        frames: Vec::new(),
        fog_truth: None,
        depth_unit_scale: scene.depth_unit_scale,
        warnings: Vec::new(),
        inputs: Vec::new(),
    };
    let train: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].split == Split::Train).collect();
    let stride = train.len().div_ceil(max_frames.max(1)).max(1);
    for &i in train.iter().step_by(stride) {
        let f = &scene.frames[i];
        let r = crate::render::render_frame(gpu, f, i, 1.0)?;
        let measured = |k: usize| f.depth.as_ref().map_or(0.0, |d| d[k]);
        let depth = (0..r.depth.len())
            .map(|k| match measured(k) {
                z if z > 0.0 => z,
                _ if f64::from(r.opacity[k]) >= crate::reference::fusion::MIN_OPACITY => r.depth[k],
                _ => 0.0,
            })
            .collect();
        fitted.frames.push(crate::data::Frame { depth: Some(depth), ..f.clone() });
    }
    let airlight = match gpu.config.color_space {
        ColorSpace::Linear => fog.airlight.map(crate::data::color::srgb_to_linear),
        ColorSpace::Display => fog.airlight,
    };
    priors.estimates = multiview_estimates(&fitted, gpu.config.color_space, airlight, priors.norm.radius);
    priors.sigma_multiview = median_sigma(&priors.estimates);
    Ok(priors)
}

/// The range within which the fog measured on the depth read from the haze, over the warm-up's
/// it was read at (two measurements of one homogeneous fog through different geometry), must
/// lie for the reading to be kept. In fog the read depth reproduces the darkening with
/// distance and the second measurement comes out near or above the first (the clear scene's own
/// dark channel reads as extra haze): with 0.01 sensor noise 1.4-1.6x for 0.04 and 0.08 /m
/// (0.0382 / 0.0526, 0.0348 / 0.0485, 0.0666 / 0.107; 1.27-1.88x on the bench's cells, display-
/// space fog and ground fog included), 1.09-1.31x for 0.015/m; for 0.007/m 1.10 and 0.90x, and
/// 0.71x on one street, which is then returned as it is
/// (docs/bench/dehaze_thin_fog_no_depth_2026-12-24.md). In clear air the "depth" is the
/// scene's own dark channel, which does not darken with distance, and it falls below: 0 /
/// 0.70 / 0.67x on the generated clear streets (the warm-up's false 0.005-0.007/unit), where
/// frames dehazed through the reading fell from 39.9 dB to 20.7-35.7
/// (docs/bench/clear_air_no_depth_2026-12-24.md). Above: instant-ngp's
/// clear fox room, the warm-up's false 0.071 became 0.33 (4.6x) on the haze's "depth", which
/// the room's colours make.
pub const HAZE_DEPTH_AGREEMENT: (f64, f64) = (0.85, 2.0);

/// Optical depth across the scene radius (the warm-up's fog across the radius of the cameras'
/// normalisation) below which the haze is not read as depth: below it the frames are returned
/// as they are. It was 0.5 until 2026-12-24, when light fog read as depth had dehazed 1.8 dB
/// below the input; with the fusion and the fog measured on the fused pairs since, light fog
/// (0.015/m, the warm-up's 0.43-0.46 across the generated streets) read as depth is fused
/// 1.5-2.5 dB above the input and the guided dark channel prior, SSIM above both, and a
/// thinner one (0.007/m, 0.26-0.28) 1.6-2.3 dB above (`bench dehaze`, 60 s, seeds 1-3,
/// docs/bench/dehaze_thin_fog_no_depth_2026-12-24.md). In clear air the warm-up measures a
/// false fog of 0.12-0.18 across the same streets (0.005-0.007/unit), which this gate keeps
/// out, and of 0.22-0.36 in instant-ngp's clear fox room, which the agreement check
/// ([`HAZE_DEPTH_AGREEMENT`], which also rejects the streets' false fog) sends back: dehazed
/// through such a false fog, clear frames lost 4-19 dB
/// (docs/bench/clear_air_no_depth_2026-12-24.md).
pub const HAZE_DEPTH_MIN_OPTICAL_DEPTH: f64 = 0.2;

/// How a depth is read from the haze of a frame without one: at this sigma_p (the scale),
/// through this airlight (the dark-channel one, in the compositing space).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HazeReading {
    /// The extinction the haze is read at (1 / scene unit).
    pub sigma_p: f64,
    /// The airlight, in the compositing space.
    pub airlight: [f64; 3],
}

impl HazeReading {
    /// `frame`'s z-depth read from its haze ([`dehaze::depth_from_haze`]), its image composited
    /// in `color_space`; 0 where the haze says nothing.
    pub fn read(&self, frame: &crate::data::Frame, color_space: ColorSpace) -> Vec<f32> {
        dehaze::depth_from_haze(
            &frame.image.in_space(color_space),
            self.airlight,
            &frame.intrinsics,
            &frame.pose,
            self.sigma_p,
        )
    }
}

/// Gives every frame of `scene` (none has depth) a depth read from its haze as `reading` says
/// (at the fog measured on a warm-up's fitted geometry, through the priors' airlight) and the
/// priors on that depth, with the multi-view estimate measured on it (for the medium choice and
/// as a check of the reading) but the fit to start at the reading's sigma_p: with 0.01 sensor
/// noise the estimate on the read depth came out 32-33% high (0.0526 for 0.04 from a warm-up's
/// 0.0382, 0.107 for 0.08 from 0.0666), and read again at it, higher still (0.149), while the
/// warm-up's is 5-23% low. Returns the priors and the estimate on the read depth; None, with no
/// depth left, where the estimate found too little.
pub fn depth_from_haze(scene: &mut Scene, color_space: ColorSpace, reading: &HazeReading) -> Option<(Priors, f64)> {
    for f in &mut scene.frames {
        f.depth = Some(reading.read(f, color_space));
    }
    let mut priors = Priors::unmeasured(scene, color_space);
    // The check's agreement factor was measured with the median ([`HAZE_DEPTH_AGREEMENT`]).
    let Some(measured) = median_sigma(&priors.estimates) else {
        scene.frames.iter_mut().for_each(|f| f.depth = None);
        return None;
    };
    priors.sigma_multiview = Some(reading.sigma_p);
    Some((priors, measured))
}

/// Optical depth across the scene radius below which fog is not worth modelling (it changes
/// contrast by less than 2% inside the scene).
pub const AUTO_NONE_OPTICAL_DEPTH: f64 = 0.02;

/// Ratio between the fog estimated over the lower and the upper half of the scene (along the
/// cameras' mean up axis) above which the medium is modelled as spatially varying.
pub const AUTO_FIELD_RATIO: f64 = 1.5;

/// `auto` medium choice, from the data rather than extra fits: the multi-view Koschmieder
/// estimates of sigma_p (need depth and parallax) decide. `none` when the optical depth across
/// the scene radius is below [`AUTO_NONE_OPTICAL_DEPTH`]; `field` when the median estimate over
/// the lower half of the scene (heights along the cameras' mean up axis) and over the upper half
/// differ by more than [`AUTO_FIELD_RATIO`] (ground fog, fog banks); else `homogeneous`. Without
/// depth or parallax there is no measurement of fog, and a fog that is assumed rather than
/// measured makes the "dehazed" output worse than its input (a clear capture came out in false
/// colours): `none`, saying so (a fixed medium can still be asked for). Returns the reason with
/// numbers.
pub fn choose_medium(scene: &Scene, color_space: ColorSpace) -> (MediumKind, String) {
    choose_medium_from(&Priors::of(scene, color_space), scene)
}

/// [`choose_medium`] from priors already computed.
pub fn choose_medium_from(priors: &Priors, scene: &Scene) -> (MediumKind, String) {
    let norm = priors.norm;
    let Some(s) = priors.sigma_multiview else {
        return (
            MediumKind::None,
            "auto: too few multi-view fog estimates (frames without depth, or too little parallax between them), so no evidence of fog: none modelled (--medium homogeneous fits one anyway)".into(),
        );
    };
    if s * norm.radius < AUTO_NONE_OPTICAL_DEPTH {
        return (
            MediumKind::None,
            format!(
                "auto: multi-view sigma_p {s:.2e}/unit gives optical depth {:.4} across the scene radius {:.1} (< {AUTO_NONE_OPTICAL_DEPTH}): no fog to model",
                s * norm.radius,
                norm.radius
            ),
        );
    }
    let mut up = [0.0; 3];
    for f in &scene.frames {
        for k in 0..3 {
            up[k] += f.pose[k][1];
        }
    }
    let l = (up[0] * up[0] + up[1] * up[1] + up[2] * up[2]).sqrt().max(1e-12);
    let height = |p: &[f64; 3]| (p[0] * up[0] + p[1] * up[1] + p[2] * up[2]) / l;
    let est: Vec<&(f64, [f64; 3])> =
        priors.estimates.iter().filter(|e| e.0.is_finite() && e.1.iter().all(|x| x.is_finite())).collect();
    let h_mid = median(&mut est.iter().map(|e| height(&e.1)).collect::<Vec<_>>()).unwrap_or(0.0);
    let mut low: Vec<f64> = est.iter().filter(|e| height(&e.1) <= h_mid).map(|e| e.0).collect();
    let mut high: Vec<f64> = est.iter().filter(|e| height(&e.1) > h_mid).map(|e| e.0).collect();
    // All estimates at one height (or none left) give no vertical contrast: one value for both.
    let (sl, sh) = match (median(&mut low), median(&mut high)) {
        (Some(l), Some(h)) => (l.max(1e-6), h.max(1e-6)),
        _ => (s, s),
    };
    let ratio = sl.max(sh) / sl.min(sh);
    if ratio > AUTO_FIELD_RATIO {
        (
            MediumKind::Field,
            format!(
                "auto: multi-view sigma_p {sl:.4}/unit in the lower half of the scene vs {sh:.4} in the upper half (ratio {ratio:.2} > {AUTO_FIELD_RATIO}): spatially varying fog"
            ),
        )
    } else {
        (
            MediumKind::Homogeneous,
            format!(
                "auto: multi-view sigma_p {s:.4}/unit, optical depth {:.3} across the scene radius {:.1}, lower/upper half ratio {ratio:.2} (<= {AUTO_FIELD_RATIO}): homogeneous fog",
                s * norm.radius,
                norm.radius
            ),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::{generate, FogModel, SyntheticConfig};

    fn scene(fog: FogModel, cs: ColorSpace) -> Scene {
        generate(&SyntheticConfig { width: 64, height: 40, frames: 6, fog, color_space: cs, ..Default::default() })
    }

    #[test]
    fn the_profile_estimate_of_a_noisy_street_is_within_its_tolerance() {
        use crate::data::synthetic::{add_sensor_noise, generate, SyntheticConfig};
        for (seed, sigma) in [(1, 0.04), (2, 0.08), (3, 0.015)] {
            let cfg = SyntheticConfig { fog: FogModel::Homogeneous { sigma_p: sigma }, seed, ..Default::default() };
            let mut s = generate(&cfg);
            add_sensor_noise(&mut s, 0.01, seed);
            let r = super::super::Normalization::of(&s).radius;
            let a = cfg.airlight_srgb.map(crate::data::color::srgb_to_linear);
            let median = median_sigma(&multiview_estimates(&s, ColorSpace::Linear, a, r)).unwrap();
            let est = multiview_sigma(&s, ColorSpace::Linear, a, r).unwrap();
            // The median was 2.1% (0.04), 3.3% (0.08) and 2.7% (0.015) high on these streets.
            assert!((est / sigma - 1.0).abs() < 0.015, "seed {seed}: {est} vs {sigma} (median {median})");
        }
    }

    #[test]
    fn multiview_estimate_recovers_the_generated_fog_in_both_colour_spaces() {
        for cs in [ColorSpace::Linear, ColorSpace::Display] {
            for sigma in [0.02, 0.08] {
                let s = scene(FogModel::Homogeneous { sigma_p: sigma }, cs);
                let r = super::super::Normalization::of(&s).radius;
                let (a, _) = fog_prior(&s, r, cs);
                let est = multiview_sigma(&s, cs, a, r).expect("the synthetic street has depth and parallax");
                assert!((est - sigma).abs() < 0.1 * sigma, "{cs:?}: {est} vs {sigma}");
            }
        }
    }

    #[test]
    fn auto_models_only_what_the_scene_needs() {
        let (m, why) = choose_medium(&scene(FogModel::None, ColorSpace::Linear), ColorSpace::Linear);
        assert_eq!(m, MediumKind::None, "{why}");
        let (m, why) =
            choose_medium(&scene(FogModel::Homogeneous { sigma_p: 0.04 }, ColorSpace::Linear), ColorSpace::Linear);
        assert_eq!(m, MediumKind::Homogeneous, "{why}");
        let mut no_depth = scene(FogModel::Homogeneous { sigma_p: 0.04 }, ColorSpace::Linear);
        no_depth.frames.iter_mut().for_each(|f| f.depth = None);
        let (m, why) = choose_medium(&no_depth, ColorSpace::Linear);
        assert!(m == MediumKind::None && why.contains("no evidence of fog"), "{why}");
    }

    #[test]
    fn auto_survives_absurd_depth_and_empty_estimate_sets() {
        // Depth far beyond any geometry (a depth unit scale of ~5e33 once did this) leaves
        // estimate sets empty or non-finite: a choice with its reason, never a panic.
        for z in [1e30f32, f32::MAX, 1e-30] {
            let mut s = scene(FogModel::Homogeneous { sigma_p: 0.04 }, ColorSpace::Linear);
            s.frames.iter_mut().for_each(|f| f.depth.iter_mut().flatten().for_each(|d| *d *= z));
            let (_, why) = choose_medium(&s, ColorSpace::Linear);
            assert!(why.starts_with("auto:"), "{why}");
        }
    }
}
