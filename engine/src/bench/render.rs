//! Render speed at equal error: a street fitted for growing budgets, every frame rendered with
//! empty-space skipping and early termination and with every sample evaluated, alternating
//! frame by frame in the same run; seconds per frame of each, the fraction of samples evaluated, how far
//! apart the two renders are (PSNR of the foggy renders, largest relative depth difference),
//! and seconds per fused dehazed frame (its surfaces and clear render taken from the renders);
//! with the held-out errors at each budget (the dehazed outputs' drift over a fit: the fitted
//! airlight's error is reported beside them).

use crate::data::scene::Scene;
use crate::data::synthetic::{generate, FogModel, SyntheticConfig};
use crate::error::Result;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use crate::metrics::psnr;
use crate::render::{fused, render_frame, FrameRender};
use crate::stats::median;
use std::sync::Arc;
use std::time::Instant;

/// One measurement: a seed at one fit budget.
#[derive(Debug, Clone)]
pub struct Row {
    /// Scene seed.
    pub seed: u64,
    /// Seconds fitted so far.
    pub fit_s: f64,
    /// Steps fitted so far.
    pub steps: u32,
    /// Median seconds per frame, every sample evaluated.
    pub full_s: f64,
    /// Median seconds per frame with skipping.
    pub skip_s: f64,
    /// Fraction of the samples the skipping renders evaluated.
    pub evaluated: f64,
    /// Lowest PSNR between a frame's two foggy renders.
    pub psnr_min: f64,
    /// Largest relative depth difference between a frame's two renders.
    pub depth_rel_max: f64,
    /// Median seconds per fused dehazed frame after the renders.
    pub dehaze_s: f64,
    /// Held-out PSNR (dB) of the fused dehazed frames, the per-pixel ones and the clear
    /// render, against the clear frames.
    pub held_out_db: [f64; 3],
    /// The fused frames' held-out PSNR over the pixels with input depth and without.
    pub fused_near_far: (f64, f64),
    /// The fitted airlight's largest channel error and sigma_p's relative error.
    pub fog_error: (f64, f64),
    /// Views fused per pixel with a surface (mean over frames), and the observation noise the
    /// fusion's noise model took from the renders' residual.
    pub fusion: (f64, f64),
}

/// The benchmark's street: `frames` frames of `width` x `height` in 0.04/m fog.
pub fn street(seed: u64, frames: u32, width: u32, height: u32) -> Scene {
    let fog = FogModel::Homogeneous { sigma_p: 0.04 };
    generate(&SyntheticConfig { width, height, frames, fog, seed, ..Default::default() })
}

/// Every frame rendered both ways, alternating frame by frame (the machine's speed drifts).
///
/// Every frame's renders without and with skipping, and each way's seconds per frame.
type BothWays = (Vec<FrameRender>, Vec<FrameRender>, [Vec<f64>; 2]);

fn renders(session: &mut Session) -> Result<BothWays> {
    let (gpu, scene) = session.parts_mut();
    let (mut full, mut skip, mut times) = (Vec::new(), Vec::new(), [Vec::new(), Vec::new()]);
    for (i, f) in scene.frames.iter().enumerate() {
        for skipping in [false, true] {
            gpu.set_skipping(skipping);
            let t = Instant::now();
            let r = render_frame(gpu, f, i, 1.0)?;
            times[usize::from(skipping)].push(t.elapsed().as_secs_f64());
            if skipping { &mut skip } else { &mut full }.push(r);
        }
    }
    Ok((full, skip, times))
}

