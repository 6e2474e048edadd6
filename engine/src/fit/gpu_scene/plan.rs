//! The buffer plan of a scene: where the scene sits for the sampler, how many frames and pixels
//! the buffers hold, every buffer sized from them and the config, and the one rule that shrinks
//! a default capacity to a memory budget.

use super::{GpuScene, F32};
use crate::data::scene::Scene;
use crate::error::{Error, Result};
use crate::fit::config::FitConfig;
use crate::gpu::{BufferId, BufferKind, MemoryPlan};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::kernels::render_loss::{RAY_GRAD, RAY_IN, RAY_OUT, SAMPLE_GRAD, SAMPLE_IN};
use crate::kernels::{
    self, dehaze_fused, field_head_backward, fixed_to_float, optim_schedule, render_scatter, render_skip,
    render_surface, sample_rays,
};
use crate::model::FieldLayout;
use crate::network::{AdamBuffers, Mlp, MlpIds};

pub use crate::data::scene::Normalization;

/// How many frames and pixels a scene's buffers hold: the fixed size a scene is created with.
/// One camera slot more than `frames` is reserved for rendering new poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Frames.
    pub frames: u32,
    /// Pixels of all frames together.
    pub pixels: u64,
    /// Largest width and height of one frame (and of a rendered new camera).
    pub max_size: (u32, u32),
    /// Cameras to render and nothing to fit (a loaded scene): no gradient, optimiser or
    /// training buffers, no training program, and no frame pixels (one frame's worth of
    /// sampler and surface room serves every camera in turn).
    pub render_only: bool,
}

impl Capacity {
    /// Exactly what `scene` needs.
    pub fn of(scene: &Scene) -> Capacity {
        let w = scene.frames.iter().map(|f| f.image.width).max().unwrap_or(1);
        let h = scene.frames.iter().map(|f| f.image.height).max().unwrap_or(1);
        Capacity {
            frames: scene.frames.len() as u32,
            pixels: scene.pixel_count(),
            max_size: (w, h),
            render_only: false,
        }
    }

    /// `frames` frames of at most `width` x `height` pixels.
    pub fn frames_of(frames: u32, width: u32, height: u32) -> Capacity {
        Capacity {
            frames,
            pixels: u64::from(frames) * u64::from(width) * u64::from(height),
            max_size: (width, height),
            render_only: false,
        }
    }
}

/// The id of every buffer of a scene, as [`GpuScene::plan_with_ids`] declares them.
pub(super) struct Ids {
    pub(super) cameras: BufferId,
    pub(super) pixels: BufferId,
    pub(super) depth: BufferId,
    pub(super) train_frames: BufferId,
    pub(super) scene_constants: BufferId,
    pub(super) samples: BufferId,
    pub(super) rays: BufferId,
    pub(super) positions: BufferId,
    pub(super) dirs: BufferId,
    pub(super) sample_grads: BufferId,
    pub(super) ray_out: BufferId,
    pub(super) ray_grads: BufferId,
    pub(super) levels: BufferId,
    pub(super) params: BufferId,
    pub(super) grads: BufferId,
    pub(super) grads_fixed: BufferId,
    pub(super) adam_m: BufferId,
    pub(super) adam_v: BufferId,
    pub(super) norm_partials: BufferId,
    pub(super) state: BufferId,
    pub(super) head_partials: BufferId,
    pub(super) render_params: BufferId,
    pub(super) surfaces: BufferId,
    pub(super) target: BufferId,
    pub(super) dehaze_params: BufferId,
    pub(super) occupancy: BufferId,
    pub(super) skip: SkipIds,
    pub(super) staging: BufferId,
    pub(super) density: MlpIds,
    pub(super) color: MlpIds,
}

/// The buffers of a render's empty-space skipping ([`super::skip`]).
pub(super) struct SkipIds {
    /// The render grid: max sigma_c over probes per cell.
    pub(super) grid: BufferId,
    /// Row per sample of the batch, or none.
    pub(super) slot_row: BufferId,
    /// Raw density per sample.
    pub(super) slot_raw: BufferId,
    /// Clear colour per sample.
    pub(super) slot_rgb: BufferId,
    /// Clear optical depth per ray.
    pub(super) tau: BufferId,
    /// Contracted position per row.
    pub(super) row_pos: BufferId,
    /// Ray direction per row.
    pub(super) row_dir: BufferId,
    /// Rows counter and indirect dispatch commands.
    pub(super) counter: BufferId,
}

