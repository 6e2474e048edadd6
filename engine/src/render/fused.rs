//! Multi-view fused dehazing of a fitted scene's frames ([`crate::reference::fusion`] is the
//! method): every frame's best depth (the input depth where measured, the fitted depth
//! elsewhere), the stated noise model from the fit's own residual, and the fused frames with
//! their per-pixel standard deviation.

use super::{blend_observation, codec, FrameRender, OBSERVATION_TAU};
use crate::data::camera::ray;
use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;
use crate::data::scene::Frame;
use crate::model::field_layout::MEDIUM_GRID_PLANES;
use crate::model::medium::{self, FogEstimate};
use crate::model::{FieldLayout, MediumKind};
use crate::reference::fusion::{fuse_pixel, NoiseModel, PathMedium, View};

/// Relative uncertainty of a path's optical depth assumed by the fusion (the fitted sigma_p is
/// trusted to about 10%).
pub const OPTICAL_DEPTH_REL: f64 = 0.1;
/// A surface is taken from the fitted depth where the fitted clear opacity is at least this.
pub const MIN_OPACITY: f32 = 0.5;

/// One frame's fused output.
#[derive(Debug, Clone)]
pub struct FusedFrame {
    /// The dehazed frame, input encoding.
    pub image: RgbImage,
    /// Mean over the pixels of the per-pixel standard deviation (compositing space).
    pub mean_std: f64,
    /// Mean number of observations fused per pixel with a surface.
    pub mean_views: f64,
    /// How it was made.
    pub method: &'static str,
}

/// Distance along each pixel's ray to the surface: the frame's measured depth where it has one,
/// else the fitted depth where the fitted scene is opaque, else 0 (nothing).
pub fn best_distance(frame: &Frame, render: &FrameRender) -> Vec<f32> {
    let w = frame.intrinsics.width as usize;
    (0..render.depth.len())
        .map(|i| {
            let z = match &frame.depth {
                Some(d) if d[i] > 0.0 && d[i].is_finite() => d[i],
                _ if render.opacity[i] >= MIN_OPACITY => render.depth[i],
                _ => 0.0,
            };
            let r = ray(&frame.intrinsics, &frame.pose, (i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            (f64::from(z) * r.z_to_distance) as f32
        })
        .collect()
}

/// The uncertainty of [`best_distance`] per pixel: where the input depth and the fitted depth
/// both exist, their disagreement (at least 1% of the distance, the sensor's own floor);
/// where only one exists, 5% of the distance.
pub fn distance_std(frame: &Frame, render: &FrameRender, distance: &[f32]) -> Vec<f32> {
    (0..distance.len())
        .map(|i| {
            let fitted = render.opacity[i] >= MIN_OPACITY;
            match &frame.depth {
                Some(d) if d[i] > 0.0 && d[i].is_finite() && fitted => {
                    let rel = ((d[i] - render.depth[i]) / d[i]).abs();
                    distance[i] * rel.max(0.01)
                }
                _ => 0.05 * distance[i],
            }
        })
        .collect()
}

/// The decoded (compositing-space) pixels of an image.
fn decoded(img: &RgbImage, color_space: ColorSpace) -> Vec<f32> {
    let (dec, _) = codec(color_space);
    img.data.iter().map(|&v| dec(f64::from(v)) as f32).collect()
}

/// Root-mean-square difference of the foggy re-renders and the observed frames (`observed`:
/// already decoded), compositing space: the observation noise (plus what the fit could not
/// explain) of the noise model.
pub fn observation_std(observed: &[Vec<f32>], renders: &[FrameRender], color_space: ColorSpace) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (a, r) in observed.iter().zip(renders) {
        let b = decoded(&r.foggy, color_space);
        sum += a.iter().zip(&b).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>();
        n += a.len();
    }
    (sum / n.max(1) as f64).sqrt().max(0.5 / 255.0)
}

/// The airlight's uncertainty: the largest per-channel difference of the fitted airlight `a`
/// (compositing space) from the data's own dark-channel estimate, floored at half an 8-bit
/// step.
pub fn airlight_std(frames: &[Frame], a: [f64; 3], color_space: ColorSpace) -> f64 {
    let (dec, _) = codec(color_space);
    let data: Vec<[f64; 3]> = frames.iter().map(|f| crate::dehaze::estimate_airlight(&f.image).map(dec)).collect();
    let n = data.len().max(1) as f64;
    let mean = [0, 1, 2].map(|c| data.iter().map(|d| d[c]).sum::<f64>() / n);
    (0..3).map(|c| (mean[c] - a[c]).abs()).fold(0.5 / 255.0, f64::max)
}

/// The fitted medium as the fusion integrates it: `params` the scene's parameters, `fog` its
/// readout (the homogeneous airlight, input encoding).
pub fn path_medium<'a>(
    layout: &FieldLayout,
    params: &'a [f64],
    fog: &FogEstimate,
    norm: &crate::data::scene::Normalization,
    color_space: ColorSpace,
) -> PathMedium<'a> {
    match layout.config.medium {
        MediumKind::Field => {
            let (g, m) = (layout.medium_grid_offset as usize, layout.medium_offset as usize);
            let plane = layout.config.medium_grid.pow(3) as usize;
            PathMedium::Grid {
                grid: layout.config.medium_grid,
                planes: &params[g..g + MEDIUM_GRID_PLANES as usize * plane],
                global_logits: [0, 1, 2].map(|c| params[m + medium::AIRLIGHT + c]),
                centre: norm.centre,
                radius: norm.radius,
                steps: 16,
            }
        }
        _ => PathMedium::Homogeneous { sigma_p: fog.sigma_p, airlight: fog.airlight.map(codec(color_space).0) },
    }
}

