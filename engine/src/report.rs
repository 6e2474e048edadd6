//! What a fit writes: every frame's renders in a fixed layout, the contact sheet,
//! `fog_estimate.json` and `report.json` with the fog, the medium model, capacity, memory,
//! time, and (where ground truth exists) the quality of the fit against it, next to the dark
//! channel prior baseline and the unprocessed foggy input.
//!
//! Layout under `<out>/`: `frames/<stem>_foggy.png`, `_dehazed.png` (fused from every frame
//! that sees each pixel's surface), `_dehazed_pixel.png` (the frame through the fitted fog
//! alone, per pixel), `_clear_render.png` (the fitted clear scene alone), `_depth.png` (16-bit,
//! value x depth_unit_scale = z-depth; 0 = nothing; out-of-range saturates), `_depth_color.png`,
//! `_transmission.png`; `contact_sheet.png`; `fog_estimate.json`; `report.json`.
//! Every frame output is at the size of the frame as given: a capture fitted downscaled gets
//! its outputs upsampled ([`crate::render::upsample`]), and is evaluated there.
//! Metrics: PSNR/SSIM on the held-out test frames (all frames when there are none), on the
//! 8-bit encoded images; depth MAE over pixels with ground-truth depth.

use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;
use crate::data::image_io::{save_gray16, save_rgb8};
use crate::data::scene::{Frame, Scene, Split};
use crate::dehaze;
use crate::error::{Error, Result};
use crate::fit::{FitOutcome, FogEstimate, Session};
use crate::metrics::{depth_mae, psnr, ssim};
use crate::render::fused::{dehaze_rendered, FusedFrame};
use crate::render::upsample::{to_input_resolution, Fitted};
use crate::render::{contact_sheet, dehaze_observed, depth_color, gray, render_frame, FrameRender, OBSERVATION_TAU};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// PSNR and SSIM of a set of images, averaged over frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Quality {
    /// Mean PSNR, dB.
    pub psnr: f64,
    /// Mean SSIM.
    pub ssim: f64,
}

/// The evaluation against ground truth.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Evaluation {
    /// Stems of the frames evaluated.
    pub frames: Vec<String>,
    /// Whether these are held-out test frames (false: no test split, all frames).
    pub held_out: bool,
    /// Foggy render vs the input frame.
    pub foggy: Option<Quality>,
    /// The same at the resolution fitted, when the frames were fitted downscaled (the model's
    /// own error, without the detail above that resolution that no render has).
    pub foggy_fitted: Option<Quality>,
    /// Dehazed frame, fused from every frame that sees each pixel's surface
    /// ([`crate::render::fused`]), vs the clear ground truth.
    pub dehazed: Option<Quality>,
    /// The frame dehazed through its own observation alone, per pixel
    /// ([`crate::render::dehaze_observed`]), vs the clear ground truth.
    pub dehazed_per_pixel: Option<Quality>,
    /// PSNR (dB) of each output on the pixels with input depth (near) and without (far: the
    /// sky, the field beyond the sensor, all of a clip without depth).
    pub near_far: Vec<NearFar>,
    /// Per evaluated frame: the fused output's mean per-pixel standard deviation (compositing
    /// space, from the stated noise model; lower is surer) and the mean number of views fused.
    pub fused_confidence: Vec<(String, f64, f64)>,
    /// How `dehazed` was made (fused, or per pixel and why).
    pub dehazed_method: String,
    /// The fitted clear scene rendered alone (no observation; what a new pose gets) vs the clear
    /// ground truth.
    pub clear_render: Option<Quality>,
    /// Dark-channel-prior dehaze of the input vs the clear ground truth (the plain method on
    /// the input encoding, [`crate::dehaze::dehaze`]).
    pub dcp_baseline: Option<Quality>,
    /// The stronger baseline: the dark channel prior with the guided filter's refinement, in
    /// the fit's compositing space ([`crate::dehaze::dehaze_guided`]).
    pub dcp_guided: Option<Quality>,
    /// The unprocessed foggy input vs the clear ground truth.
    pub foggy_input: Option<Quality>,
    /// Mean absolute z-depth error (scene units) over pixels with ground-truth depth.
    pub depth_mae: Option<f64>,
    /// |sigma_p - truth| / truth (absolute when the truth is 0); for height fog the truth is
    /// taken at the height of the scene centre, where the estimate is reported.
    pub sigma_p_error: Option<f64>,
    /// Largest per-channel |airlight - truth|, input encoding.
    pub airlight_error: Option<f64>,
    /// The same as `sigma_p_error` for the fog measured on the fused view pairs
    /// ([`FogMeasured`]); None where none was measured.
    pub sigma_p_error_measured: Option<f64>,
    /// The same as `airlight_error` for the airlight measured with it.
    pub airlight_error_measured: Option<f64>,
}

