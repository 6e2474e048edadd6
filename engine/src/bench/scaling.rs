//! How cost grows: milliseconds per training step and device memory as the frame count, the
//! resolution and the fog density grow. The sampler places a fixed number of samples per ray,
//! so the fog density must not change the cost: the table shows it. The deterministic mode's
//! cost (fixed-point grid gradients) is one more row.

use crate::data::synthetic::{generate, FogModel, SyntheticConfig};
use crate::error::Result;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use std::sync::Arc;

/// One measured variant.
#[derive(Debug, Clone)]
pub struct Row {
    /// What varies.
    pub variant: String,
    /// Frames.
    pub frames: u32,
    /// Width x height.
    pub size: (u32, u32),
    /// Fog extinction.
    pub sigma_p: f64,
    /// Median-free mean ms per step over the timed steps.
    pub ms_per_step: f64,
    /// Field samples per step.
    pub samples_per_step: u64,
    /// Device memory, bytes.
    pub memory_bytes: u64,
}

/// GPU time of one kernel over a training submit.
#[derive(Debug, Clone)]
pub struct KernelRow {
    /// Kernel label.
    pub kernel: String,
    /// Dispatches per submit.
    pub dispatches: u32,
    /// Milliseconds per training step.
    pub ms_per_step: f64,
    /// Field samples per second it would sustain alone.
    pub samples_per_s: f64,
}

/// Times `steps` training steps (after one warm-up submit) for each variant; with the
/// per-kernel GPU time of the last submit of the first 12-frame variant.
pub fn run(ctx: &Arc<Context>, base: &FitConfig, steps: u32) -> Result<(Vec<Row>, Vec<KernelRow>)> {
    let variants: [(&str, u32, (u32, u32), f64); 8] = [
        ("frames", 6, (128, 80), 0.04),
        ("frames", 12, (128, 80), 0.04),
        ("frames", 24, (128, 80), 0.04),
        ("resolution", 12, (64, 40), 0.04),
        ("resolution", 12, (256, 160), 0.04),
        ("fog density", 12, (128, 80), 0.0),
        ("fog density", 12, (128, 80), 0.25),
        ("deterministic", 12, (128, 80), 0.04),
    ];
    let mut rows = Vec::new();
    let mut kernels = Vec::new();
    for (variant, frames, (w, h), sigma) in variants {
        let fog = if sigma > 0.0 { FogModel::Homogeneous { sigma_p: sigma } } else { FogModel::None };
        let scene = generate(&SyntheticConfig { width: w, height: h, frames, fog, ..Default::default() });
        let fixed = Medium::Fixed(base.field.medium);
        let config = FitConfig { deterministic: variant == "deterministic", ..*base };
        let mut session = Session::from_scene(ctx, scene, &config, fixed, BudgetPolicy::Exact)?;
        let warm = base.steps_per_submit;
        session.fit(Some(warm), 0.0, &mut |_| Control::Continue)?;
        let end = session.fit(Some(steps), 0.0, &mut |_| Control::Continue)?;
        let gpu = session.gpu();
        let samples = f64::from(base.rays_per_step) * f64::from(base.samples_per_ray);
        if kernels.is_empty() && frames == 12 {
            let per = f64::from(base.steps_per_submit);
            kernels = gpu
                .training_timings()
                .iter()
                .map(|t| KernelRow {
                    kernel: t.label.to_string(),
                    dispatches: t.dispatches,
                    ms_per_step: t.ms / per,
                    samples_per_s: samples * per / (t.ms / 1e3).max(1e-9),
                })
                .collect();
        }
        rows.push(Row {
            variant: variant.into(),
            frames,
            size: (w, h),
            sigma_p: sigma,
            ms_per_step: 1e3 * end.seconds / f64::from((end.last.step - warm).max(1)),
            samples_per_step: u64::from(base.rays_per_step) * u64::from(base.samples_per_ray),
            memory_bytes: gpu.arena.plan().total_bytes(),
        });
    }
    Ok((rows, kernels))
}

/// The per-kernel rows as a markdown table.
pub fn kernel_markdown(rows: &[KernelRow]) -> String {
    let total: f64 = rows.iter().map(|r| r.ms_per_step).sum();
    let mut s = String::from(
        "| kernel | dispatches / submit | ms / step | share | samples/s alone |\n|---|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.2} | {:.1}% | {:.2e} |\n",
            r.kernel,
            r.dispatches,
            r.ms_per_step,
            100.0 * r.ms_per_step / total.max(1e-12),
            r.samples_per_s
        ));
    }
    s
}

/// The rows as a markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| varies | frames | size | sigma_p | ms / step | samples / step | device MiB |\n|---|---:|---|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {}x{} | {} | {:.1} | {} | {:.1} |\n",
            r.variant,
            r.frames,
            r.size.0,
            r.size.1,
            r.sigma_p,
            r.ms_per_step,
            r.samples_per_step,
            r.memory_bytes as f64 / 1048576.0
        ));
    }
    s
}