/// Fuses every frame listed in `targets` from all `frames` (their `renders` in the same
/// order): the surface of each pixel found in every frame that sees it, inverted through its
/// own path, fused with the clear render by inverse variance. Pixels without a measured
/// surface get the per-pixel blend of [`blend_observation`].
pub fn dehaze_fused(
    frames: &[Frame],
    renders: &[FrameRender],
    targets: &[usize],
    medium: &PathMedium<'_>,
    fog: &FogEstimate,
    color_space: ColorSpace,
) -> Vec<FusedFrame> {
    let (dec, enc) = codec(color_space);
    let a = fog.airlight.map(dec);
    let images: Vec<Vec<f32>> = frames.iter().map(|f| decoded(&f.image, color_space)).collect();
    let distances: Vec<Vec<f32>> = frames.iter().zip(renders).map(|(f, r)| best_distance(f, r)).collect();
    let measured: Vec<Vec<bool>> = frames
        .iter()
        .map(|f| match &f.depth {
            Some(d) => d.iter().map(|z| *z > 0.0 && z.is_finite()).collect(),
            None => vec![false; f.image.pixels()],
        })
        .collect();
    let stds: Vec<Vec<f32>> =
        frames.iter().zip(renders).zip(&distances).map(|((f, r), d)| distance_std(f, r, d)).collect();
    let views: Vec<View<'_>> = frames
        .iter()
        .zip(images.iter().zip(distances.iter().zip(&measured)))
        .zip(&stds)
        .map(|((f, (img, (d, m))), sd)| View {
            intrinsics: &f.intrinsics,
            pose: &f.pose,
            image: Some(img),
            distance: d,
            measured: m,
            distance_std: sd,
        })
        .collect();
    let s = observation_std(&images, renders, color_space);
    let noise = NoiseModel {
        observation: s,
        optical_depth_rel: OPTICAL_DEPTH_REL,
        airlight: airlight_std(frames, a, color_space),
        resampling: 0.5,
        render: s / OBSERVATION_TAU,
        occlusion_rel: 0.05,
        max_footprint_ratio: 1.5,
        min_transmission: 1e-3,
        consistency_sigmas: 2.5,
    };
    targets
        .iter()
        .map(|&t| {
            let (frame, render) = (&frames[t], &renders[t]);
            let clear = decoded(&render.clear, color_space);
            let mut out = RgbImage::new(frame.image.width, frame.image.height);
            let (mut std_sum, mut views_sum, mut surfaces) = (0.0, 0.0, 0usize);
            for i in 0..frame.image.pixels() {
                let fit = [0, 1, 2].map(|c| f64::from(clear[i * 3 + c]));
                let (j, std) = match fuse_pixel(&views, t, i, fit, medium, &noise) {
                    Some(f) => {
                        views_sum += f64::from(f.views);
                        surfaces += 1;
                        (f.color, f.std.iter().sum::<f64>() / 3.0)
                    }
                    None => {
                        let obs = [0, 1, 2].map(|c| f64::from(images[t][i * 3 + c]));
                        let l = f64::from(render.transmission[i]);
                        (blend_observation(obs, fit, l, a, OBSERVATION_TAU), noise.render)
                    }
                };
                std_sum += std;
                for c in 0..3 {
                    out.data[i * 3 + c] = enc(j[c]) as f32;
                }
            }
            let n = frame.image.pixels().max(1) as f64;
            FusedFrame {
                image: out,
                mean_std: std_sum / n,
                mean_views: views_sum / surfaces.max(1) as f64,
                method: "fused: every frame that sees each pixel's surface, by inverse variance",
            }
        })
        .collect()
}

