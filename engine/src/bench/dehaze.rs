//! Dehazing where it is hard: generated streets over fog densities, compositing spaces, ground
//! fog and depth conditions (exact, stereo-like, none), each fitted with the defaults for a
//! time budget (frames with sensor noise 0.01 and 8-bit values) and evaluated on the held-out
//! frames: the foggy input, the dark channel prior (plain, on the input encoding; and with the
//! guided filter in the fit's compositing space),
//! the per-pixel inversion, the fused output, the fitted clear render alone, and the
//! single-frame oracle (true depth, true fog, one frame), each on all pixels and on the near
//! (with input depth) and far (without) pixels, with the seconds and steps that produced them.

use crate::data::camera::ray;
use crate::data::color::ColorSpace;
use crate::data::image::RgbImage;
use crate::data::scene::Split;
use crate::data::synthetic::{add_sensor_noise, generate, optical_depth, DepthCondition, FogModel, SyntheticConfig};
use crate::error::Result;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use crate::report::{evaluate, quality, NearFarError};
use std::sync::Arc;
use std::time::Instant;

/// Standard deviation of the sensor noise added to every frame (then quantised to 8 bits).
pub const SENSOR_NOISE: f64 = 0.01;

/// One cell of the table.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    /// Fog name, one of [`FOGS`].
    pub fog: &'static str,
    /// Which values the generator composited the fog on.
    pub color_space: ColorSpace,
    /// Which the fit assumes (`FitConfig::color_space`).
    pub fit_space: ColorSpace,
    /// What the depth sensor gave.
    pub depth: DepthCondition,
    /// Scene seed.
    pub seed: u64,
}

/// The named fogs of the cells: `clear` (none, where dehazing must return the input),
/// `thin` (0.007/m, optical depth about 0.13 across a street), `light` (0.015/m), `moderate`
/// (0.04/m), `dense` (0.08/m) and `ground` (0.15/m at the ground, scale height 3 m).
pub const FOGS: [&str; 6] = ["clear", "thin", "light", "moderate", "dense", "ground"];

/// The fog of a named cell ([`FOGS`]).
pub fn fog_model(name: &str) -> Option<FogModel> {
    Some(match name {
        "clear" => FogModel::None,
        "thin" => FogModel::Homogeneous { sigma_p: 0.007 },
        "light" => FogModel::Homogeneous { sigma_p: 0.015 },
        "moderate" => FogModel::Homogeneous { sigma_p: 0.04 },
        "dense" => FogModel::Homogeneous { sigma_p: 0.08 },
        "ground" => FogModel::Height { sigma_p: 0.15, height_scale: 3.0 },
        _ => return None,
    })
}

/// PSNR of one output: all, near and far pixels (None where there are none), and SSIM on all.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scores {
    /// All pixels.
    pub all: f64,
    /// SSIM, all pixels.
    pub ssim: f64,
    /// Pixels with input depth.
    pub near: Option<f64>,
    /// Pixels without.
    pub far: Option<f64>,
}

/// One measured cell.
#[derive(Debug, Clone)]
pub struct Row {
    /// The cell.
    pub cell: Cell,
    /// Fit seconds (initialisation and training).
    pub seconds: f64,
    /// Steps fitted.
    pub steps: u32,
    /// |sigma_p - truth| / truth (in clear air, sigma_p itself, 1/m).
    pub sigma_p_error: f64,
    /// The same error of the fog the fusion inverted through: the one measured on
    /// the fused pairs ([`crate::reference::fusion::MeasuredFog`]); None where it used the
    /// fitted one.
    pub fused_sigma_p_error: Option<f64>,
    /// The medium `auto` chose.
    pub medium: crate::model::MediumKind,
    /// Why, in the session's words (report.json's medium reason).
    pub medium_reason: String,
    /// Share of the rendered samples at which the networks were evaluated (the rest skipped
    /// as empty space): what a rendered frame costs.
    pub evaluated: f64,
    /// Scores in [`OUTPUTS`] order.
    pub scores: Vec<Scores>,
}

/// The outputs compared, in [`Row::scores`] order.
pub const OUTPUTS: [&str; 7] = ["input", "dcp", "dcp_guided", "per_pixel", "fused", "clear_render", "oracle"];

