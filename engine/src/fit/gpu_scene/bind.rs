//! Every kernel of a scene bound once, at creation, to the buffers of its plan: the field,
//! the medium and the compositor bind themselves; the fusion's, upload and deterministic-mode
//! kernels are bound here. A render-only scene binds no backward pass.

use super::compositor::Compositor;
use super::field::Field;
use super::media::Media;
use super::skip::Skipping;
use super::{Ids, Kernels};
use crate::error::Result;
use crate::fit::config::FitConfig;
use crate::gpu::{Arena, BoundKernel, BufferId, BufferSlice, Context, KernelDecl};
use crate::kernels::{dehaze_fused, fixed_to_float, frame_upload, render_surface};
use crate::model::FieldLayout;
use std::sync::Arc;

/// What every part of a scene binds with: the context, the buffers and their ids, the layout
/// and the config.
pub(super) struct Binder<'a> {
    pub(super) ctx: &'a Arc<Context>,
    pub(super) arena: &'a Arena,
    pub(super) ids: &'a Ids,
    pub(super) layout: &'a FieldLayout,
    pub(super) config: &'a FitConfig,
    /// False: the forward passes alone (a render-only scene).
    pub(super) training: bool,
    /// Where the grids' atomic gradient adds go: the gradients, or the deterministic mode's
    /// fixed-point sums.
    pub(super) atomic_grads: BufferSlice,
}

impl Binder<'_> {
    /// The buffer `id`, whole.
    pub(super) fn slice(&self, id: BufferId) -> BufferSlice {
        self.arena.slice(id)
    }

    /// Samples of a batch (rays x samples per ray).
    pub(super) fn samples(&self) -> u32 {
        self.config.rays_per_step * self.config.samples_per_ray
    }

    /// Binds `slices` to the pipeline of `decl` specialised by `spec` (from the context's cache).
    pub(super) fn kernel(
        &self,
        decl: &'static KernelDecl,
        spec: &[i32],
        slices: &[BufferSlice],
        label: &'static str,
    ) -> Result<BoundKernel> {
        BoundKernel::new(self.ctx, self.ctx.pipeline(decl, spec)?, slices, label)
    }
}

impl Kernels {
    /// Binds every kernel of the scene to its buffers (pipelines come from the context's
    /// cache); `training` false binds what rendering needs alone.
    pub(super) fn bind(
        ctx: &Arc<Context>,
        arena: &Arena,
        ids: &Ids,
        layout: &FieldLayout,
        config: &FitConfig,
        training: bool,
    ) -> Result<Kernels> {
        let det = config.deterministic && training;
        if det && !ctx.caps().int64_atomics {
            return Err(crate::Error::Config(
                "the deterministic mode needs 64-bit integer atomics (shaderInt64, shaderBufferInt64Atomics), which this device lacks".into(),
            ));
        }
        let atomic_grads = arena.slice(if det { ids.grads_fixed } else { ids.grads });
        let b = Binder { ctx, arena, ids, layout, config, training, atomic_grads };
        let field = Field::bind(&b)?;
        let outputs = field.outputs(layout, b.samples());
        let media = Media::bind(&b, &outputs)?;
        let skipping = Skipping::bind(&b, &field, &outputs)?;
        let linear = config.color_space == crate::data::color::ColorSpace::Linear;
        let sl = |id| b.slice(id);
        Ok(Kernels {
            compositor: Compositor::bind(&b)?,
            field,
            media,
            skipping,
            surface: b.kernel(
                &render_surface::DECL,
                &[render_surface::WG as i32],
                &render_surface::Bindings {
                    cameras: sl(ids.cameras),
                    rays: sl(ids.rays),
                    ray_out: sl(ids.ray_out),
                    render_params: sl(ids.render_params),
                    surfaces: sl(ids.surfaces),
                    target: sl(ids.target),
                }
                .slices(),
                "render_surface",
            )?,
            dehaze: b.kernel(
                &dehaze_fused::DECL,
                &dehaze_fused::spec(linear),
                &dehaze_fused::Bindings {
                    cameras: sl(ids.cameras),
                    pixels: sl(ids.pixels),
                    depth: sl(ids.depth),
                    surfaces: sl(ids.surfaces),
                    target: sl(ids.target),
                    params: sl(ids.dehaze_params),
                    out: sl(ids.ray_out),
                }
                .slices(),
                "dehaze_fused",
            )?,
            upload: b.kernel(
                &frame_upload::DECL,
                &[frame_upload::WG as i32],
                &frame_upload::Bindings {
                    source: sl(ids.staging),
                    cameras: sl(ids.cameras),
                    pixels: sl(ids.pixels),
                    depth: sl(ids.depth),
                    train_frames: sl(ids.train_frames),
                }
                .slices(),
                "frame_upload",
            )?,
            fixed_to_float: if det {
                Some(b.kernel(
                    &fixed_to_float::DECL,
                    &[fixed_to_float::WG as i32],
                    &fixed_to_float::Bindings { acc: sl(ids.grads_fixed), grads: sl(ids.grads) }.slices(),
                    "fixed_to_float",
                )?)
            } else {
                None
            },
        })
    }
}
