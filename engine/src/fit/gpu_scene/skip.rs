//! Empty-space skipping and early ray termination for rendering (the spec is
//! [`crate::reference::skipping`]). A render keeps the uniform samples the fit trained on but
//! evaluates the networks only where they matter: the samples of each ray go through in rounds
//! of consecutive samples; before each round `render_skip` drops the rays whose clear
//! transmittance has fallen below 1e-4 and the samples that the render grid (the max density
//! over several probes per cell, rebuilt whenever the parameters changed) shows empty, and
//! gives the others consecutive rows; the encoding and both networks run on those rows alone
//! through indirect dispatches that `render_dispatch` sizes on the GPU; `render_scatter` puts
//! their outputs back in sample order, with zero clear density for the skipped ones. The head
//! and the compositor then run on every sample as before, so the medium is still integrated
//! over the skipped stretches (it needs no network). Nothing is read back between rounds.

use super::bind::Binder;
use super::field::{Field, Outputs};
use crate::error::{Error, Result};
use crate::fit::config::FitConfig;
use crate::gpu::{BoundKernel, BufferSlice, Recorder};
use crate::kernels::{
    self, field_color_input, hash_encode, occupancy_update, render_dispatch, render_scatter, render_skip, PushConstants,
};
use crate::model::FieldLayout;

/// Cells per axis of the render grid (capped so that one probe of every cell fits a batch).
pub const GRID_RES: u32 = 32;
/// Probes per cell of the render grid (jittered points; the cell keeps their max density).
pub const GRID_PROBES: u32 = 8;
/// Rounds a ray's samples are split into (more rounds stop rays sooner and cost more
/// dispatches: 8 rendered a fitted street's 30 frames in 15.7 s, 4 in 18.6 s, every sample
/// in 28.9 s).
pub const ROUNDS: u32 = 8;
/// The fraction of a chunk's samples evaluated below which skipping pays on lavapipe: a frame
/// rendered with it took 0.81-0.94x the time of evaluating every sample at 87-98% evaluated,
/// 0.95-0.97x at 78-80%, and 1.3-1.55x faster at 54% (`bench render`, 2026-12-21).
pub const PAYS_BELOW: f64 = 0.7;

/// The render grid's cells per axis under `config`.
pub fn grid_res(config: &FitConfig) -> u32 {
    let n = config.rays_per_step * config.samples_per_ray;
    let mut r = GRID_RES;
    while r > 1 && r * r * r > n {
        r -= 1;
    }
    r
}

/// The bound kernels of skipping.
pub(super) struct Skipping {
    grid_points: BoundKernel,
    grid_update: BoundKernel,
    skip: BoundKernel,
    dispatch: BoundKernel,
    /// hash_encode bound to the rows' positions.
    encode: BoundKernel,
    /// field_color_input bound to the rows' directions (one "sample" per row).
    color_input: BoundKernel,
    scatter: BoundKernel,
    grid: BufferSlice,
    counter: BufferSlice,
}

impl Skipping {
    /// Binds skipping over the field's outputs.
    pub(super) fn bind(b: &Binder<'_>, field: &Field, out: &Outputs) -> Result<Skipping> {
        let (ids, layout, config) = (b.ids, b.layout, b.config);
        let sk = &ids.skip;
        let sl = |id| b.slice(id);
        let res = grid_res(config);
        let grid_slices = occupancy_update::Bindings {
            positions: sl(ids.positions),
            density_out: out.density,
            grid: sl(sk.grid),
            optim_state: sl(ids.state),
        }
        .slices();
        let grid_kernel =
            |m| b.kernel(&occupancy_update::DECL, &occupancy_update::spec(res, m), &grid_slices, "render_grid");
        let skip = b.kernel(
            &render_skip::DECL,
            &render_skip::spec(config.samples_per_ray, res),
            &render_skip::Bindings {
                samples: sl(ids.samples),
                positions: sl(ids.positions),
                dirs: sl(ids.dirs),
                grid: sl(sk.grid),
                slot_raw: sl(sk.slot_raw),
                tau: sl(sk.tau),
                slot_row: sl(sk.slot_row),
                row_pos: sl(sk.row_pos),
                row_dir: sl(sk.row_dir),
                counter: sl(sk.counter),
            }
            .slices(),
            "render_skip",
        )?;
        let dispatch = b.kernel(
            &render_dispatch::DECL,
            &[],
            &render_dispatch::Bindings { counter: sl(sk.counter) }.slices(),
            "render_dispatch",
        )?;
        let encode = b.kernel(
            &hash_encode::DECL,
            &hash_encode::spec(layout),
            &hash_encode::Bindings {
                pos: sl(sk.row_pos),
                levels: sl(ids.levels),
                params: sl(ids.params),
                enc: field.density.buffers().input,
            }
            .slices(),
            "hash_encode",
        )?;
        let color_input = b.kernel(
            &field_color_input::DECL,
            &field_color_input::spec(layout.config.geo_features, 1, layout.config.view_dependent),
            &field_color_input::Bindings {
                d_out: out.density,
                dirs: sl(sk.row_dir),
                c_in: field.color.buffers().input,
            }
            .slices(),
            "field_color_input",
        )?;
        let scatter = b.kernel(
            &render_scatter::DECL,
            &render_scatter::spec(config.samples_per_ray),
            &render_scatter::Bindings {
                slot_row: sl(sk.slot_row),
                density_out: out.density,
                color_out: out.color,
                slot_raw: sl(sk.slot_raw),
                slot_rgb: sl(sk.slot_rgb),
            }
            .slices(),
            "render_scatter",
        )?;
        Ok(Skipping {
            grid_points: grid_kernel(occupancy_update::MODE_POINTS)?,
            grid_update: grid_kernel(occupancy_update::MODE_UPDATE)?,
            skip,
            dispatch,
            encode,
            color_input,
            scatter,
            grid: sl(sk.grid),
            counter: sl(sk.counter),
        })
    }