impl GpuScene {
    /// Plans every buffer for `scene` under `config` (no allocation).
    pub fn plan(scene: &Scene, config: &FitConfig) -> Result<(MemoryPlan, FieldLayout)> {
        Self::plan_capacity(Capacity::of(scene), config)
    }

    /// The configuration with the capacity reduced until a scene of `cap` fits the memory
    /// budget: the hash table halves (down to 2^12 entries per level), then the batch halves
    /// (down to 256 rays). Returns it with what was changed (empty when it fitted as asked),
    /// or the over-budget error of the smallest one tried.
    pub fn fit_to_budget(cap: Capacity, config: &FitConfig) -> Result<(FitConfig, Vec<String>)> {
        let mut c = *config;
        let mut changes = Vec::new();
        loop {
            let (plan, _) = Self::plan_capacity(cap, &c)?;
            let needed = plan.total_bytes();
            if needed <= c.memory_budget {
                return Ok((c, changes));
            }
            if c.field.grid.log2_table > 12 {
                c.field.grid.log2_table -= 1;
                changes.push(format!("hash table 2^{} entries per level", c.field.grid.log2_table));
            } else if c.rays_per_step >= 512 {
                c.rays_per_step = (c.rays_per_step / 2).div_ceil(64) * 64;
                changes.push(format!("{} rays per step", c.rays_per_step));
            } else {
                return Err(Error::OverBudget {
                    needed,
                    budget: c.memory_budget,
                    largest: format!("even at the smallest capacity tried ({})", changes.join(", ")),
                });
            }
        }
    }

    /// Plans every buffer for a scene of `cap` under `config` (no allocation).
    pub fn plan_capacity(cap: Capacity, config: &FitConfig) -> Result<(MemoryPlan, FieldLayout)> {
        Self::plan_with_ids(cap, config).map(|(plan, layout, _)| (plan, layout))
    }

