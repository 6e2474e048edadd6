//! Speed against error: a fit under a wall-clock budget, paused at regular intervals (pauses
//! not counted) to render the held-out frames and measure everything against ground truth.

use crate::data::Scene;
use crate::error::Result;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use crate::model::{FieldConfig, HashGridConfig, MediumKind};
use crate::report::{evaluate, Evaluation};
use std::sync::Arc;
use std::time::Instant;

/// One evaluation along a fit.
#[derive(Debug, Clone)]
pub struct Point {
    /// Seconds of initialisation and training so far (evaluations excluded).
    pub seconds: f64,
    /// Optimiser steps so far.
    pub steps: u32,
    /// Rays per second over the last interval.
    pub rays_per_s: f64,
    /// Field samples per second over the last interval.
    pub samples_per_s: f64,
    /// Fitted sigma_p.
    pub sigma_p: f64,
    /// Quality against ground truth.
    pub eval: Evaluation,
}

/// A fit's curve.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Scene name.
    pub scene: String,
    /// Configuration name.
    pub config: String,
    /// The medium fitted (after `auto`).
    pub medium: MediumKind,
    /// Device memory of the scene, bytes.
    pub memory_bytes: u64,
    /// Evaluations, the first at step 0.
    pub points: Vec<Point>,
}

/// A named configuration: the fit settings and whether the medium is chosen by `auto`.
#[derive(Debug, Clone, Copy)]
pub struct Named {
    /// Short name for tables and legends.
    pub name: &'static str,
    /// Settings.
    pub config: FitConfig,
    /// `auto` medium.
    pub auto: bool,
}

/// The configurations compared on one scene: `auto` (default capacity), each fixed medium,
/// small and large capacity (auto medium), small's width alone (`narrow`) and its grid alone
/// (`coarse`), display-space compositing, cleared sampling, and
/// the learning rate decayed over `decay_steps` steps instead of the time budget.
pub fn configurations() -> Vec<Named> {
    let base = FitConfig::default();
    let with_medium = |m| FitConfig { field: FieldConfig { medium: m, ..base.field }, ..base };
    let small = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 8, log2_table: 13, max_resolution: 256, ..base.field.grid },
            width: 16,
            ..base.field
        },
        ..base
    };
    let large = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 16, log2_table: 17, max_resolution: 1024, ..base.field.grid },
            width: 64,
            ..base.field
        },
        ..base
    };
    // Each half of `small` alone: the networks' width, the grid.
    let narrow = FitConfig { field: FieldConfig { width: 16, ..base.field }, ..base };
    let coarse = FitConfig { field: FieldConfig { grid: small.field.grid, ..base.field }, ..base };
    let display = FitConfig { color_space: crate::data::color::ColorSpace::Display, ..base };
    let cleared = FitConfig { cleared_sampling: true, ..base };
    let step_lr = FitConfig { lr_schedule: crate::fit::LrSchedule::Steps, ..base };
    vec![
        Named { name: "auto", config: base, auto: true },
        Named { name: "none", config: with_medium(MediumKind::None), auto: false },
        Named { name: "homogeneous", config: with_medium(MediumKind::Homogeneous), auto: false },
        Named { name: "field", config: with_medium(MediumKind::Field), auto: false },
        Named { name: "small", config: small, auto: true },
        Named { name: "large", config: large, auto: true },
        Named { name: "narrow", config: narrow, auto: true },
        Named { name: "coarse", config: coarse, auto: true },
        Named { name: "display", config: display, auto: true },
        Named { name: "cleared", config: cleared, auto: true },
        Named { name: "step-lr", config: step_lr, auto: true },
    ]
}

/// Fits `scene` under `named` for `budget_s` seconds, evaluating every `every_s` seconds.
/// `progress` hears each point as it is measured.
pub fn fit_curve(
    ctx: &Arc<Context>,
    scene: &Scene,
    scene_name: &str,
    named: &Named,
    budget_s: f64,
    every_s: f64,
    progress: &mut dyn FnMut(&Point),
) -> Result<Curve> {
    let start = Instant::now();
    let medium = if named.auto { Medium::Auto } else { Medium::Fixed(named.config.field.medium) };
    // The whole curve is one fit of `budget_s` (its learning rate decays over it), evaluated
    // between calls.
    let config = FitConfig { time_limit_s: budget_s, ..named.config };
    let mut session = Session::from_scene(ctx, scene.clone(), &config, medium, BudgetPolicy::Exact)?;
    session.prepare()?;
    let mut seconds = start.elapsed().as_secs_f64();
    let mut points = Vec::new();
    let mut point = |session: &mut Session, seconds: f64, steps: u32, rate: (f64, f64)| -> Result<()> {
        let (eval, fog) = evaluate(session)?;
        let p = Point { seconds, steps, rays_per_s: rate.0, samples_per_s: rate.1, sigma_p: fog.sigma_p, eval };
        progress(&p);
        points.push(p);
        Ok(())
    };
    point(&mut session, seconds, 0, (0.0, 0.0))?;
    let (rays, samples) = (f64::from(named.config.rays_per_step), f64::from(named.config.samples_per_ray));
    let mut steps = 0;
    while seconds < budget_s - 1e-3 {
        let end = session.fit(None, every_s.min(budget_s - seconds), &mut |_| Control::Continue)?;
        seconds += end.seconds;
        let rate = f64::from(end.last.step - steps) * rays / end.seconds.max(1e-9);
        steps = end.last.step;
        point(&mut session, seconds, steps, (rate, rate * samples))?;
    }
    Ok(Curve {
        scene: scene_name.into(),
        config: named.name.into(),
        medium: session.config().field.medium,
        memory_bytes: session.memory_plan().total_bytes(),
        points,
    })
}