    /// Rebuilds the render grid from the current parameters: every cell's max density over
    /// [`GRID_PROBES`] jittered points. Uses the batch's buffers.
    pub(super) fn record_grid(
        &self,
        rec: &mut Recorder<'_>,
        field: &Field,
        layout: &FieldLayout,
        config: &FitConfig,
    ) -> Result<()> {
        let cells = grid_res(config).pow(3);
        let g = [kernels::groups_for(cells, occupancy_update::WG), 1, 1];
        rec.fill(self.grid, 0, "render_grid")?;
        for probe in 0..GRID_PROBES {
            let push = occupancy_update::Push {
                d_stride: layout.density.shape.out_padded(),
                warmup: 0,
                decay: 1.0,
                salt: probe + 1,
                first: 0,
                count: cells,
            };
            rec.dispatch(&self.grid_points, push.bytes(), g)?;
            field.record_density(rec, layout, cells)?;
            rec.dispatch(&self.grid_update, push.bytes(), g)?;
        }
        Ok(())
    }

    /// The field's outputs of `rays` sampled rays, evaluated in [`ROUNDS`] rounds where the
    /// rays and samples need them and scattered back in sample order (for the slot heads).
    pub(super) fn record_field(
        &self,
        rec: &mut Recorder<'_>,
        field: &Field,
        layout: &FieldLayout,
        config: &FitConfig,
        rays: u32,
    ) -> Result<()> {
        let (s, n) = (config.samples_per_ray, config.rays_per_step * config.samples_per_ray);
        let density = field.density.forward_rows_per_group();
        let color = field.color.forward_rows_per_group();
        let per_group: Vec<u32> = std::iter::once(hash_encode::WG)
            .chain(density.iter().copied())
            .chain(std::iter::once(field_color_input::WG))
            .chain(color.iter().copied())
            .collect();
        if per_group.len() > render_skip::MAX_DISPATCHES {
            return Err(Error::Config(format!(
                "a render round of {} dispatches exceeds the {} that render_dispatch sizes",
                per_group.len(),
                render_skip::MAX_DISPATCHES
            )));
        }
        let mut push = render_dispatch::Push { dispatches: per_group.len() as u32, per_group: [1; 15] };
        push.per_group[..per_group.len()].copy_from_slice(&per_group);
        let args: Vec<BufferSlice> =
            (0..per_group.len()).map(|i| self.counter.sub(render_dispatch::command_offset(i), 12)).collect();
        let (d, c) = (density.len(), color.len());
        let d_stride = layout.density.shape.out_padded();
        let mut previous = 0;
        rec.fill(self.counter.sub(0, 16), 0, "render_skip")?;
        for (first, count) in crate::reference::skipping::rounds(s, ROUNDS) {
            if first > 0 {
                rec.fill(self.counter.sub(0, 4), 0, "render_skip")?;
            }
            let skip = render_skip::Push { rays, first, count, previous };
            rec.dispatch(&self.skip, skip.bytes(), [kernels::groups_for(rays, render_skip::WG), 1, 1])?;
            rec.dispatch(&self.dispatch, push.bytes(), [1, 1, 1])?;
            let encode = hash_encode::Push { points: n, out_stride: layout.density.shape.in_padded() };
            rec.dispatch_indirect(&self.encode, encode.bytes(), args[0])?;
            field.density.record_forward_indirect(rec, &args[1..1 + d])?;
            let input = field_color_input::Push { samples: n, d_stride, in_stride: layout.color.shape.in_padded() };
            rec.dispatch_indirect(&self.color_input, input.bytes(), args[1 + d])?;
            field.color.record_forward_indirect(rec, &args[2 + d..2 + d + c])?;
            let scatter =
                render_scatter::Push { rays, first, count, d_stride, c_stride: layout.color.shape.out_padded() };
            let g = kernels::groups_for(rays * count, render_scatter::WG);
            rec.dispatch(&self.scatter, scatter.bytes(), [g, 1, 1])?;
            previous = count;
        }
        Ok(())
    }

    /// The counter words (rows of the last round, rows of the chunk) for a copy to the host.
    pub(super) fn counter(&self) -> BufferSlice {
        self.counter.sub(0, 16)
    }
}