/// The fog measured on the view pairs the fusion fuses
/// ([`crate::reference::fusion::MeasuredFog`]): the same point seen from several distances
/// gives the extinction directly. On generated streets it is several times nearer the truth
/// than the fitted medium's sigma_p (README, "Fog measured on the views").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FogMeasured {
    /// Extinction at the scene centre, 1 / scene unit (a height fog's value there).
    pub sigma_p: f64,
    /// Its relative standard error.
    pub rel_std: f64,
    /// Meteorological visibility 3 / sigma_p (scene units).
    pub visibility: f64,
    /// A height fog (false: homogeneous).
    pub height_fog: bool,
    /// The airlight the fusion inverts through, input encoding, measured with the fog on the
    /// same pairs.
    pub airlight: [f64; 3],
    /// Its standard error in the compositing space (0: not measured).
    pub airlight_std: f64,
}

impl FogMeasured {
    /// From the fusion's measurement, at `centre`, its airlight put back into the input's
    /// encoding by `encode`.
    pub fn at(fog: &crate::reference::fusion::MeasuredFog, centre: [f64; 3], encode: fn(f64) -> f64) -> FogMeasured {
        let sigma_p = match fog.profile {
            Some(p) => fog.sigma_p * (-p.height(centre) / p.scale).exp(),
            None => fog.sigma_p,
        };
        let visibility = crate::model::medium::visibility(sigma_p);
        FogMeasured {
            sigma_p,
            rel_std: fog.rel_std,
            visibility,
            height_fog: fog.profile.is_some(),
            airlight: fog.airlight.map(encode),
            airlight_std: fog.airlight_std,
        }
    }
}

/// The fog the fusion measured on `gpu`'s frames, at the scene centre (None before a dehaze,
/// or with too few view pairs).
pub fn fog_measured(gpu: &crate::fit::GpuScene) -> Option<FogMeasured> {
    let fog = gpu.calibration()?.fog?;
    Some(FogMeasured::at(&fog, gpu.normalization().centre, crate::render::codec(gpu.config.color_space).1))
}

/// One output's PSNR on the near and the far pixels.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct NearFar {
    /// Which output: input, dcp, dcp_guided, per_pixel, fused, clear_render.
    pub output: &'static str,
    /// dB over pixels with input depth (None: there are none).
    pub near: Option<f64>,
    /// dB over pixels without.
    pub far: Option<f64>,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Engine version.
    pub version: &'static str,
    /// The device that ran the fit.
    pub device: String,
    /// Scene folder.
    pub scene: String,
    /// Training and test frame counts.
    pub frames_train: usize,
    /// Test frames.
    pub frames_test: usize,
    /// What the loader skipped or ignored, each with its count and names (frames whose image
    /// is missing, ground truth it cannot use).
    pub warnings: Vec<String>,
    /// Which values were composited.
    pub color_space: crate::data::color::ColorSpace,
    /// Why (requested, or decided from the data: [`crate::fit::composite`]).
    pub color_space_reason: String,
    /// The fitted fog.
    pub fog: FogEstimate,
    /// The fog measured on the fused view pairs, where one was.
    pub fog_measured: Option<FogMeasured>,
    /// Why this medium model.
    pub medium_reason: String,
    /// Why the fit has its capacity (hash grid, networks, batch): the default and why, or
    /// the caller's choice, and what the memory budget took away.
    pub capacity_reason: String,
    /// The fit configuration (capacity, steps, losses, optimiser).
    pub config: crate::fit::FitConfig,
    /// Device memory planned, bytes.
    pub memory_bytes: u64,
    /// Itemised device memory.
    pub memory: Vec<(String, u64)>,
    /// How the fit went (steps, seconds, skipped steps, initial fog).
    pub fit: FitOutcome,
    /// The integer factor the frames were shrunk by for the fit (1: fitted at the input
    /// resolution); the outputs and the evaluation are at the input resolution either way.
    pub fitted_downscale: u32,
    /// Seconds to bring one frame's outputs to the input resolution (median; None when fitted
    /// at it).
    pub upsampling_s_per_frame: Option<f64>,
    /// Of the samples the output renders composited, the fraction at which the networks were
    /// evaluated (empty-space skipping and early ray termination skip the rest).
    pub render_samples_evaluated: f64,
    /// Wall seconds of the output phase, by part.
    pub output_seconds: OutputSeconds,
    /// The fusion's observation noise and render error as measured on the data (None: too
    /// few pixels with a measured surface, and the fit's residual stood in).
    pub fusion_noise: Option<crate::reference::fusion::Calibration>,
    /// GPU milliseconds per kernel over the last training submit (steps_per_submit steps).
    pub kernel_ms: Vec<(String, f64)>,
    /// GPU milliseconds per kernel over every render of the scene (the outputs' renders, and
    /// any before them): where a rendered frame's time goes.
    pub render_kernel_ms: Vec<(String, f64)>,
    /// Quality against ground truth, where there is any.
    pub evaluation: Evaluation,
}

