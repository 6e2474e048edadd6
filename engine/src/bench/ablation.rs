//! The paper's ablation (Tab. 3) in our terms, on one scene, each row with its time: the
//! unprocessed input, the single-image dark-channel prior, a plain NeRF (no medium), that NeRF
//! with a global Koschmieder fog removed from its renders, and ScatterNeRF (the fitted clear
//! scene alone, and the frames dehazed through the fitted fog), without and with cleared
//! (occupancy-guided) sampling.

use super::curves::{fit_curve, Named};
use crate::data::camera::ray;
use crate::data::Scene;
use crate::error::Result;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use crate::model::MediumKind;
use crate::render::codec;
use crate::report::{quality, Quality};
use std::sync::Arc;
use std::time::Instant;

/// One row.
#[derive(Debug, Clone)]
pub struct Row {
    /// Method.
    pub method: String,
    /// Seconds it took (fit and dehazing of the evaluated frames).
    pub seconds: f64,
    /// Dehazed held-out frames against the clear ground truth.
    pub quality: Option<Quality>,
}

/// Runs the ablation on `scene`, each fit for `budget_s` seconds.
pub fn run(ctx: &Arc<Context>, scene: &Scene, base: &FitConfig, budget_s: f64) -> Result<Vec<Row>> {
    let test: Vec<usize> =
        (0..scene.frames.len()).filter(|&i| scene.frames[i].split == crate::data::Split::Test).collect();
    let clear = |i: usize| scene.frames[i].clear.as_ref();
    let mut rows = Vec::new();
    let input: Vec<_> =
        test.iter().filter_map(|&i| clear(i).map(|c| (scene.frames[i].image.clone(), c.clone()))).collect();
    rows.push(Row { method: "foggy input".into(), seconds: 0.0, quality: quality(&input) });
    let t = Instant::now();
    let dcp: Vec<_> = test
        .iter()
        .filter_map(|&i| clear(i).map(|c| (crate::dehaze::dehaze(&scene.frames[i].image).image, c.clone())))
        .collect();
    rows.push(Row {
        method: "dark channel prior (single image)".into(),
        seconds: t.elapsed().as_secs_f64(),
        quality: quality(&dcp),
    });

    // Plain NeRF: no medium; the fog is baked into its colours.
    let mut config = *base;
    config.field.medium = MediumKind::None;
    let t = Instant::now();
    let fixed = Medium::Fixed(MediumKind::None);
    let mut session = Session::from_scene(ctx, scene.clone(), &config, fixed, BudgetPolicy::Exact)?;
    let end = session.fit(None, budget_s, &mut |_| Control::Continue)?;
    let init = session.outcome(end)?;
    let fit_s = t.elapsed().as_secs_f64();
    let (dec, enc) = codec(config.color_space);
    let a = init.airlight_prior.map(dec);
    let (mut nerf, mut kosch) = (Vec::new(), Vec::new());
    let t = Instant::now();
    for &i in &test {
        let Some(c) = clear(i) else { continue };
        let f = &scene.frames[i];
        let r = session.render_frame(i, 1.0)?;
        // NeRF + Koschmieder: the global fog of the data (multi-view sigma_p, DCP airlight)
        // removed along the NeRF's depth: J = (I - A (1 - T)) / T, T = exp(-sigma_p distance).
        let mut j = r.clear.clone();
        for p in 0..r.depth.len() {
            let (x, y) = ((p as u32 % f.image.width) as f64 + 0.5, (p as u32 / f.image.width) as f64 + 0.5);
            let dist = f64::from(r.depth[p]) * ray(&f.intrinsics, &f.pose, x, y).z_to_distance;
            let tr = (-init.sigma_init * dist).exp().max(1e-3);
            for ch in 0..3 {
                let v = dec(f64::from(r.clear.data[p * 3 + ch]));
                j.data[p * 3 + ch] = enc(((v - a[ch] * (1.0 - tr)) / tr).clamp(0.0, 1.0)) as f32;
            }
        }
        nerf.push((r.clear, c.clone()));
        kosch.push((j, c.clone()));
    }
    let render_s = t.elapsed().as_secs_f64();
    rows.push(Row {
        method: "NeRF (no medium): its render".into(),
        seconds: fit_s + render_s,
        quality: quality(&nerf),
    });
    rows.push(Row {
        method: "NeRF + Koschmieder (global fog removed from the NeRF render)".into(),
        seconds: fit_s + render_s,
        quality: quality(&kosch),
    });
    drop(session);

    for cleared in [false, true] {
        let config = FitConfig { cleared_sampling: cleared, ..*base };
        let named = Named { name: "scatternerf", config, auto: true };
        let t = Instant::now();
        let curve = fit_curve(ctx, scene, "ablation", &named, budget_s, budget_s, &mut |_| {})?;
        let s = t.elapsed().as_secs_f64();
        let last = curve.points.last().map(|p| p.eval.clone()).unwrap_or_default();
        let which = if cleared { "with cleared sampling" } else { "without cleared sampling (uniform)" };
        rows.push(Row {
            method: format!("ScatterNeRF {which}: clear scene rendered alone"),
            seconds: s,
            quality: last.clear_render,
        });
        rows.push(Row {
            method: format!("ScatterNeRF {which}: frames dehazed through the fitted fog"),
            seconds: s,
            quality: last.dehazed,
        });
    }
    Ok(rows)
}

/// The rows as a markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from("| method | seconds | dehazed PSNR | dehazed SSIM |\n|---|---:|---:|---:|\n");
    for r in rows {
        let (p, q) =
            r.quality.map_or(("n/a".into(), "n/a".into()), |q| (format!("{:.2}", q.psnr), format!("{:.3}", q.ssim)));
        s.push_str(&format!("| {} | {:.1} | {p} | {q} |\n", r.method, r.seconds));
    }
    s
}
