//! Fitting configuration: every knob with its unit and default in one typed struct.

use crate::data::color::ColorSpace;
use crate::model::FieldConfig;
use crate::network::AdamConfig;
use crate::reference::render::LossConfig;
use serde::{Deserialize, Serialize};

/// How to fit a scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// The field (grid, MLPs, medium model).
    pub field: FieldConfig,
    /// Rays per step (a multiple of 64). Default 1024.
    pub rays_per_step: u32,
    /// Samples per ray. Default 48.
    pub samples_per_ray: u32,
    /// Steps to run. Default 600.
    pub steps: u32,
    /// Stop after this many seconds of fitting (0: no limit). Default 0.
    pub time_limit_s: f64,
    /// Steps recorded into one submit (the loss is read back after each submit). Default 10.
    pub steps_per_submit: u32,
    /// Optimiser.
    pub adam: AdamConfig,
    /// Factor on the learning rate of the medium's parameters (sigma_p, airlight, the `field`
    /// medium's grid), which every ray sees, against the field's, which few rays see each.
    /// Default None: [`AUTO_MEDIUM_LR_SCALE`] for the homogeneous medium of frames with
    /// measured depth, 1 otherwise ([`FitConfig::medium_lr_scale_for`]).
    pub medium_lr_scale: Option<f32>,
    /// Loss weights.
    pub loss: LossConfig,
    /// Composite in linear radiance (default) or on encoded values.
    pub color_space: ColorSpace,
    /// Seed of initialisation and pixel choice. Default 1.
    pub seed: u64,
    /// Device memory budget in bytes. Default 512 MiB.
    pub memory_budget: u64,
    /// Initial sigma_p (1/unit) instead of the one estimated from the data; for scenes whose
    /// depth is unreliable, and for experiments. Default none.
    pub sigma_p_init: Option<f64>,
    /// Cleared sampling (ScatterNeRF Sec. 3.4): samples placed by an occupancy grid of the
    /// clear-scene density (reference::sampling); off: uniform in contracted distance.
    /// Default off: on the built-in street (everything within 20 m, 48 samples per ray) it
    /// measured no better than uniform sampling (`bench ablation`, README).
    pub cleared_sampling: bool,
    /// Occupancy grid cells per axis, 4 to 128 (updated a batch of cells at a time).
    /// Default 32.
    pub occupancy_grid: u32,
    /// Steps before the occupancy grid is first filled (the sampler is uniform until then).
    /// Default 100.
    pub occupancy_warmup: u32,
    /// Sum the grid gradients in 64-bit fixed point instead of float atomics, so that the same
    /// seed, input and device give the same bits in every run (the MLPs' gradients are summed
    /// in a fixed order always). Costs 8 bytes of device memory per parameter and an extra
    /// pass per step; needs `shaderBufferInt64Atomics`. Default off.
    #[serde(default)]
    pub deterministic: bool,
    /// Training steps after which a frame's rendered surfaces are too old for the fusion: a
    /// dehaze re-renders the frames whose surfaces are older (and those never rendered since
    /// the parameters were set), not every frame after every fit. 0: every surface is rendered
    /// again after any step. The dehazed frame's own clear render is always current. Default
    /// 50: in `bench stream` (a 10-frame ring, 10 steps per new frame) it cut a dehaze from
    /// 4.1-5.7 s to 0.4-2.2 s (median 4.68 to 0.97 s), each frame within -0.11..+0.06 dB of
    /// its dehaze at age 0 (docs/bench/stream_surface_age.md).
    pub surface_max_age: u32,
    /// What the learning rate's decay (`adam.lr` to `adam.lr_final`) runs over. Default
    /// [`LrSchedule::Budget`].
    pub lr_schedule: LrSchedule,
}

/// What the learning rate's decay runs over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// The fit's time budget where it has one (`time_limit_s`, over the session's calls, or
    /// else the fit call's): `adam.lr` for its first
    /// [`BUDGET_HOLD`](crate::fit::gpu_scene::BUDGET_HOLD), then the decay, reaching
    /// `lr_final` at the budget's end (or at the fit's step budget where that ends first);
    /// each submit's steps planned from the seconds per step measured so far. Without a time
    /// budget, `adam.decay_steps` steps. The rate never rises: a later call continues from
    /// where an earlier one left it.
    #[default]
    Budget,
    /// `adam.decay_steps` steps always (a timed fit ends wherever the decay has reached).
    Steps,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            field: FieldConfig::default(),
            rays_per_step: 1024,
            samples_per_ray: 48,
            steps: 600,
            time_limit_s: 0.0,
            steps_per_submit: 10,
            adam: AdamConfig { lr: 1e-2, lr_final: 1e-3, decay_steps: 600, ..AdamConfig::default() },
            medium_lr_scale: None,
            loss: LossConfig::default(),
            color_space: ColorSpace::Linear,
            seed: 1,
            memory_budget: 512 << 20,
            sigma_p_init: None,
            cleared_sampling: false,
            occupancy_grid: 32,
            occupancy_warmup: 100,
            deterministic: false,
            surface_max_age: 50,
            lr_schedule: LrSchedule::Budget,
        }
    }
}

