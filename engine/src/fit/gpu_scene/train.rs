//! The training programs: a submit of `steps_per_submit` steps (and a one-step one for a
//! budget's remainder), each an occupancy update, then per step the sampler, the field forward,
//! render_loss and every backward pass and AdamW, then the readback of the last batch's ray
//! outputs and the optimiser state through mapped memory.

use super::{GpuScene, MediumPrograms};
use crate::error::{Error, Result};
use crate::gpu::{Program, Recorder};
use crate::kernels::render_loss::{RayOut, RAY_OUT};
use crate::kernels::{self, fixed_to_float, optim_schedule, PushConstants};
use crate::network::LrTail;

impl GpuScene {
    /// The field forward, medium model `m`'s head and the compositing of a batch; `fog_scale`
    /// None takes the fog scale from the render parameters (one render program serves every
    /// scale).
    pub(super) fn record_forward(&self, rec: &mut Recorder<'_>, m: usize, fog_scale: Option<f32>) -> Result<()> {
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let k = &self.kernels;
        k.field.record_forward(rec, &k.media.models[m].layout, r * s)?;
        k.media.record_head(rec, m, r * s, fog_scale)?;
        k.compositor.record_composite(rec, r, &self.config.loss)
    }

    fn record_step(&self, rec: &mut Recorder<'_>, m: usize) -> Result<()> {
        let layout = &self.kernels.media.models[m].layout;
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let k = &self.kernels;
        k.compositor.record_train_batch(rec, r, self.config.seed as u32)?;
        self.record_forward(rec, m, Some(1.0))?;
        k.media.record_backward(rec, m, r * s)?;
        k.field.record_backward(rec, layout, r * s)?;
        if let Some(convert) = &k.fixed_to_float {
            let count = layout.param_floats;
            rec.dispatch(
                convert,
                fixed_to_float::Push { count }.bytes(),
                [kernels::groups_for(count, fixed_to_float::WG), 1, 1],
            )?;
            let flag = self.arena.slice(self.ids.grads_fixed);
            rec.fill(
                flag.sub(flag.range - fixed_to_float::ELEMENT_BYTES, fixed_to_float::ELEMENT_BYTES),
                0,
                "poison_flag",
            )?;
        }
        self.adam.as_ref().ok_or_else(|| Error::State("a render-only scene does not train".into()))?.record_step_of(
            rec,
            layout.param_floats,
            LrTail { first: layout.medium_offset, scale: self.medium_lr_scale(m) },
        )
    }

    /// The learning-rate factor of the medium's parameters on the frames last set
    /// ([`FitConfig::medium_lr_scale_for`](crate::fit::FitConfig::medium_lr_scale_for)).
    pub fn medium_lr_scale_now(&self) -> f32 {
        self.medium_lr_scale(self.active)
    }

    /// The learning-rate factor of medium model `m`'s parameters on the frames last set: the
    /// schedule [`GpuScene::run_steps`] writes carries it (the programs are recorded before the
    /// frames arrive).
    fn medium_lr_scale(&self, m: usize) -> f32 {
        self.config.medium_lr_scale_for(self.kernels.media.models[m].kind, self.measured_depth)
    }
}

/// The fraction of a fit's time budget spent at the initial learning rate before it decays
/// to its final one at the budget's end. Fits of a minute or a few on lavapipe are still
/// learning fast. On the built-in street, against the 600-step pace, a 60 s fit (seed 1)
/// that decayed over its whole budget lost 2.5 dB of held-out re-render and one that held 0.6
/// of it 0.45 dB; holding 0.8 gained 0.36 dB (3 seeds, 150 steps; clear render +0.18 dB,
/// depth MAE -6%), level with no decay at all (within 0.1 dB at 150 and 450 steps; README).
pub const BUDGET_HOLD: f64 = 0.8;

/// The learning rate's decay progress (0: `lr`, 1: `lr_final`, exponential between) at
/// fraction `f` of a fit's time budget: [`BUDGET_HOLD`] of it at the initial rate, then the
/// decay (may be below 0: the kernel clamps).
pub fn budget_progress(f: f64) -> f64 {
    (f - BUDGET_HOLD) / (1.0 - BUDGET_HOLD)
}

/// What one submit of training steps reports (read from mapped memory: no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Mean weighted loss of the batch of the last step.
    pub loss: f64,
    /// Mean foggy photometric MSE of that batch.
    pub rgb_mse: f64,
    /// Optimiser state after the submit.
    pub state: optim_schedule::State,
}

