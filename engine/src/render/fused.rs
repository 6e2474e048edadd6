//! Dehazed frames of a fitted scene, fused on the GPU from every frame that sees each pixel's
//! surface ([`crate::reference::fusion`] is the method, `dehaze_fused.comp` applies it): the
//! fusion's inputs (the fitted fog, the stated noise model with its scales measured on the
//! data) and the frames it makes.

use super::{codec, FrameRender, OBSERVATION_TAU};
use crate::data::camera::ray;
use crate::data::image::RgbImage;
use crate::data::scene::Frame;
use crate::error::Result;
use crate::fit::gpu_scene::DehazedPixel;
use crate::fit::GpuScene;
use crate::kernels::dehaze_fused::Fusion;
use crate::model::MediumKind;
use crate::reference::fusion::{fitted_surface_fused, Calibration, Mode, NoiseModel, PathMedium, View};

/// Relative uncertainty of a path's optical depth assumed by the fusion where the fog was not
/// measured on the data (the fitted sigma_p is trusted to about 10%).
pub const OPTICAL_DEPTH_REL: f64 = 0.1;

/// Least relative uncertainty of a measured fog's optical depth the fusion states
/// ([`crate::reference::fusion::MeasuredFog`]): its anchors' spread can say less than the
/// estimate's error (0.0-1.1% on the generated streets in 30 s fits, up to 3.1% at 60 s in
/// dense fog, 1.8% on the light-fog test street with a stated 0.9%).
pub const MIN_OPTICAL_DEPTH_REL: f64 = 0.01;

/// How a frame is dehazed: what [`fusion`] chose, its text saying why (report.json's
/// `dehazed_method`, the command line's `dehazed:` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DehazeMethod {
    /// A homogeneous medium: every frame that sees each pixel's measured surface, fused by
    /// inverse variance.
    Fused,
    /// The `field` medium: as [`DehazeMethod::Fused`], each view's path through the fog being
    /// the transmission its render saw ([`crate::reference::fusion::PathMedium::Rendered`],
    /// which says why).
    FusedRendered,
    /// The `field` medium where a height fog measured on the views' pairs explains them better
    /// than the renders' transmissions: as [`DehazeMethod::Fused`] through it.
    FusedHeight,
    /// As [`DehazeMethod::FusedHeight`] where the measured fog is homogeneous.
    FusedMeasured,
    /// Depth read from the haze (none given): fused as [`DehazeMethod::Fused`], each pixel's
    /// surface being the fitted one, not the reading. Fused through the reading itself (15-25%
    /// off at the median on the generated streets) the held-out frames came out 2.9 dB below
    /// per pixel in moderate fog and 1.0 dB in dense fog (their pixels with a reading; 150
    /// steps, seeds 3 and 4): the reprojection lands on other surfaces. The geometry fitted
    /// to it and to the views' parallax reprojects where the reading does not.
    HazeDepth,
    /// Depth read from the haze, but the pairs of views on the fitted surfaces measured a height
    /// fog (ground fog) where the reading assumed one homogeneous fog: per pixel through the
    /// fitted fog and geometry. Fused through those surfaces, the ground-fog streets without
    /// depth came out 0.6-2.2 dB below per pixel (`bench dehaze` 60 s, seeds 1-2) while the
    /// homogeneous ones gained 0.3-0.9 dB.
    HazeDepthHeightFog,
    /// Depth read from the haze, but the fit on it has run fewer than [`HAZE_DEPTH_MIN_STEPS`]:
    /// the frames as they are.
    HazeDepthUnfitted,
    /// No medium modelled: the frames as they are.
    AsIs,
}