/// The automatic medium learning-rate factor of a homogeneous fog on frames with measured
/// depth. Every ray sees the global sigma_p, so Adam moves it at its full normalised step along
/// a direction the photometric loss barely constrains, and it drifted from the multi-view
/// measurement it started from (demo, 600 steps: 9.2% off; `bench dehaze` at 60 s: 8-15%). At
/// 0.1: 0.3-1.8% off in five homogeneous cells with depth, dehazed -0.02..+0.17 dB
/// (`docs/bench/medium_lr_2026-12-24.md`). Not for the `field` medium (its grid learns slower
/// too: ground fog lost 0.4-1.5 dB dehazed) nor without depth (the fog starts from a haze
/// reading and must move: 15-16% off against 2-14%).
pub const AUTO_MEDIUM_LR_SCALE: f32 = 0.1;

impl FitConfig {
    /// The medium learning-rate factor of `medium` for frames with (`measured_depth`) or
    /// without measured depth: `medium_lr_scale` where set, else the automatic choice.
    pub fn medium_lr_scale_for(&self, medium: crate::model::MediumKind, measured_depth: bool) -> f32 {
        self.medium_lr_scale.unwrap_or(match medium {
            crate::model::MediumKind::Homogeneous if measured_depth => AUTO_MEDIUM_LR_SCALE,
            _ => 1.0,
        })
    }

    /// Occupancy grid cells per axis actually used: 0 without cleared sampling; else
    /// `occupancy_grid` (its update evaluates the cells through the batch's buffers, a batch of
    /// cells at a time).
    pub fn occupancy_res(&self) -> u32 {
        if self.cleared_sampling {
            self.occupancy_grid
        } else {
            0
        }
    }

    /// Rejects settings that cannot run, naming the field.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::Error::Config(m));
        if self.rays_per_step == 0 || self.rays_per_step % 64 != 0 {
            return bad(format!("rays_per_step {} must be a positive multiple of 64", self.rays_per_step));
        }
        if !(2..=256).contains(&self.samples_per_ray) {
            return bad(format!("samples_per_ray {} not in 2..=256", self.samples_per_ray));
        }
        if self.steps_per_submit == 0 || self.steps_per_submit > 100 {
            return bad(format!("steps_per_submit {} not in 1..=100", self.steps_per_submit));
        }
        if self.time_limit_s.is_nan() || self.time_limit_s < 0.0 {
            return bad("time_limit_s must be >= 0".into());
        }
        if !(4..=128).contains(&self.occupancy_grid) {
            return bad(format!("occupancy_grid {} not in 4..=128", self.occupancy_grid));
        }
        if let Some(s) = self.medium_lr_scale.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return bad(format!("medium_lr_scale {s} must be > 0"));
        }
        if let Some(s) = self.sigma_p_init {
            if !(s.is_finite() && s > 0.0) {
                return bad(format!("sigma_p_init {s} must be > 0"));
            }
        }
        self.loss.validate()?;
        self.adam.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::{FitConfig, AUTO_MEDIUM_LR_SCALE};
    use crate::model::MediumKind;

    #[test]
    fn the_medium_learning_rate_is_slowed_only_for_a_homogeneous_fog_on_measured_depth() {
        let auto = FitConfig::default();
        assert_eq!(auto.medium_lr_scale_for(MediumKind::Homogeneous, true), AUTO_MEDIUM_LR_SCALE);
        assert_eq!(auto.medium_lr_scale_for(MediumKind::Homogeneous, false), 1.0);
        assert_eq!(auto.medium_lr_scale_for(MediumKind::Field, true), 1.0);
        let set = FitConfig { medium_lr_scale: Some(0.5), ..auto };
        assert_eq!(set.medium_lr_scale_for(MediumKind::Homogeneous, true), 0.5);
        assert_eq!(set.medium_lr_scale_for(MediumKind::Field, false), 0.5);
        assert!(FitConfig { medium_lr_scale: Some(0.0), ..auto }.validate().is_err());
        assert!(FitConfig { medium_lr_scale: Some(f32::NAN), ..auto }.validate().is_err());
        // A configuration of before (a number) still reads.
        let old: FitConfig = serde_json::from_str(r#"{"medium_lr_scale": 1.0}"#).unwrap();
        assert_eq!(old.medium_lr_scale, Some(1.0));
    }
}
