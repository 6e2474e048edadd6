//! The training programs: a submit of `steps_per_submit` steps (and a one-step one for a
//! budget's remainder), each an occupancy update, then per step the sampler, the field forward,
//! render_loss and every backward pass and AdamW, then the readback of the last batch's ray
//! outputs and the optimiser state through mapped memory.

use super::{GpuScene, MediumKernels, MediumPrograms};
use crate::error::{Error, Result};
use crate::gpu::{Program, Recorder};
use crate::kernels::render_loss::{RayOut, RAY_OUT};
use crate::kernels::{
    self, field_color_input, field_color_input_backward, field_head, field_head_backward, fixed_to_float, hash_encode,
    hash_encode_backward, occupancy_update, optim_schedule, reduce_partials, render_loss, sample_rays, PushConstants,
};

impl GpuScene {
    /// The field forward and render_loss for a batch, with medium model `m`; `fog_scale` None
    /// takes the fog scale from the render parameters (one render program serves every scale).
    pub(super) fn record_forward(
        &self,
        rec: &mut Recorder<'_>,
        m: &MediumKernels,
        fog_scale: Option<f32>,
    ) -> Result<()> {
        let layout = &m.layout;
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let n = r * s;
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        let d_stride = layout.density.shape.out_padded();
        let c_stride = layout.color.shape.out_padded();
        rec.dispatch(
            &self.kernels.encode,
            hash_encode::Push { points: n, out_stride: layout.density.shape.in_padded() }.bytes(),
            g(hash_encode::WG),
        )?;
        self.density.record_forward(rec, n)?;
        rec.dispatch(
            &self.kernels.color_input,
            field_color_input::Push { samples: n, d_stride, in_stride: layout.color.shape.in_padded() }.bytes(),
            g(field_color_input::WG),
        )?;
        self.color.record_forward(rec, n)?;
        let push = field_head::Push {
            samples: n,
            d_stride,
            c_stride,
            medium_offset: layout.medium_offset,
            fog_scale: fog_scale.unwrap_or(1.0),
            grid_offset: layout.medium_grid_offset,
            grid: layout.config.medium_grid,
            fog_from_render_params: u32::from(fog_scale.is_none()),
        };
        rec.dispatch(&m.head, push.bytes(), g(field_head::WG))?;
        let rl = render_loss::Push::new(r, 1.0 / r as f32, &self.config.loss);
        rec.dispatch(&self.kernels.render_loss, rl.bytes(), [kernels::groups_for(r, render_loss::WG), 1, 1])
    }