impl DehazeMethod {
    /// What is done, and why, in words.
    pub fn text(self) -> &'static str {
        match self {
            Self::Fused => "fused: every frame that sees each pixel's measured surface, by inverse variance",
            Self::FusedRendered => {
                "fused: every frame that sees each pixel's measured surface, by inverse variance, each through its render's transmission"
            }
            Self::FusedHeight => {
                "fused: every frame that sees each pixel's measured surface, by inverse variance, through the height fog measured on the views"
            }
            Self::FusedMeasured => {
                "fused: every frame that sees each pixel's measured surface, by inverse variance, through the homogeneous fog measured on the views"
            }
            Self::HazeDepth => {
                "fused: every frame that sees each pixel's fitted surface, by inverse variance (no depth given: the geometry fitted to the views and to the depth read from their haze)"
            }
            Self::HazeDepthHeightFog => {
                "per pixel: each frame through the fitted fog and the geometry fitted to the depth read from its haze (no depth given), not fused: the views' pairs measured a height fog the reading assumed away"
            }
            Self::HazeDepthUnfitted => {
                "none: no depth given, and the fit on the depth read from the haze has run too few steps to dehaze through (fit longer): the frames as they are"
            }
            Self::AsIs => "none: no fog modelled, the frames as they are",
        }
    }

    /// Whether the pixels with a measured surface are fused across the views.
    pub fn fuses(self) -> bool {
        matches!(self, Self::Fused | Self::FusedRendered | Self::FusedHeight | Self::FusedMeasured | Self::HazeDepth)
    }

    /// Whether the frames are returned as they are (no fog modelled, or too little fitted).
    pub fn returns_frames_as_is(self) -> bool {
        matches!(self, Self::AsIs | Self::HazeDepthUnfitted)
    }
}

impl std::fmt::Display for DehazeMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.text())
    }
}

/// Steps the fit on the depth read from the haze must have run (since it restarted from the
/// warm-up) before its frames are dehazed through it. Fewer, and the frames are returned as
/// they are ([`DehazeMethod::HazeDepthUnfitted`]): with a budget the warm-up nearly fills (30 s on
/// the generated streets: 10 steps after it), the output came out below the foggy input in
/// PSNR or SSIM in 4 of 6 cells (moderate, dense and ground fog, seeds 1 and 2; ground 8.6 vs
/// 12.0 dB); after 30-70 steps (60 s) it was above it in all 4 cells run
/// (`docs/bench/dehaze_no_depth_budget_2026-12-23.md`).
pub const HAZE_DEPTH_MIN_STEPS: u32 = 30;

/// One frame's dehazed output.
#[derive(Debug, Clone)]
pub struct FusedFrame {
    /// The dehazed frame, input encoding.
    pub image: RgbImage,
    /// Mean over the pixels of the per-pixel standard deviation (compositing space).
    pub mean_std: f64,
    /// Mean number of observations fused per pixel with a measured surface (0 when none).
    pub mean_views: f64,
    /// How it was made.
    pub method: DehazeMethod,
    /// Per pixel, the weight of the observation as it is in its colour
    /// ([`crate::reference::fusion::Dehazed::observed`]).
    pub observed: Vec<f32>,
}

/// The fitted medium and the noise model the fusion uses, with how it dehazes: fused through
/// the homogeneous medium, fused through the views' rendered transmissions with the `field`
/// medium, the frames as they are with none (a blend with the render would only add the render's error);
/// a clip whose depth was read from its haze through its fitted surfaces
/// ([`DehazeMethod::HazeDepth`]; per pixel where the calibration measured a height fog). The
/// noise model: the observation noise, the misregistration scale and the render's error as
/// [`calibrate`] measured them ([`GpuScene::calibration`]); without a measurement, the foggy
/// renders' residual (renders the frames whose renders are stale, frame `next` last: the first
/// to be dehazed) and the render's 1 / [`OBSERVATION_TAU`] times it; the airlight's from its
/// disagreement with the data's dark-channel prior.
pub fn fusion(gpu: &mut GpuScene, next: Option<usize>) -> Result<(Fusion, DehazeMethod)> {
    let fog = gpu.fog()?;
    let (mode, sigma_p, method) = match gpu.layout.config.medium {
        MediumKind::None => (Mode::AsIs, None, DehazeMethod::AsIs),
        MediumKind::Field => (Mode::Fused, None, DehazeMethod::FusedRendered),
        MediumKind::Homogeneous => (Mode::Fused, Some(fog.sigma_p), DehazeMethod::Fused),
    };
    let (mode, method) = match mode {
        Mode::Fused if gpu.depth_from_haze.is_some() && gpu.steps_done() < HAZE_DEPTH_MIN_STEPS => {
            (Mode::AsIs, DehazeMethod::HazeDepthUnfitted)
        }
        Mode::Fused if gpu.depth_from_haze.is_some() => (Mode::Fused, DehazeMethod::HazeDepth),
        _ => (mode, method),
    };
    let mut airlight = fog.airlight.map(codec(gpu.config.color_space).0);
    let residual = gpu.observation_std(next.map(|i| i as u32))?;
    let mut noise = stated_noise(gpu, airlight, residual);
    let (mut sigma_p, mut height, mut method, mut mode) = (sigma_p, None, method, mode);
    if let Some(c) = gpu.calibration() {
        noise.observation = c.observation;
        noise.render = c.render;
        noise.misregistration = c.misregistration;
        if let (DehazeMethod::HazeDepth, Some(_)) = (method, c.fog.and_then(|f| f.profile)) {
            // The depth read from the haze assumed one homogeneous fog; the fitted surfaces
            // trained on it cannot be trusted to pair views in a fog their pairs say varies.
            mode = Mode::PerPixel;
            method = DehazeMethod::HazeDepthHeightFog;
        }
        // The fog measured on the pairs the fusion fuses, rather than the fitted one: the fit
        // trades the fog against the clear scene and drifts from it (on the built-in street at
        // 450 steps the fused near pixels were 30.4 dB through the fitted fog, 42.3 through this).
        // With the `field` medium the calibration keeps a fog only where it explains the pairs
        // better than the renders' transmissions ([`crate::reference::height_fog::measure`]).
        if let (Mode::Fused, Some(f)) = (mode, c.fog) {
            sigma_p = Some(f.sigma_p);
            height = f.profile;
            airlight = f.airlight;
            noise.optical_depth_rel = f.rel_std.max(MIN_OPTICAL_DEPTH_REL);
            method = match (f.profile, gpu.layout.config.medium) {
                _ if method == DehazeMethod::HazeDepth => method,
                (Some(_), _) => DehazeMethod::FusedHeight,
                (None, MediumKind::Field) => DehazeMethod::FusedMeasured,
                (None, _) => DehazeMethod::Fused,
            };
        }
    }
    let fitted_surfaces = gpu.depth_from_haze.is_some() && mode == Mode::Fused;
    Ok((Fusion { mode, sigma_p, height, airlight, noise, fitted_surfaces }, method))
}