/// Where the output phase's wall time went (seconds; per frame where named so).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct OutputSeconds {
    /// Rendering one frame's foggy and clear colour, depth and transmission (mean).
    pub render_per_frame: f64,
    /// Dehazing every frame: the fusion over all views and the per-pixel inversion.
    pub dehaze: f64,
    /// Bringing the outputs to the input resolution (all frames; 0 when fitted at it).
    pub upsample: f64,
    /// Encoding and writing the PNGs.
    pub write: f64,
    /// Comparing with the ground truth (SSIM, the dark channel prior baseline, the contact sheet).
    pub evaluate: f64,
}

/// The outputs compared on near and far pixels, in [`Evaluation::near_far`]'s order.
pub const NEAR_FAR_OUTPUTS: [&str; 6] = ["input", "dcp", "dcp_guided", "per_pixel", "fused", "clear_render"];

/// An image on 8-bit quantised values, as it is written.
fn quantised(i: &RgbImage) -> RgbImage {
    RgbImage { data: i.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() / 255.0).collect(), ..*i }
}

/// Squared error pooled over frames, separately on the near pixels (the frame has input depth
/// there) and the far ones, on 8-bit quantised values: the near/far PSNR of every output.
#[derive(Debug, Clone, Copy, Default)]
pub struct NearFarError {
    /// (sum of squared error, values) near, then far.
    sums: [(f64, usize); 2],
}

impl NearFarError {
    /// Adds `img` against `clear`, split by `frame`'s input depth.
    pub fn add(&mut self, frame: &Frame, img: &RgbImage, clear: &RgbImage) {
        let (a, b) = (quantised(img), quantised(clear));
        for i in 0..frame.image.pixels() {
            let near = frame.depth.as_ref().is_some_and(|d| d[i] > 0.0);
            let e: f64 = (0..3).map(|c| (f64::from(a.data[i * 3 + c]) - f64::from(b.data[i * 3 + c])).powi(2)).sum();
            let s = &mut self.sums[usize::from(!near)];
            s.0 += e;
            s.1 += 3;
        }
    }

    /// PSNR (dB) near and far; None where there were no such pixels.
    pub fn db(&self) -> (Option<f64>, Option<f64>) {
        let db = |(sum, n): (f64, usize)| (n > 0).then(|| -10.0 * (sum / n as f64).max(1e-10).log10());
        (db(self.sums[0]), db(self.sums[1]))
    }
}

/// PSNR and SSIM summed frame by frame (no image kept), on 8-bit quantised values.
#[derive(Debug, Clone, Copy, Default)]
pub struct QualitySum {
    psnr: f64,
    ssim: f64,
    n: usize,
}