/// First time the curve's dehazed PSNR reaches `target`, if it does.
pub fn seconds_to_reach(curve: &Curve, target: f64) -> Option<f64> {
    curve.points.iter().find(|p| p.eval.dehazed.is_some_and(|q| q.psnr >= target)).map(|p| p.seconds)
}

/// CSV of every point of every curve.
pub fn csv(curves: &[Curve]) -> String {
    let mut s = String::from(
        "scene,config,medium,memory_bytes,seconds,steps,rays_per_s,samples_per_s,foggy_psnr,foggy_ssim,dehazed_psnr,dehazed_ssim,clear_render_psnr,clear_render_ssim,dcp_psnr,dcp_ssim,input_psnr,input_ssim,depth_mae,sigma_p,sigma_p_error,airlight_error\n",
    );
    let q = |q: Option<crate::report::Quality>| q.map_or(",".to_string(), |q| format!("{:.4},{:.4}", q.psnr, q.ssim));
    let o = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.5}"));
    for c in curves {
        for p in &c.points {
            let e = &p.eval;
            s.push_str(&format!(
                "{},{},{:?},{},{:.2},{},{:.0},{:.0},{},{},{},{},{},{},{},{},{}\n",
                c.scene,
                c.config,
                c.medium,
                c.memory_bytes,
                p.seconds,
                p.steps,
                p.rays_per_s,
                p.samples_per_s,
                q(e.foggy),
                q(e.dehazed),
                q(e.clear_render),
                q(e.dcp_baseline),
                q(e.foggy_input),
                o(e.depth_mae),
                p.sigma_p,
                o(e.sigma_p_error),
                o(e.airlight_error)
            ));
        }
    }
    s
}

/// Markdown table of each curve's last point, with the time to reach `reference`'s final
/// dehazed PSNR when a reference curve is given.
pub fn markdown(curves: &[Curve], reference: Option<&Curve>) -> String {
    let mut s = String::from(
        "| scene | config | medium | MiB | s | steps | rays/s | foggy re-render | dehazed | clear render | DCP | input | depth MAE m | sigma_p err | airlight err | s to reach ref |\n|---|---|---|---:|---:|---:|---:|---|---|---|---|---|---:|---:|---:|---:|\n",
    );
    let q = |q: Option<crate::report::Quality>| q.map_or("n/a".into(), |q| format!("{:.2} / {:.3}", q.psnr, q.ssim));
    let target = reference.and_then(|r| r.points.last()).and_then(|p| p.eval.dehazed).map(|q| q.psnr);
    for c in curves {
        let Some(p) = c.points.last() else { continue };
        let e = &p.eval;
        let reach = target.and_then(|t| seconds_to_reach(c, t)).map_or("-".into(), |t| format!("{t:.0}"));
        s.push_str(&format!(
            "| {} | {} | {:?} | {:.1} | {:.0} | {} | {:.0} | {} | {} | {} | {} | {} | {:.2} | {} | {} | {} |\n",
            c.scene,
            c.config,
            c.medium,
            c.memory_bytes as f64 / 1048576.0,
            p.seconds,
            p.steps,
            p.rays_per_s,
            q(e.foggy),
            q(e.dehazed),
            q(e.clear_render),
            q(e.dcp_baseline),
            q(e.foggy_input),
            e.depth_mae.unwrap_or(f64::NAN),
            e.sigma_p_error.map_or("n/a".into(), |v| format!("{:.1}%", 100.0 * v)),
            e.airlight_error.map_or("n/a".into(), |v| format!("{v:.3}")),
            reach
        ));
    }
    s
}

/// A plot of `metric` (a point's value) against seconds, one series per curve.
pub fn plot(curves: &[Curve], title: &str, y_label: &str, metric: fn(&Point) -> Option<f64>) -> crate::plot::LinePlot {
    crate::plot::LinePlot {
        title: title.into(),
        x_label: "seconds".into(),
        y_label: y_label.into(),
        series: curves
            .iter()
            .map(|c| crate::plot::Series {
                name: if curves.iter().all(|d| d.scene == c.scene) { c.config.clone() } else { c.scene.clone() },
                points: c.points.iter().filter_map(|p| metric(p).map(|v| (p.seconds, v))).collect(),
            })
            .collect(),
    }
}