/// The noise model as stated, with observation noise `observation` (`airlight`: the fitted
/// one, compositing space).
fn stated_noise(gpu: &GpuScene, airlight: [f64; 3], observation: f64) -> NoiseModel {
    let prior = gpu.airlight_prior();
    NoiseModel {
        observation,
        optical_depth_rel: OPTICAL_DEPTH_REL,
        airlight: (0..3).map(|c| (prior[c] - airlight[c]).abs()).fold(0.5 / 255.0, f64::max),
        resampling: 0.5,
        render: observation / OBSERVATION_TAU,
        occlusion_rel: 0.05,
        max_footprint_ratio: 1.5,
        min_transmission: 1e-3,
        consistency_sigmas: 2.5,
        misregistration: 1.0,
        blend: OBSERVATION_TAU,
    }
}

/// Frames the calibration reads renders of (evenly spaced, with depth).
pub const CALIBRATION_FRAMES: usize = 4;

/// Pixels per frame the calibration samples at most.
const CALIBRATION_PIXELS: usize = 4096;

/// Measures the fusion's noise scales on the data ([`crate::reference::fusion::calibrate`]) at
/// the frames `targets`, given `renders` (frame index and its render at fog scale 1 with the
/// current parameters; the targets' among them, and any other frame's the caller has: a frame
/// without one takes part through its measured depth alone), and keeps them for the fusions
/// that follow ([`GpuScene::set_calibration`]); without enough pixels with a measured surface,
/// the noise model stays the fit's residual. Returns what was measured.
pub fn calibrate(
    gpu: &mut GpuScene,
    frames: &[Frame],
    renders: &[(usize, &FrameRender)],
    targets: &[usize],
) -> Result<Option<Calibration>> {
    let fog = gpu.fog()?;
    let (dec, space) = (codec(gpu.config.color_space).0, gpu.config.color_space);
    let airlight = fog.airlight.map(dec);
    let medium = match gpu.layout.config.medium {
        MediumKind::None => return Ok(None),
        // Depth read from the haze assumed one homogeneous fog, so `auto` could not see a
        // height fog in it; the fitted surfaces can: the renders' paths are replaced by the
        // fog the pairs measure (a height fog where it explains them better) only where that
        // explains them better, as for the `field` medium.
        MediumKind::Homogeneous if gpu.depth_from_haze.is_some() => PathMedium::Rendered { airlight },
        MediumKind::Homogeneous => PathMedium::Homogeneous { sigma_p: fog.sigma_p, airlight },
        MediumKind::Field => PathMedium::Rendered { airlight },
    };
    // Its thresholds alone: the scales are what is measured.
    let base = stated_noise(gpu, airlight, 0.5 / 255.0);
    let decoded: Vec<Vec<f32>> = frames.iter().map(|f| f.image.in_space(space).data).collect();
    let rendered = |i: usize| renders.iter().find(|r| r.0 == i).map(|r| r.1);
    // Depth read from the haze is the fit's prior, not a measurement: the fitted surfaces are
    // measured on as the sensor's would be (render_surface's depth_prior, dehaze_fused's
    // fitted_surfaces).
    let prior_only = gpu.depth_from_haze.is_some();
    let mut surfaces = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let n = f.image.pixels();
        let (mut dist, mut measured, mut std) = (vec![0.0f32; n], vec![false; n], vec![0.0f32; n]);
        let mut transmission = vec![0.0f32; n];
        let w = f.image.width as usize;
        let r = rendered(i);
        for p in 0..n {
            let to_distance = || ray(&f.intrinsics, &f.pose, (p % w) as f64 + 0.5, (p / w) as f64 + 0.5).z_to_distance;
            let m = f
                .depth
                .as_ref()
                .filter(|_| !prior_only)
                .map(|d| d[p])
                .filter(|&z| z > 0.0 && z.is_finite())
                .map(|z| f64::from(z) * to_distance());
            let (fitted, opacity) = match r {
                Some(r) => (f64::from(r.depth[p]) * to_distance(), f64::from(r.opacity[p])),
                None => (0.0, 0.0),
            };
            let (d, s) = crate::reference::fusion::surface(m, fitted, opacity);
            // Without a render, only measured surfaces: the occlusion test needs a distance.
            if m.is_some() || r.is_some() {
                (dist[p], std[p], measured[p]) = (d as f32, s as f32, m.is_some());
            }
            transmission[p] = r.map_or(0.0, |r| r.transmission[p]);
        }
        if prior_only {
            // The fitted surfaces the fusion fuses ([`crate::reference::fusion::fitted_surface_fused`]).
            let view = View {
                intrinsics: &f.intrinsics,
                pose: &f.pose,
                image: None,
                distance: &dist,
                measured: &measured,
                distance_std: &std,
                transmission: &transmission,
            };
            let fused: Vec<bool> = (0..n).map(|p| fitted_surface_fused(&view, p, &medium, &base)).collect();
            measured = fused;
        }
        surfaces.push((dist, measured, std, transmission));
    }
    let views: Vec<View<'_>> = frames
        .iter()
        .zip(&decoded)
        .zip(&surfaces)
        .map(|((f, img), (distance, measured, distance_std, transmission))| View {
            intrinsics: &f.intrinsics,
            pose: &f.pose,
            image: Some(img),
            distance,
            measured,
            distance_std,
            transmission,
        })
        .collect();
    let clears: Vec<(usize, Vec<f32>)> = targets
        .iter()
        .filter_map(|&i| rendered(i).map(|r| (i, r.clear.data.iter().map(|&v| dec(f64::from(v)) as f32).collect())))
        .collect();
    let targets: Vec<(usize, &[f32])> = clears.iter().map(|(i, c)| (*i, c.as_slice())).collect();
    let stride = frames.iter().map(|f| f.image.pixels()).max().unwrap_or(0).div_ceil(CALIBRATION_PIXELS).max(1);
    let c = crate::reference::fusion::calibrate(&views, &targets, &medium, &base, stride);
    gpu.set_calibration(c);
    Ok(c)
}