impl QualitySum {
    /// Adds `image` against `reference`.
    pub fn add(&mut self, image: &RgbImage, reference: &RgbImage) {
        let (a, b) = (quantised(image), quantised(reference));
        self.psnr += psnr(&a, &b).min(100.0);
        self.ssim += ssim(&a, &b);
        self.n += 1;
    }

    /// The mean over what was added; None when nothing was.
    pub fn mean(&self) -> Option<Quality> {
        let n = self.n as f64;
        (self.n > 0).then(|| Quality { psnr: self.psnr / n, ssim: self.ssim / n })
    }
}

/// Mean PSNR and SSIM of (image, reference) pairs, on 8-bit quantised values; None when empty.
pub fn quality(pairs: &[(RgbImage, RgbImage)]) -> Option<Quality> {
    let mut sum = QualitySum::default();
    for (a, b) in pairs {
        sum.add(a, b);
    }
    sum.mean()
}

fn io_error(path: &Path, e: std::io::Error) -> Error {
    Error::Data { file: path.display().to_string(), field: "(output)".into(), msg: e.to_string() }
}

/// Accumulates the evaluation frame by frame: the renders of the evaluated frames against their
/// input and clear ground truth, next to the DCP baseline and the unprocessed input.
#[derive(Default)]
pub struct Evaluator {
    eval: Evaluation,
    foggy: QualitySum,
    foggy_fitted: QualitySum,
    dehazed: QualitySum,
    per_pixel: QualitySum,
    /// Per output of [`NEAR_FAR_OUTPUTS`].
    near_far: [NearFarError; NEAR_FAR_OUTPUTS.len()],
    render: QualitySum,
    dcp: QualitySum,
    dcp_guided: QualitySum,
    /// The fit's compositing space, which the guided baseline dehazes in.
    space: ColorSpace,
    input: QualitySum,
    depth_err_sum: f64,
    depth_n: usize,
}

impl Evaluator {
    /// Evaluates held-out test frames, or all frames when `scene` has none, fitted in `space`.
    pub fn new(scene: &Scene, space: ColorSpace) -> Self {
        let held_out = scene.split(Split::Test).next().is_some();
        Evaluator { eval: Evaluation { held_out, ..Default::default() }, space, ..Default::default() }
    }

    /// Whether `f` is one of the evaluated frames.
    pub fn evaluates(&self, f: &Frame) -> bool {
        f.split == Split::Test || !self.eval.held_out
    }

    /// Adds an evaluated frame: its renders, fused and per-pixel dehazed frames (against the
    /// clear ground truth, with the DCP baseline, where the frame has one).
    pub fn add(&mut self, f: &Frame, r: &FrameRender, dehazed: &FusedFrame, per_pixel: &RgbImage) {
        self.eval.frames.push(f.stem.clone());
        self.eval.fused_confidence.push((f.stem.clone(), dehazed.mean_std, dehazed.mean_views));
        self.eval.dehazed_method = dehazed.method.to_string();
        let dehazed = &dehazed.image;
        self.foggy.add(&r.foggy, &f.image);
        if let Some(gt) = &f.depth {
            let (mae, n) = depth_mae(&r.depth, gt);
            if n > 0 {
                self.depth_err_sum += mae * n as f64;
                self.depth_n += n;
            }
        }
        let Some(clear) = f.clear.as_ref() else { return };
        self.dehazed.add(dehazed, clear);
        self.per_pixel.add(per_pixel, clear);
        self.render.add(&r.clear, clear);
        let baseline = dehaze::dehaze(&f.image).image;
        let guided = dehaze::dehaze_guided(&f.image, self.space).image;
        let outputs = [&f.image, &baseline, &guided, per_pixel, dehazed, &r.clear];
        for (errors, img) in self.near_far.iter_mut().zip(outputs) {
            errors.add(f, img, clear);
        }
        self.dcp.add(&baseline, clear);
        self.dcp_guided.add(&guided, clear);
        self.input.add(&f.image, clear);
    }