    fn record_step(&self, rec: &mut Recorder<'_>, m: &MediumKernels) -> Result<()> {
        let layout = &m.layout;
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let n = r * s;
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        rec.dispatch(
            &self.kernels.sample_train,
            sample_rays::Push { rays: r, seed: self.config.seed as u32 }.bytes(),
            [kernels::groups_for(r, sample_rays::WG), 1, 1],
        )?;
        self.record_forward(rec, m, Some(1.0))?;
        let d_stride = layout.density.shape.out_padded();
        let c_stride = layout.color.shape.out_padded();
        let push = field_head_backward::Push {
            samples: n,
            d_stride,
            c_stride,
            medium_offset: layout.medium_offset,
            grid_offset: layout.medium_grid_offset,
            grid: layout.config.medium_grid,
        };
        rec.dispatch(&m.head_backward, push.bytes(), g(field_head_backward::WG))?;
        let groups = kernels::groups_for(n, field_head_backward::WG);
        let push = reduce_partials::Push {
            count: field_head_backward::PARTIAL_FLOATS,
            chunks: groups,
            dst_offset: layout.medium_offset,
        };
        rec.dispatch(&self.kernels.reduce_head, push.bytes(), [1, 1, 1])?;
        self.color.record_backward(rec, n, true)?;
        rec.dispatch(
            &self.kernels.color_input_backward,
            field_color_input_backward::Push { samples: n, d_stride, in_stride: layout.color.shape.in_padded() }
                .bytes(),
            g(field_color_input_backward::WG),
        )?;
        self.density.record_backward(rec, n, true)?;
        rec.dispatch(
            &self.kernels.encode_backward,
            hash_encode_backward::Push { points: n, in_stride: layout.density.shape.in_padded() }.bytes(),
            g(hash_encode_backward::WG),
        )?;
        if let Some(convert) = &self.kernels.fixed_to_float {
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
        self.adam.record_step_of(rec, layout.param_floats)
    }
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
    /// Records the programs of medium model `m` (at creation): an occupancy update, then
    /// `steps_per_submit` steps (or one step), then copies of the last batch's ray outputs and
    /// the optimiser state to the staging buffer; and the render program.
    pub(super) fn record_programs(&self, m: usize) -> Result<MediumPrograms> {
        let m = &self.kernels.media[m];
        let out = self.arena.slice(self.ids.ray_out);
        let state = self.arena.slice(self.ids.state).sub(0, optim_schedule::STATE_BYTES);
        let staging = self.arena.slice(self.ids.staging);
        let record = |k: u32| {
            Program::record(&self.ctx, 64 * k + 16, true, |rec| {
                self.record_occupancy(rec)?;
                for _ in 0..k {
                    self.record_step(rec, m)?;
                }
                rec.copy(out, staging.sub(0, out.range), "readback")?;
                rec.copy(state, staging.sub(out.range, state.range), "readback")
            })
        };
        Ok(MediumPrograms {
            train: record(self.config.steps_per_submit)?,
            train_one: record(1)?,
            render: self.record_render(m)?,
        })
    }

    /// Cells of the occupancy grid (0 without cleared sampling).
    pub fn occupancy_cells(&self) -> usize {
        (self.config.occupancy_res() as usize).pow(3)
    }

    /// One occupancy update (once per submit, before its steps): the density MLP at a jittered
    /// point per cell, folded into the grid. Uses the batch's buffers, which the steps after it
    /// overwrite.
    fn record_occupancy(&self, rec: &mut Recorder<'_>) -> Result<()> {
        let Some((points, update)) = &self.kernels.occupancy else { return Ok(()) };
        let cells = self.occupancy_cells() as u32;
        let push = occupancy_update::Push {
            d_stride: self.layout.density.shape.out_padded(),
            warmup: self.config.occupancy_warmup,
            decay: occupancy_update::DECAY,
        };
        let g = |wg| [kernels::groups_for(cells, wg), 1, 1];
        rec.dispatch(points, push.bytes(), g(occupancy_update::WG))?;
        rec.dispatch(
            &self.kernels.encode,
            hash_encode::Push { points: cells, out_stride: self.layout.density.shape.in_padded() }.bytes(),
            g(hash_encode::WG),
        )?;
        self.density.record_forward(rec, cells)?;
        rec.dispatch(update, push.bytes(), g(occupancy_update::WG))
    }

    /// Runs one submit of `steps_per_submit` training steps (`single`: of one step, for the
    /// remainder of a step budget) and reports. Allocates nothing.
    pub fn run_steps(&mut self, single: bool) -> Result<StepReport> {
        let p = self.programs.get_mut(self.active).ok_or_else(|| Error::State("no training program".into()))?;
        if single { &mut p.train_one } else { &mut p.train }.run()?;
        let r = self.config.rays_per_step as usize;
        let m = self.arena.mapped(self.ids.staging)?;
        let (mut loss, mut mse) = (0.0f64, 0.0f64);
        for ray in m[..r * RAY_OUT * 4].chunks_exact(RAY_OUT * 4).map(RayOut::from_le_bytes) {
            loss += f64::from(ray.loss);
            mse += f64::from(ray.loss_rgb);
        }
        let sb = r * RAY_OUT * 4;
        let state = optim_schedule::State::from_bytes(&m[sb..sb + optim_schedule::STATE_BYTES as usize]);
        self.steps_done = state.step;
        Ok(StepReport { loss: loss / r as f64, rgb_mse: mse / r as f64, state })
    }

    /// Per-kernel GPU time of the last training submit.
    pub fn training_timings(&self) -> Vec<crate::gpu::KernelTiming> {
        self.programs.get(self.active).map(|p| p.train.timings()).unwrap_or_default()
    }
}