/// Measures the fusion's noise ([`calibrate`]) where it is due
/// ([`GpuScene::calibration_due`]), rendering the frames it needs (not frame `last` where it
/// can: [`calibration_frames`]).
pub fn calibrate_if_due(gpu: &mut GpuScene, frames: &[Frame], last: Option<usize>) -> Result<()> {
    if !gpu.calibration_due() {
        return Ok(());
    }
    let chosen = calibration_frames(frames, last);
    let renders = chosen.iter().map(|&i| super::render_frame(gpu, &frames[i], i, 1.0)).collect::<Result<Vec<_>>>()?;
    let pairs: Vec<(usize, &FrameRender)> = chosen.iter().copied().zip(&renders).collect();
    calibrate(gpu, frames, &pairs, &chosen).map(|_| ())
}

/// Up to [`CALIBRATION_FRAMES`] frames with depth, evenly spaced, other than `last` where
/// others have depth: the frames [`calibrate`] needs renders of (frame `last` is to be
/// dehazed next, and rendered last so that its clear render is the one the fusion reads).
pub fn calibration_frames(frames: &[Frame], last: Option<usize>) -> Vec<usize> {
    let mut with_depth: Vec<usize> = (0..frames.len()).filter(|&i| frames[i].depth.is_some()).collect();
    if with_depth.len() > 1 {
        with_depth.retain(|&i| Some(i) != last);
    }
    let k = with_depth.len().min(CALIBRATION_FRAMES);
    (0..k).map(|j| with_depth[j * with_depth.len() / k]).collect()
}