/// The single-frame oracle: each pixel with a true surface inverted through the true fog and
/// the true airlight (in the space the fog was composited in); the input elsewhere.
pub fn oracle(cfg: &SyntheticConfig, frame: &crate::data::Frame, truth_depth: &[f32]) -> RgbImage {
    let mut out = frame.image.clone();
    let w = frame.intrinsics.width as usize;
    let (dec, enc) = crate::render::codec(cfg.color_space);
    let a = cfg.airlight_srgb.map(dec);
    for (i, &z) in truth_depth.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let r = ray(&frame.intrinsics, &frame.pose, (i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let l = (-optical_depth(&cfg.fog, r.origin, r.dir, f64::from(z) * r.z_to_distance)).exp();
        for c in 0..3 {
            let obs = dec(f64::from(frame.image.data[i * 3 + c]));
            out.data[i * 3 + c] = enc(((obs - a[c] * (1.0 - l)) / l.max(1e-6)).clamp(0.0, 1.0)) as f32;
        }
    }
    out
}

/// Fits one cell for `seconds` with `base` (its compositing space set by the cell) and
/// measures every output.
pub fn run_cell(ctx: &Arc<Context>, cell: Cell, seconds: f64, base: &FitConfig) -> Result<Row> {
    let fog = fog_model(cell.fog).ok_or_else(|| crate::Error::Config(format!("unknown fog {}", cell.fog)))?;
    let cfg = SyntheticConfig { fog, seed: cell.seed, color_space: cell.color_space, ..Default::default() };
    let truth = generate(&cfg);
    let mut scene = truth.clone();
    cell.depth.apply(&mut scene, cell.seed);
    add_sensor_noise(&mut scene, SENSOR_NOISE, cell.seed);
    let start = Instant::now();
    let config = FitConfig { color_space: cell.fit_space, ..*base };
    let mut s = Session::from_scene(ctx, scene.clone(), &config, Medium::Auto, BudgetPolicy::Exact)?;
    let end = s.fit(None, seconds, &mut |_| Control::Continue)?;
    let fit_seconds = start.elapsed().as_secs_f64();
    // Without a modelled medium, the fog measured (on sensor or fitted depth) is the estimate.
    let measured = s.outcome(end)?.sigma_multiview;
    let (eval, fog_fit) = evaluate(&mut s)?;
    let (evaluated, composited) = s.gpu().render_samples();
    // A measured height fog is compared where the truth is: at the normalization centre.
    let fused_sigma = crate::report::fog_measured(s.gpu()).map(|m| m.sigma_p);
    let nf = |name: &str| eval.near_far.iter().find(|n| n.output == name).cloned().unwrap_or_default();
    let mut scores: Vec<Scores> = [
        ("input", eval.foggy_input),
        ("dcp", eval.dcp_baseline),
        ("dcp_guided", eval.dcp_guided),
        ("per_pixel", eval.dehazed_per_pixel),
        ("fused", eval.dehazed),
        ("clear_render", eval.clear_render),
    ]
    .iter()
    .map(|&(name, q)| {
        let n = nf(name);
        let q = q.unwrap_or(crate::report::Quality { psnr: f64::NAN, ssim: f64::NAN });
        Scores { all: q.psnr, ssim: q.ssim, near: n.near, far: n.far }
    })
    .collect();
    // The oracle on the same frames and masks, against the same clear frames, measured alike.
    let (mut pairs, mut errors) = (Vec::new(), NearFarError::default());
    for (f, t) in scene.frames.iter().zip(&truth.frames).filter(|(f, _)| f.split == Split::Test) {
        let (Some(clear), Some(td)) = (&t.clear, &t.depth) else { continue };
        let o = oracle(&cfg, f, td);
        errors.add(f, &o, clear);
        pairs.push((o, clear.clone()));
    }
    let (near, far) = errors.db();
    let q = quality(&pairs).unwrap_or(crate::report::Quality { psnr: f64::NAN, ssim: f64::NAN });
    scores.push(Scores { all: q.psnr, ssim: q.ssim, near, far });
    let truth_sigma = match fog {
        FogModel::Homogeneous { sigma_p } => sigma_p,
        FogModel::Height { sigma_p, height_scale } => {
            sigma_p * (-s.gpu().normalization().centre[1] / height_scale).exp()
        }
        FogModel::None => 0.0,
    };
    // Clear air has no relative error: there the sigma_p found is the error.
    let error = |sigma: f64| if truth_sigma > 0.0 { (sigma - truth_sigma).abs() / truth_sigma } else { sigma };
    Ok(Row {
        cell,
        seconds: fit_seconds,
        steps: end.last.step,
        sigma_p_error: error(measured.filter(|_| fog_fit.sigma_p == 0.0).unwrap_or(fog_fit.sigma_p)),
        fused_sigma_p_error: fused_sigma.map(error),
        medium: fog_fit.medium,
        medium_reason: s.medium_reason().to_string(),
        evaluated: evaluated as f64 / composited.max(1) as f64,
        scores,
    })
}

/// The table: one line per cell, every output as PSNR all (SSIM all) / PSNR near / PSNR far.
pub fn markdown(rows: &[Row]) -> String {
    let mut md =
        String::from("| fog | space (fit) | depth | seed | s | steps | medium | evaluated | sigma_p err (fused) |");
    for o in OUTPUTS {
        md.push_str(&format!(" {o} all (SSIM) / near / far |"));
    }
    md.push_str("\n|---|---|---|---|---|---|---|---|---|");
    md.push_str(&"---|".repeat(OUTPUTS.len()));
    md.push('\n');
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for r in rows {
        let clear = matches!(fog_model(r.cell.fog), Some(FogModel::None));
        let sigma_error = |e: f64| if clear { format!("{e:.4}/m") } else { format!("{:.1}%", 100.0 * e) };
        let name = |c: ColorSpace| match c {
            ColorSpace::Linear => "linear",
            ColorSpace::Display => "display",
        };
        let space = format!("{} ({})", name(r.cell.color_space), name(r.cell.fit_space));
        md.push_str(&format!(
            "| {} | {space} | {} | {} | {:.0} | {} | {:?} | {:.0}% | {} ({}) |",
            r.cell.fog,
            r.cell.depth.name(),
            r.cell.seed,
            r.seconds,
            r.steps,
            r.medium,
            100.0 * r.evaluated,
            sigma_error(r.sigma_p_error),
            r.fused_sigma_p_error.map_or("-".to_string(), sigma_error)
        ));
        for s in &r.scores {
            md.push_str(&format!(" {:.2} ({:.3}) / {} / {} |", s.all, s.ssim, f(s.near), f(s.far)));
        }
        md.push('\n');
    }
    md
}