/// How the `field` medium's frames are dehazed, and why: its path integration here (16
/// midpoint steps through the grid) does not yet agree with the render's transmission (0.32 vs
/// 0.39 mean on the ground-fog street), and fused frames came out 1.4 dB below the per-pixel
/// ones there (issue 11).
pub const FIELD_MEDIUM_METHOD: &str =
    "per pixel: the field medium's path transmission does not yet match the render's, so views are not fused";

/// Fuses the frames `targets` of a fitted scene from all of its `frames` (their `renders` in
/// the same order), with the fitted fog; with the `field` medium, dehazes them per pixel
/// instead ([`FIELD_MEDIUM_METHOD`]); with no medium, returns them as they are.
pub fn dehaze_fitted(
    gpu: &mut crate::fit::GpuScene,
    frames: &[Frame],
    renders: &[FrameRender],
    targets: &[usize],
) -> crate::Result<Vec<FusedFrame>> {
    let params = gpu.params()?;
    let fog = crate::fit::fog_estimate(&gpu.layout, &params, gpu.config.color_space);
    if gpu.layout.config.medium == MediumKind::None {
        // No fog modelled, nothing to remove: the frame as it is (a blend with the render
        // would only add the render's error).
        let as_is = |&t: &usize| FusedFrame {
            image: frames[t].image.clone(),
            mean_std: 0.0,
            mean_views: 1.0,
            method: "none: no fog modelled, the frames as they are",
        };
        return Ok(targets.iter().map(as_is).collect());
    }
    if gpu.layout.config.medium == MediumKind::Field {
        let per_pixel = |&t: &usize| FusedFrame {
            image: super::dehaze_observed(
                &frames[t].image,
                &renders[t],
                fog.airlight,
                gpu.config.color_space,
                OBSERVATION_TAU,
            ),
            mean_std: f64::NAN,
            mean_views: 1.0,
            method: FIELD_MEDIUM_METHOD,
        };
        return Ok(targets.iter().map(per_pixel).collect());
    }
    let params: Vec<f64> = params.iter().map(|&v| f64::from(v)).collect();
    let medium = path_medium(&gpu.layout, &params, &fog, &gpu.norm, gpu.config.color_space);
    Ok(dehaze_fused(frames, renders, targets, &medium, &fog, gpu.config.color_space))
}
