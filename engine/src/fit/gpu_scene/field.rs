//! The scene field as one object: the hash-grid encoding, the density and colour MLPs, the
//! colour network's input (geometry features and view direction) and the occupancy grid's
//! update, bound once at creation and recorded by the programs that train and render it. A
//! render-only scene binds the forward passes alone.

use super::bind::Binder;
use super::F32;
use crate::error::{Error, Result};
use crate::gpu::{BoundKernel, BufferSlice, Recorder};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::kernels::{
    self, field_color_input, field_color_input_backward, hash_encode, hash_encode_backward, occupancy_update,
    PushConstants,
};
use crate::model::FieldLayout;
use crate::network::Mlp;

/// The bound field.
pub(super) struct Field {
    pub(super) density: Mlp,
    pub(super) color: Mlp,
    encode: BoundKernel,
    color_input: BoundKernel,
    /// Grid points and update (cleared sampling only).
    occupancy: Option<(BoundKernel, BoundKernel)>,
    /// None in a render-only scene.
    backward: Option<Backward>,
}

struct Backward {
    encode: BoundKernel,
    color_input: BoundKernel,
}

/// Where the field's per-sample outputs and their gradients sit: the medium's head reads the
/// outputs and writes the gradients.
#[derive(Clone, Copy)]
pub(super) struct Outputs {
    pub(super) density: BufferSlice,
    pub(super) color: BufferSlice,
    /// Of density and colour; None in a render-only scene.
    pub(super) grads: Option<(BufferSlice, BufferSlice)>,
}

impl Field {
    /// Binds the field of the binder's layout for its batches (the forward passes alone
    /// unless it trains).
    pub(super) fn bind(b: &Binder<'_>) -> Result<Field> {
        let (ids, layout, config, training) = (b.ids, b.layout, b.config, b.training);
        let n = b.samples();
        let (params, grads) = (b.slice(ids.params), b.slice(ids.grads));
        let mlp = |l: &crate::model::MlpLayout, offset: u32, mlp_ids: &crate::network::MlpIds| {
            let buffers = mlp_ids.buffers(b.arena, params, grads);
            if training {
                Mlp::new(b.ctx, l.clone(), n, offset, GradReduce::Partials, buffers)
            } else {
                Mlp::inference(b.ctx, l.clone(), n, offset, buffers)
            }
        };
        let density = mlp(&layout.density, layout.density_offset, &ids.density)?;
        let color = mlp(&layout.color, layout.color_offset, &ids.color)?;
        let out = Self::outputs_of(&density, &color, layout, n, training);
        let sl = |id| b.slice(id);
        let encode = b.kernel(
            &hash_encode::DECL,
            &hash_encode::spec(layout),
            &hash_encode::Bindings {
                pos: sl(ids.positions),
                levels: sl(ids.levels),
                params,
                enc: density.buffers().input,
            }
            .slices(),
            "hash_encode",
        )?;
        let color_input = b.kernel(
            &field_color_input::DECL,
            &field_color_input::spec(layout.config.geo_features, config.samples_per_ray, layout.config.view_dependent),
            &field_color_input::Bindings { d_out: out.density, dirs: sl(ids.dirs), c_in: color.buffers().input }
                .slices(),
            "field_color_input",
        )?;
        let occ_res = config.occupancy_res();
        let occupancy = if occ_res > 0 {
            let slices = occupancy_update::Bindings {
                positions: sl(ids.positions),
                density_out: out.density,
                grid: sl(ids.occupancy),
                optim_state: sl(ids.state),
            }
            .slices();
            let mode =
                |m| b.kernel(&occupancy_update::DECL, &occupancy_update::spec(occ_res, m), &slices, "occupancy_update");
            Some((mode(occupancy_update::MODE_POINTS)?, mode(occupancy_update::MODE_UPDATE)?))
        } else {
            None
        };
        let scatter = hash_encode_backward::decl(b.ctx.caps(), config.deterministic);
        let backward = match out.grads {
            Some((density_grads, _)) => Some(Backward {
                encode: b.kernel(
                    scatter,
                    &hash_encode_backward::spec(scatter, layout, 0),
                    &hash_encode_backward::Bindings {
                        pos: sl(ids.positions),
                        levels: sl(ids.levels),
                        d_enc: density.buffers().d_input,
                        grads: b.atomic_grads,
                    }
                    .slices(),
                    "hash_encode_backward",
                )?,
                color_input: b.kernel(
                    &field_color_input_backward::DECL,
                    &field_color_input_backward::spec(layout.config.geo_features),
                    &field_color_input_backward::Bindings { c_din: color.buffers().d_input, d_grads: density_grads }
                        .slices(),
                    "field_color_input_backward",
                )?,
            }),
            None => None,
        };
        Ok(Field { density, color, encode, color_input, occupancy, backward })
    }

