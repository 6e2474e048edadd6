//! The medium as one object on the GPU: for every medium model the parameter buffers hold, its
//! branch of the field head (each sample's medium and background at a fog scale) and of the
//! head's backward pass, and the reduction of the head's parameter-gradient partials into the
//! medium block. Which models exist, their parameters and their shader branch are
//! [`crate::model::medium`]'s; this binds and records them. A render-only scene binds the
//! heads alone.

use super::bind::Binder;
use super::field::Outputs;
use crate::error::{Error, Result};
use crate::gpu::{BoundKernel, Recorder};
use crate::kernels::{self, field_head, field_head_backward, reduce_partials, PushConstants};
use crate::model::{FieldLayout, MediumKind};

/// The kernels of one medium model, with its parameter layout.
pub(super) struct MediumKernels {
    pub(super) kind: MediumKind,
    pub(super) layout: FieldLayout,
    head: BoundKernel,
    /// The head bound to the samples' outputs as a skipping render scattered them back.
    slot_head: BoundKernel,
    /// None in a render-only scene.
    backward: Option<BoundKernel>,
}

/// Every medium model the buffers hold.
pub(super) struct Media {
    pub(super) models: Vec<MediumKernels>,
    /// The head's partials into the gradients (training only).
    reduce: Option<BoundKernel>,
}

impl Media {
    /// Binds every medium model whose parameters fit the binder's layout (the planned model
    /// holds every smaller one) over the field's outputs.
    pub(super) fn bind(b: &Binder<'_>, out: &Outputs) -> Result<Media> {
        let (ids, layout, config) = (b.ids, b.layout, b.config);
        let sl = |id| b.slice(id);
        let s = config.samples_per_ray;
        let head_slices = field_head::Bindings {
            d_out: out.density,
            c_out: out.color,
            params: sl(ids.params),
            samples: sl(ids.samples),
            rays: sl(ids.rays),
            pos: sl(ids.positions),
            render_params: sl(ids.render_params),
        }
        .slices();
        let mut slot_slices = head_slices;
        slot_slices[0] = sl(ids.skip.slot_raw);
        slot_slices[1] = sl(ids.skip.slot_rgb);
        let backward_slices = out.grads.map(|(d_grads, c_grads)| {
            field_head_backward::Bindings {
                d_out: out.density,
                sample_grads: sl(ids.sample_grads),
                ray_grads: sl(ids.ray_grads),
                params: sl(ids.params),
                c_grads,
                d_grads,
                partials: sl(ids.head_partials),
                pos: sl(ids.positions),
                grads: b.atomic_grads,
            }
            .slices()
        });
        let backward_decl = field_head_backward::decl(b.ctx.caps().float32_atomic_add, config.deterministic);
        let mut models = Vec::new();
        for kind in MediumKind::ALL {
            let variant = crate::model::FieldConfig { medium: kind, ..layout.config }.layout()?;
            if variant.param_floats > layout.param_floats {
                continue;
            }
            let spec = field_head::spec(s, kind);
            let head = b.kernel(&field_head::DECL, &spec, &head_slices, "field_head")?;
            let slot_head = b.kernel(&field_head::DECL, &spec, &slot_slices, "field_head")?;
            let backward = match &backward_slices {
                Some(slices) => Some(b.kernel(backward_decl, &spec, slices, "field_head_backward")?),
                None => None,
            };
            models.push(MediumKernels { kind, layout: variant, head, slot_head, backward });
        }
        let reduce = match out.grads {
            Some(_) => Some(b.kernel(
                &reduce_partials::DECL,
                &[reduce_partials::WG as i32],
                &reduce_partials::Bindings { partials: sl(ids.head_partials), dst: sl(ids.grads) }.slices(),
                "reduce_partials",
            )?),
            None => None,
        };
        Ok(Media { models, reduce })
    }

    /// The head of model `m` for `n` samples; `fog_scale` None takes the fog scale from the
    /// render parameters (one render program serves every scale).
    pub(super) fn record_head(&self, rec: &mut Recorder<'_>, m: usize, n: u32, fog_scale: Option<f32>) -> Result<()> {
        self.record_head_of(rec, m, n, fog_scale, false)
    }

    /// [`Media::record_head`] over the outputs a skipping render scattered back
    /// ([`super::skip`]); its fog scale comes from the render parameters.
    pub(super) fn record_slot_head(&self, rec: &mut Recorder<'_>, m: usize, n: u32) -> Result<()> {
        self.record_head_of(rec, m, n, None, true)
    }

    fn record_head_of(
        &self,
        rec: &mut Recorder<'_>,
        m: usize,
        n: u32,
        fog_scale: Option<f32>,
        slots: bool,
    ) -> Result<()> {
        let model = &self.models[m];
        let layout = &model.layout;
        let (d_stride, c_stride) = match slots {
            true => (1, crate::kernels::render_scatter::RGB_STRIDE),
            false => (layout.density.shape.out_padded(), layout.color.shape.out_padded()),
        };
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
        let head = if slots { &model.slot_head } else { &model.head };
        rec.dispatch(head, push.bytes(), [kernels::groups_for(n, field_head::WG), 1, 1])
    }

    /// The head's backward pass of model `m` (the field's output gradients and the medium
    /// block's gradients), then the reduction of its partials.
    pub(super) fn record_backward(&self, rec: &mut Recorder<'_>, m: usize, n: u32) -> Result<()> {
        let model = &self.models[m];
        let render_only = || Error::State("a render-only scene does not train".into());
        let (backward, reduce) =
            (model.backward.as_ref().ok_or_else(render_only)?, self.reduce.as_ref().ok_or_else(render_only)?);
        let layout = &model.layout;
        let push = field_head_backward::Push {
            samples: n,
            d_stride: layout.density.shape.out_padded(),
            c_stride: layout.color.shape.out_padded(),
            medium_offset: layout.medium_offset,
            grid_offset: layout.medium_grid_offset,
            grid: layout.config.medium_grid,
        };
        let groups = kernels::groups_for(n, field_head_backward::WG);
        rec.dispatch(backward, push.bytes(), [groups, 1, 1])?;
        let push = reduce_partials::Push {
            count: field_head_backward::PARTIAL_FLOATS,
            chunks: groups,
            dst_offset: layout.medium_offset,
        };
        rec.dispatch(reduce, push.bytes(), [1, 1, 1])
    }
}