/// Dehazes `frame` (frame `index` of a fitted scene) as `fusion` says, handing `sink` each
/// pixel's index, colour (input encoding) and the kernel's record of it: on the GPU, or without
/// a medium the frame exactly as it is (views 0, std 0). The one place both the command line's
/// frames and the C ABI's streamed pixels are made.
pub fn dehaze_into(
    gpu: &mut GpuScene,
    frame: &Frame,
    index: usize,
    fusion: &Fusion,
    sink: &mut dyn FnMut(usize, [f32; 3], &DehazedPixel),
) -> Result<()> {
    if fusion.mode == Mode::AsIs {
        for (i, c) in frame.image.data.chunks_exact(3).enumerate() {
            let px = DehazedPixel { color: [c[0], c[1], c[2]], std: 0.0, views: 0, fused: false, observed: 1.0 };
            sink(i, px.color, &px);
        }
        return Ok(());
    }
    let enc = codec(gpu.config.color_space).1;
    let input = &frame.image.data;
    gpu.dehaze_into(index as u32, fusion, &mut |i, px| {
        // The kernel saw the frame's 8-bit copy: the part of the colour that is the observation
        // as it is takes the input's own value (a sky returned as observed is the input, not its
        // rounding, which moved a near-uniform sky by up to 1/510 alike in every pixel).
        let color = [0, 1, 2].map(|c| {
            let x = input[i * 3 + c];
            let stored = (x.clamp(0.0, 1.0) * 255.0).round() / 255.0;
            enc(f64::from(px.color[c])) as f32 + px.observed * (x - stored)
        });
        sink(i, color, px)
    })
}

/// Frame `index` of a fitted scene (`frame`) dehazed as `fusion` says ([`dehaze_into`]).
pub fn dehaze_frame(
    gpu: &mut GpuScene,
    frame: &Frame,
    index: usize,
    fusion: &Fusion,
    method: DehazeMethod,
) -> Result<FusedFrame> {
    let mut image = RgbImage::new(frame.image.width, frame.image.height);
    let mut observed = vec![0.0; image.pixels()];
    let (mut std_sum, mut views, mut surfaces) = (0.0f64, 0u64, 0u64);
    dehaze_into(gpu, frame, index, fusion, &mut |i, color, px| {
        image.data[i * 3..i * 3 + 3].copy_from_slice(&color);
        observed[i] = px.observed;
        std_sum += f64::from(px.std);
        if px.fused {
            views += u64::from(px.views);
            surfaces += 1;
        }
    })?;
    let n = image.pixels().max(1) as f64;
    Ok(FusedFrame { image, mean_std: std_sum / n, mean_views: views as f64 / surfaces.max(1) as f64, method, observed })
}

/// Dehazes the frames `targets` of a fitted scene whose frames are `frames` ([`fusion`],
/// [`dehaze_frame`]), given `renders`: every frame's render at fog scale 1 at the current
/// step, which the fusion's surfaces come from and each target's clear render and
/// transmission are put back from ([`GpuScene::restore_target`]) instead of a second render.
pub fn dehaze_rendered(
    gpu: &mut GpuScene,
    frames: &[Frame],
    renders: &[FrameRender],
    targets: &[usize],
) -> Result<Vec<FusedFrame>> {
    if gpu.calibration_due() {
        let all: Vec<(usize, &FrameRender)> = renders.iter().enumerate().collect();
        calibrate(gpu, frames, &all, &calibration_frames(frames, None))?;
    }
    let (f, method) = fusion(gpu, targets.first().copied())?;
    let dec = codec(gpu.config.color_space).0;
    targets
        .iter()
        .map(|&t| {
            if f.mode != Mode::AsIs {
                let r = &renders[t];
                let clear: Vec<f32> = r.clear.data.iter().map(|&v| dec(f64::from(v)) as f32).collect();
                gpu.restore_target(t as u32, &clear, &r.transmission)?;
            }
            dehaze_frame(gpu, &frames[t], t, &f, method)
        })
        .collect()
}