/// Fits `scene` with the defaults to each of `budgets` (cumulative seconds) and measures.
pub fn run(ctx: &Arc<Context>, seed: u64, scene: Scene, budgets: &[f64]) -> Result<Vec<Row>> {
    let config = FitConfig { seed, ..FitConfig::default() };
    let mut session = Session::from_scene(ctx, scene, &config, Medium::Auto, BudgetPolicy::Exact)?;
    session.prepare()?;
    let mut rows = Vec::new();
    let mut fitted = 0.0;
    for &budget in budgets {
        session.fit(None, budget - fitted, &mut |_| Control::Continue)?;
        fitted = budget;
        let (e0, a0) = session.gpu().render_samples();
        let (full, skip, [mut full_t, mut skip_t]) = renders(&mut session)?;
        let (e1, a1) = session.gpu().render_samples();
        // The full renders count every sample as evaluated: take them out.
        let all = (a1 - a0) / 2;
        let evaluated = (e1 - e0 - all) as f64 / all.max(1) as f64;
        let mut psnr_min = f64::INFINITY;
        let mut depth_rel_max = 0.0f64;
        for (a, b) in full.iter().zip(&skip) {
            psnr_min = psnr_min.min(psnr(&a.foggy, &b.foggy));
            for (x, y) in a.depth.iter().zip(&b.depth) {
                depth_rel_max = depth_rel_max.max(f64::from((x - y).abs() / x.abs().max(1e-2)));
            }
        }
        let (gpu, scene) = session.parts_mut();
        let targets: Vec<usize> = (0..scene.frames.len()).collect();
        let t = Instant::now();
        let dehazed = fused::dehaze_rendered(gpu, &scene.frames, &skip, &targets)?;
        let dehaze_s = t.elapsed().as_secs_f64() / targets.len().max(1) as f64;
        let views = dehazed.iter().map(|d| d.mean_views).sum::<f64>() / dehazed.len().max(1) as f64;
        let observation = fused::fusion(gpu, None)?.0.noise.observation;
        let (ev, _) = crate::report::evaluate(&mut session)?;
        let db = |q: Option<crate::report::Quality>| q.map_or(f64::NAN, |q| q.psnr);
        let held_out_db = [db(ev.dehazed), db(ev.dehazed_per_pixel), db(ev.clear_render)];
        let fused_near_far = ev
            .near_far
            .iter()
            .find(|n| n.output == "fused")
            .map_or((f64::NAN, f64::NAN), |n| (n.near.unwrap_or(f64::NAN), n.far.unwrap_or(f64::NAN)));
        let fog_error = (ev.airlight_error.unwrap_or(f64::NAN), ev.sigma_p_error.unwrap_or(f64::NAN));
        rows.push(Row {
            seed,
            fit_s: budget,
            steps: session.gpu().steps_done(),
            full_s: median(&mut full_t).unwrap_or(0.0),
            skip_s: median(&mut skip_t).unwrap_or(0.0),
            evaluated,
            psnr_min,
            depth_rel_max,
            dehaze_s,
            held_out_db,
            fused_near_far,
            fog_error,
            fusion: (views, observation),
        });
    }
    Ok(rows)
}

/// The rows as a markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| seed | fit s | steps | s / frame, every sample | s / frame, skipping | speed-up | samples evaluated | foggy PSNR between them (min) | depth difference (max) | s / fused dehazed frame | held out: fused / per pixel / clear render | fused near / far | airlight error | sigma_p error | views fused | observation noise |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {:.0} | {} | {:.3} | {:.3} | {:.2}x | {:.1}% | {:.1} dB | {:.2}% | {:.3} | {:.2} / {:.2} / {:.2} dB | {:.2} / {:.2} dB | {:.4} | {:.1}% | {:.2} | {:.4} |\n",
            r.seed,
            r.fit_s,
            r.steps,
            r.full_s,
            r.skip_s,
            r.full_s / r.skip_s.max(1e-9),
            100.0 * r.evaluated,
            r.psnr_min,
            100.0 * r.depth_rel_max,
            r.dehaze_s,
            r.held_out_db[0],
            r.held_out_db[1],
            r.held_out_db[2],
            r.fused_near_far.0,
            r.fused_near_far.1,
            r.fog_error.0,
            100.0 * r.fog_error.1,
            r.fusion.0,
            r.fusion.1
        ));
    }
    s
}