    /// The evaluation, with the fog error when the scene has a fog ground truth (`centre_height`:
    /// height of the scene centre, where a height fog's estimate is reported).
    pub fn finish(
        self,
        scene: &Scene,
        fog: &FogEstimate,
        measured: Option<&FogMeasured>,
        centre_height: f64,
    ) -> Evaluation {
        let mut eval = self.eval;
        eval.foggy = self.foggy.mean();
        eval.foggy_fitted = self.foggy_fitted.mean();
        eval.dehazed = self.dehazed.mean();
        eval.dehazed_per_pixel = self.per_pixel.mean();
        if self.dehazed.n > 0 {
            eval.near_far = NEAR_FAR_OUTPUTS
                .iter()
                .zip(self.near_far)
                .map(|(&output, e)| {
                    let (near, far) = e.db();
                    NearFar { output, near, far }
                })
                .collect();
        }
        eval.clear_render = self.render.mean();
        eval.dcp_baseline = self.dcp.mean();
        eval.dcp_guided = self.dcp_guided.mean();
        eval.foggy_input = self.input.mean();
        eval.depth_mae = (self.depth_n > 0).then(|| self.depth_err_sum / self.depth_n as f64);
        if let Some(t) = &scene.fog_truth {
            // Height fog's truth is given at height 0; the estimate is reported at the scene centre.
            let truth = match (t.kind.as_deref(), t.height_scale) {
                (Some("height"), Some(h)) if h > 0.0 => t.sigma_p * (-centre_height / h).exp(),
                _ => t.sigma_p,
            };
            let error = |sigma: f64| if truth > 0.0 { (sigma - truth).abs() / truth } else { sigma };
            eval.sigma_p_error = Some(error(fog.sigma_p));
            eval.sigma_p_error_measured = measured.map(|m| error(m.sigma_p));
            let off = |a: [f64; 3]| (0..3).map(|c| (a[c] - t.airlight[c]).abs()).fold(0.0, f64::max);
            eval.airlight_error = Some(off(fog.airlight));
            eval.airlight_error_measured = measured.map(|m| off(m.airlight));
        }
        eval
    }
}

/// Renders the evaluated frames of the session and evaluates them (no files written).
pub fn evaluate(session: &mut Session) -> Result<(Evaluation, FogEstimate)> {
    let (gpu, scene) = session.parts_mut();
    let fog = gpu.fog()?;
    let mut ev = Evaluator::new(scene, gpu.config.color_space);
    let targets: Vec<usize> = (0..scene.frames.len()).filter(|&i| ev.evaluates(&scene.frames[i])).collect();
    let (renders, dehazed) = dehazed_frames(gpu, scene, &fog, &targets, &mut OutputSeconds::default())?;
    for (&i, (fused, per_pixel)) in targets.iter().zip(&dehazed) {
        ev.add(&scene.frames[i], &renders[i], fused, per_pixel);
    }
    let measured = fog_measured(gpu);
    Ok((ev.finish(scene, &fog, measured.as_ref(), gpu.normalization().centre[1]), fog))
}

/// A frame dehazed both ways: fused, and per pixel.
type Dehazed = (FusedFrame, RgbImage);

/// Every frame rendered (each one's geometry takes part in the fusion), and the frames
/// `targets` dehazed: fused, and per pixel.
fn dehazed_frames(
    gpu: &mut crate::fit::GpuScene,
    scene: &Scene,
    fog: &FogEstimate,
    targets: &[usize],
    seconds: &mut OutputSeconds,
) -> Result<(Vec<FrameRender>, Vec<Dehazed>)> {
    let t0 = Instant::now();
    let renders =
        scene.frames.iter().enumerate().map(|(i, f)| render_frame(gpu, f, i, 1.0)).collect::<Result<Vec<_>>>()?;
    seconds.render_per_frame = t0.elapsed().as_secs_f64() / renders.len().max(1) as f64;
    let t0 = Instant::now();
    let fused = dehaze_rendered(gpu, &scene.frames, &renders, targets)?;
    let per_pixel = |&i: &usize| {
        dehaze_observed(&scene.frames[i].image, &renders[i], fog.airlight, gpu.config.color_space, OBSERVATION_TAU)
    };
    let dehazed = fused.into_iter().zip(targets.iter().map(per_pixel)).collect();
    seconds.dehaze = t0.elapsed().as_secs_f64();
    Ok((renders, dehazed))
}