impl GpuScene {
    /// Records the programs of medium model `m` (at creation): the host's learning-rate
    /// schedule copied in, an occupancy update, then `steps_per_submit` steps (or one step),
    /// then copies of the last batch's ray outputs and the optimiser state to the staging
    /// buffer; and the render program.
    pub(super) fn record_programs(&self, m: usize) -> Result<MediumPrograms> {
        let out = self.arena.slice(self.ids.ray_out);
        let whole = self.arena.slice(self.ids.state);
        let state = whole.sub(0, optim_schedule::STATE_BYTES);
        let schedule = whole.sub(optim_schedule::STATE_BYTES, optim_schedule::SCHEDULE_BYTES);
        let staging = self.arena.slice(self.ids.staging);
        let at = self.render_staging().schedule;
        let record = |k: u32| {
            Program::record(&self.ctx, 64 * k + 16, true, |rec| {
                rec.copy(staging.sub(at, schedule.range), schedule, "lr_schedule")?;
                self.record_occupancy(rec)?;
                for _ in 0..k {
                    self.record_step(rec, m)?;
                }
                rec.copy(out, staging.sub(0, out.range), "readback")?;
                rec.copy(state, staging.sub(out.range, state.range), "readback")
            })
        };
        let train = match self.adam {
            Some(_) => Some((record(self.config.steps_per_submit)?, record(1)?)),
            None => None,
        };
        Ok(MediumPrograms { train, render: self.record_render(m, true)?, render_full: self.record_render(m, false)? })
    }

    /// Cells of the occupancy grid (0 without cleared sampling).
    pub fn occupancy_cells(&self) -> usize {
        (self.config.occupancy_res() as usize).pow(3)
    }

    /// One occupancy update (once per submit, before its steps).
    fn record_occupancy(&self, rec: &mut Recorder<'_>) -> Result<()> {
        let cells = self.occupancy_cells() as u32;
        let rows = self.config.rays_per_step * self.config.samples_per_ray;
        self.kernels.field.record_occupancy(rec, &self.layout, (cells, rows), self.config.occupancy_warmup)
    }

    /// Runs one submit of `steps_per_submit` training steps (`single`: of one step, for the
    /// remainder of a step budget) and reports. With `budget`, the fraction of the fit's budget
    /// gone at this submit's first step and per step, the learning rate follows the budget
    /// ([`budget_progress`]); else the configured pace (`decay_steps`). It never rises: where
    /// an earlier fit left it lower it stays there until the schedule passes. Allocates nothing.
    pub fn run_steps(&mut self, single: bool, budget: Option<(f64, f64)>) -> Result<StepReport> {
        let (p0, dp) = match (budget, self.config.adam.decay_steps) {
            (Some((f, df)), _) => (budget_progress(f), df / (1.0 - BUDGET_HOLD)),
            (None, 0) => (0.0, 0.0),
            (None, d) => (optim_schedule::paced_progress(self.steps_done + 1, d), 1.0 / f64::from(d)),
        };
        let (p0, dp) = if p0 >= self.lr_progress { (p0, dp) } else { (self.lr_progress, 0.0) };
        let schedule = optim_schedule::Schedule {
            base: self.steps_done,
            p0: p0 as f32,
            dp: dp as f32,
            on: 1,
            tail_lr_scale: self.medium_lr_scale(self.active),
        };
        let at = self.render_staging().schedule as usize;
        self.arena.mapped_mut(self.ids.staging)?[at..at + optim_schedule::SCHEDULE_BYTES as usize]
            .copy_from_slice(&schedule.to_bytes());
        let p = self.programs.get_mut(self.active).ok_or_else(|| Error::State("no training program".into()))?;
        let (train, train_one) =
            p.train.as_mut().ok_or_else(|| Error::State("a render-only scene does not train".into()))?;
        if single { train_one } else { train }.run()?;
        let r = self.config.rays_per_step as usize;
        let m = self.arena.mapped(self.ids.staging)?;
        let (mut loss, mut mse) = (0.0f64, 0.0f64);
        for ray in m[..r * RAY_OUT * 4].chunks_exact(RAY_OUT * 4).map(RayOut::from_le_bytes) {
            loss += f64::from(ray.loss);
            mse += f64::from(ray.loss_rgb);
        }
        let sb = r * RAY_OUT * 4;
        let state = optim_schedule::State::from_bytes(&m[sb..sb + optim_schedule::STATE_BYTES as usize]);
        if let Some(applied) = state.step.checked_sub(schedule.base + 1) {
            self.lr_progress = self.lr_progress.max((p0 + f64::from(applied) * dp).clamp(0.0, 1.0));
        }
        self.steps_done = state.step;
        Ok(StepReport { loss: loss / r as f64, rgb_mse: mse / r as f64, state })
    }

    /// Per-kernel GPU time of the last training submit.
    pub fn training_timings(&self) -> Vec<crate::gpu::KernelTiming> {
        self.programs.get(self.active).and_then(|p| p.train.as_ref()).map(|t| t.0.timings()).unwrap_or_default()
    }
}