    fn outputs_of(density: &Mlp, color: &Mlp, layout: &FieldLayout, n: u32, training: bool) -> Outputs {
        let block = |mlp: &Mlp, width: u32| {
            let bytes = u64::from(n) * u64::from(width) * F32;
            let at = mlp.output_offset() * F32;
            (mlp.buffers().acts.sub(at, bytes), training.then(|| mlp.buffers().act_grads.sub(at, bytes)))
        };
        let (d, dg) = block(density, layout.density.shape.out_padded());
        let (c, cg) = block(color, layout.color.shape.out_padded());
        Outputs { density: d, color: c, grads: dg.zip(cg) }
    }

    /// The per-sample outputs.
    pub(super) fn outputs(&self, layout: &FieldLayout, n: u32) -> Outputs {
        Self::outputs_of(&self.density, &self.color, layout, n, self.backward.is_some())
    }

    /// The encoding, the density network, the colour input and the colour network for `n`
    /// samples.
    pub(super) fn record_forward(&self, rec: &mut Recorder<'_>, layout: &FieldLayout, n: u32) -> Result<()> {
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        rec.dispatch(
            &self.encode,
            hash_encode::Push { points: n, out_stride: layout.density.shape.in_padded() }.bytes(),
            g(hash_encode::WG),
        )?;
        self.density.record_forward(rec, n)?;
        let push = field_color_input::Push {
            samples: n,
            d_stride: layout.density.shape.out_padded(),
            in_stride: layout.color.shape.in_padded(),
        };
        rec.dispatch(&self.color_input, push.bytes(), g(field_color_input::WG))?;
        self.color.record_forward(rec, n)
    }

    /// The encoding and the density network at `n` points of the batch's positions (the
    /// occupancy and render grids' probes).
    pub(super) fn record_density(&self, rec: &mut Recorder<'_>, layout: &FieldLayout, n: u32) -> Result<()> {
        let push = hash_encode::Push { points: n, out_stride: layout.density.shape.in_padded() };
        rec.dispatch(&self.encode, push.bytes(), [kernels::groups_for(n, hash_encode::WG), 1, 1])?;
        self.density.record_forward(rec, n)
    }

    /// The backward passes, from the output gradients the medium's head wrote back to the
    /// grid's entries.
    pub(super) fn record_backward(&self, rec: &mut Recorder<'_>, layout: &FieldLayout, n: u32) -> Result<()> {
        let b = self.backward.as_ref().ok_or_else(|| Error::State("a render-only scene does not train".into()))?;
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        self.color.record_backward(rec, n, true)?;
        let push = field_color_input_backward::Push {
            samples: n,
            d_stride: layout.density.shape.out_padded(),
            in_stride: layout.color.shape.in_padded(),
        };
        rec.dispatch(&b.color_input, push.bytes(), g(field_color_input_backward::WG))?;
        self.density.record_backward(rec, n, true)?;
        rec.dispatch(
            &b.encode,
            hash_encode_backward::Push { points: n, in_stride: layout.density.shape.in_padded() }.bytes(),
            g(hash_encode_backward::WG),
        )
    }

    /// One occupancy update of `cells` cells (once per submit, before its steps): the density
    /// network at a jittered point per cell, folded into the grid, in chunks of at most `rows`
    /// cells (the batch's rows). Uses the batch's buffers, which the steps after it overwrite.
    pub(super) fn record_occupancy(
        &self,
        rec: &mut Recorder<'_>,
        layout: &FieldLayout,
        (cells, rows): (u32, u32),
        warmup: u32,
    ) -> Result<()> {
        let Some((points, update)) = &self.occupancy else { return Ok(()) };
        for (first, count) in occupancy_update::chunks(cells, rows) {
            let push = occupancy_update::Push {
                d_stride: layout.density.shape.out_padded(),
                warmup,
                decay: occupancy_update::DECAY,
                salt: 0,
                first,
                count,
            };
            let g = [kernels::groups_for(count, occupancy_update::WG), 1, 1];
            rec.dispatch(points, push.bytes(), g)?;
            self.record_density(rec, layout, count)?;
            rec.dispatch(update, push.bytes(), g)?;
        }
        Ok(())
    }
}