/// z-depth in the 16-bit PNG encoding: value x `unit_scale` = scene units, 0 = nothing,
/// saturating at 65535.
pub fn depth_u16(depth: &[f32], unit_scale: f64) -> Vec<u16> {
    depth.iter().map(|&z| if z > 0.0 { (f64::from(z) / unit_scale).round().min(65535.0) as u16 } else { 0 }).collect()
}

/// The frames as the caller gave them, when the fit saw them shrunk by `factor`
/// ([`Scene::downscaled`]): the outputs are written at this resolution
/// ([`crate::render::upsample`]) and evaluated there.
#[derive(Clone, Copy)]
pub struct InputResolution<'a> {
    /// The scene as loaded.
    pub scene: &'a Scene,
    /// The integer downscale the fit saw.
    pub factor: u32,
}

/// Renders every frame, writes the outputs (at the input resolution when `input` is given)
/// and the report (with why the compositing space), and returns the report.
pub fn write_outputs(
    session: &mut Session,
    outcome: &FitOutcome,
    out: &Path,
    input: Option<InputResolution>,
    color_space_reason: &str,
) -> Result<Report> {
    let medium_reason = session.medium_reason().to_string();
    let capacity_reason = session.capacity_reason().to_string();
    let (gpu, scene) = session.parts_mut();
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| io_error(&frames_dir, e))?;
    let fog = gpu.fog()?;
    let mut ev = Evaluator::new(scene, gpu.config.color_space);
    let mut sheet_rows = Vec::new();
    let all: Vec<usize> = (0..scene.frames.len()).collect();
    let mut seconds = OutputSeconds::default();
    let (renders, outputs) = dehazed_frames(gpu, scene, &fog, &all, &mut seconds)?;
    let mut upsampling_s = Vec::new();
    for (i, ((fitted, r), (fused, per_pixel))) in scene.frames.iter().zip(&renders).zip(&outputs).enumerate() {
        // The frame as given and its outputs at its size.
        let up = input.map(|inp| {
            let t0 = std::time::Instant::now();
            let f = &inp.scene.frames[i];
            let as_is = fused.method.returns_frames_as_is();
            let low =
                Fitted { input: &fitted.image, render: r, dehazed: &fused.image, per_pixel, observed: &fused.observed };
            let u = to_input_resolution(&f.image, inp.factor, &low, gpu.config.color_space, OBSERVATION_TAU, as_is);
            upsampling_s.push(t0.elapsed().as_secs_f64());
            seconds.upsample += t0.elapsed().as_secs_f64();
            (f, u)
        });
        let (f, r, fused, per_pixel) = match &up {
            Some((f, u)) => (*f, &u.render, &FusedFrame { image: u.dehazed.clone(), ..fused.clone() }, &u.per_pixel),
            None => (fitted, r, fused, per_pixel),
        };
        let dehazed = &fused.image;
        let (w, h) = (f.image.width, f.image.height);
        let stem = &f.stem;
        let t0 = Instant::now();
        save_rgb8(&frames_dir.join(format!("{stem}_foggy.png")), &r.foggy)?;
        save_rgb8(&frames_dir.join(format!("{stem}_dehazed.png")), dehazed)?;
        save_rgb8(&frames_dir.join(format!("{stem}_dehazed_pixel.png")), per_pixel)?;
        save_rgb8(&frames_dir.join(format!("{stem}_clear_render.png")), &r.clear)?;
        let raw = depth_u16(&r.depth, scene.depth_unit_scale);
        save_gray16(&frames_dir.join(format!("{stem}_depth.png")), w, h, &raw)?;
        save_rgb8(&frames_dir.join(format!("{stem}_depth_color.png")), &depth_color(&r.depth, w, h))?;
        save_rgb8(&frames_dir.join(format!("{stem}_transmission.png")), &gray(&r.transmission, w, h))?;
        seconds.write += t0.elapsed().as_secs_f64();
        if !ev.evaluates(f) {
            continue;
        }
        let t0 = Instant::now();
        ev.add(f, r, fused, per_pixel);
        if up.is_some() {
            ev.foggy_fitted.add(&renders[i].foggy, &fitted.image);
        }
        if sheet_rows.len() < 6 {
            // At the fitted resolution: a sheet of camera-resolution frames would be huge.
            let (lr, lw, lh) = (&renders[i], fitted.image.width, fitted.image.height);
            let mut row = vec![fitted.image.clone(), outputs[i].0.image.clone()];
            if let Some(clear) = &fitted.clear {
                row.push(dehaze::dehaze(&fitted.image).image);
                row.push(clear.clone());
            }
            row.push(depth_color(&lr.depth, lw, lh));
            row.push(gray(&lr.transmission, lw, lh));
            sheet_rows.push(row);
        }
        seconds.evaluate += t0.elapsed().as_secs_f64();
    }
    let t0 = Instant::now();
    save_rgb8(&out.join("contact_sheet.png"), &contact_sheet(&sheet_rows))?;
    let measured = fog_measured(gpu);
    let eval = ev.finish(scene, &fog, measured.as_ref(), gpu.normalization().centre[1]);
    seconds.evaluate += t0.elapsed().as_secs_f64();
    let fog_json = serde_json::json!({ "sigma_p": fog.sigma_p, "airlight": fog.airlight, "measured": measured });
    let p = out.join("fog_estimate.json");
    std::fs::write(&p, serde_json::to_string_pretty(&fog_json).unwrap_or_default()).map_err(|e| io_error(&p, e))?;
    let plan = gpu.arena.plan();
    let report = Report {
        version: env!("CARGO_PKG_VERSION"),
        device: gpu.context().info().name.clone(),
        scene: scene.root.display().to_string(),
        frames_train: scene.split(Split::Train).count(),
        frames_test: scene.split(Split::Test).count(),
        warnings: scene.warnings.clone(),
        color_space: gpu.config.color_space,
        color_space_reason: color_space_reason.to_string(),
        fog,
        fog_measured: measured,
        medium_reason,
        capacity_reason,
        config: gpu.config,
        memory_bytes: plan.total_bytes(),
        memory: plan.items().iter().map(|b| (b.name.clone(), b.size)).collect(),
        fit: outcome.clone(),
        fitted_downscale: input.map_or(1, |i| i.factor),
        upsampling_s_per_frame: crate::stats::median(&mut upsampling_s),
        render_samples_evaluated: {
            let (evaluated, all) = gpu.render_samples();
            evaluated as f64 / all.max(1) as f64
        },
        output_seconds: seconds,
        fusion_noise: gpu.calibration(),
        kernel_ms: gpu.training_timings().iter().map(|t| (t.label.to_string(), t.ms)).collect(),
        render_kernel_ms: gpu.render_timings().iter().map(|t| (t.label.to_string(), t.ms)).collect(),
        evaluation: eval,
    };
    let p = out.join("report.json");
    std::fs::write(&p, serde_json::to_string_pretty(&report).unwrap_or_default()).map_err(|e| io_error(&p, e))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::FogMeasured;
    use crate::reference::fusion::MeasuredFog;
    use crate::reference::height_fog::HeightProfile;

    #[test]
    fn a_measured_height_fog_is_reported_at_the_scene_centre() {
        let profile = HeightProfile { up: [0.0, 1.0, 0.0], base: 1.0, scale: 3.0 };
        let fog = MeasuredFog {
            sigma_p: 0.1,
            rel_std: 0.02,
            pairs: 100,
            profile: Some(profile),
            gain_over_render: None,
            airlight: [0.25, 0.5, 0.75],
            airlight_std: 0.001,
        };
        // The centre lies 3 units (one scale height) above the base: e times thinner.
        let m = FogMeasured::at(&fog, [5.0, 4.0, -2.0], |v| 2.0 * v);
        assert!((m.sigma_p - 0.1 / std::f64::consts::E).abs() < 1e-12 && m.height_fog, "{m:?}");
        assert!((m.visibility - 3.0 / m.sigma_p).abs() < 1e-9 && m.rel_std == 0.02);
        assert!(m.airlight == [0.5, 1.0, 1.5] && m.airlight_std == 0.001, "in the input's encoding: {m:?}");
        let m = FogMeasured::at(&MeasuredFog { profile: None, ..fog }, [5.0, 4.0, -2.0], |v| v);
        assert!(m.sigma_p == 0.1 && !m.height_fog, "a homogeneous fog is the same everywhere: {m:?}");
    }
}