    /// [`GpuScene::plan_capacity`] with the id of every buffer, as the arena made from the plan
    /// will hold them (no lookup by name).
    pub(super) fn plan_with_ids(cap: Capacity, config: &FitConfig) -> Result<(MemoryPlan, FieldLayout, Ids)> {
        config.validate()?;
        if cap.frames == 0 || cap.pixels == 0 {
            return Err(Error::Config("a scene needs room for at least one frame of one pixel".into()));
        }
        let layout = config.field.layout()?;
        let (r, s) = (u64::from(config.rays_per_step), u64::from(config.samples_per_ray));
        let n = r * s;
        let frames = u64::from(cap.frames);
        let max_pixels = u64::from(cap.max_size.0) * u64::from(cap.max_size.1);
        // A render-only scene renders one camera at a time, each from pixel 0
        // (`GpuScene::slot_first`), and trains nothing: its training buffers are placeholders.
        let pixels = if cap.render_only { max_pixels } else { cap.pixels };
        let train = |bytes: u64| if cap.render_only { 256 } else { bytes };
        let p = u64::from(layout.param_floats) * F32;
        let cells = u64::from(config.occupancy_res()).pow(3).max(1);
        let head_partials = u64::from(kernels::groups_for(n as u32, field_head_backward::WG))
            * u64::from(field_head_backward::PARTIAL_FLOATS)
            * F32;
        let readback = r * RAY_OUT as u64 * F32 + optim_schedule::STATE_BYTES;
        // Readback, then (256-aligned) the render parameters, the new camera's words, the
        // learning-rate schedule, the dehaze parameters and the scene constants
        // (render::staging_layout).
        let staging = (readback.div_ceil(256) * 256
            + 3 * 256
            + dehaze_fused::PARAMS_BYTES.div_ceil(256) * 256
            + sample_rays::SCENE_CONSTANTS_BYTES)
            .max(4 << 20);
        let mlp = |plan: &mut MemoryPlan, name: &str, l: &crate::model::MlpLayout| match cap.render_only {
            true => Mlp::plan_inference(plan, name, l, n as u32),
            false => Mlp::plan(plan, name, l, n as u32, GradReduce::Partials),
        };
        let mut plan = MemoryPlan::new();
        let mut add = |name: &str, size: u64, kind: BufferKind| plan.add(name, size, kind);
        use BufferKind::{Staging, Storage, StorageUniform};
        let ids = Ids {
            cameras: add("data.cameras", (frames + 1) * sample_rays::CAM as u64 * F32, Storage)?,
            pixels: add("data.pixels", pixels * 4, Storage)?,
            depth: add("data.depth", pixels * F32, Storage)?,
            train_frames: add("data.train_frames", (frames + 1) * 4, Storage)?,
            scene_constants: add("data.scene_constants", sample_rays::SCENE_CONSTANTS_BYTES, Storage)?,
            samples: add("batch.samples", n * SAMPLE_IN as u64 * F32, Storage)?,
            rays: add("batch.rays", r * RAY_IN as u64 * F32, Storage)?,
            positions: add("batch.positions", n * 3 * F32, Storage)?,
            dirs: add("batch.dirs", r * 4 * F32, Storage)?,
            sample_grads: add("batch.sample_grads", n * SAMPLE_GRAD as u64 * F32, Storage)?,
            ray_out: add("batch.ray_out", r * RAY_OUT as u64 * F32, Storage)?,
            ray_grads: add("batch.ray_grads", r * RAY_GRAD as u64 * F32, Storage)?,
            render_params: add("batch.render_params", sample_rays::RENDER_PARAMS_BYTES, Storage)?,
            surfaces: add("dehaze.surfaces", pixels * render_surface::SURFACE as u64 * F32, Storage)?,
            target: add("dehaze.target", max_pixels * render_surface::TARGET as u64 * F32, Storage)?,
            dehaze_params: add("dehaze.params", dehaze_fused::PARAMS_BYTES, Storage)?,
            // Without cleared sampling the sampler still binds the grid: one cell, never read.
            occupancy: add("field.occupancy", cells * F32, Storage)?,
            skip: SkipIds {
                grid: add("render.grid", u64::from(super::skip::grid_res(config)).pow(3) * F32, Storage)?,
                slot_row: add("render.slot_row", n * 4, Storage)?,
                slot_raw: add("render.slot_raw", n * F32, Storage)?,
                slot_rgb: add("render.slot_rgb", n * u64::from(render_scatter::RGB_STRIDE) * F32, Storage)?,
                tau: add("render.tau", r * F32, Storage)?,
                row_pos: add("render.row_pos", n * 3 * F32, Storage)?,
                row_dir: add("render.row_dir", n * 4 * F32, Storage)?,
                counter: add("render.counter", render_skip::COUNTER_BYTES, Storage)?,
            },
            levels: add("field.grid_levels", layout.levels.len() as u64 * 16, Storage)?,
            params: add("field.params", p, StorageUniform)?,
            grads: add("field.grads", train(p), Storage)?,
            // The deterministic mode's fixed-point sums and poison flag (else never bound).
            grads_fixed: add(
                "field.grads_fixed",
                if config.deterministic && !cap.render_only {
                    (u64::from(layout.param_floats) + 1) * fixed_to_float::ELEMENT_BYTES
                } else {
                    8
                },
                Storage,
            )?,
            adam_m: add("field.adam_m", train(p), Storage)?,
            adam_v: add("field.adam_v", train(p), Storage)?,
            norm_partials: add("optim.norm_partials", train(AdamBuffers::NORM_PARTIALS_BYTES), Storage)?,
            state: add("optim.state", optim_schedule::STATE_BUFFER_BYTES, Storage)?,
            head_partials: add("field.head_partials", train(head_partials), Storage)?,
            density: mlp(&mut plan, "density", &layout.density)?,
            color: mlp(&mut plan, "color", &layout.color)?,
            staging: plan.add("staging", staging, Staging)?,
        };
        Ok((plan, layout, ids))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_shrinks_to_the_budget_or_says_it_cannot() {
        let cap = Capacity::frames_of(12, 128, 80);
        let config = FitConfig::default();
        let (same, none) = GpuScene::fit_to_budget(cap, &config).unwrap();
        assert!(none.is_empty() && same == config, "the default fits 512 MiB as asked");
        let small = FitConfig { memory_budget: 40 << 20, ..config };
        let (c, changes) = GpuScene::fit_to_budget(cap, &small).unwrap();
        let (plan, _) = GpuScene::plan_capacity(cap, &c).unwrap();
        assert!(plan.total_bytes() <= 40 << 20 && !changes.is_empty(), "{changes:?}");
        assert!(c.field.grid.log2_table < config.field.grid.log2_table || c.rays_per_step < config.rays_per_step);
        let tiny = FitConfig { memory_budget: 1 << 20, ..config };
        let e = GpuScene::fit_to_budget(cap, &tiny).unwrap_err().to_string();
        assert!(e.contains("smallest capacity"), "{e}");
    }
}
