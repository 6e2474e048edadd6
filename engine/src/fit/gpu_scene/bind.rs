//! Every kernel of a scene bound once, at creation, to the buffers of its plan: the field,
//! the medium and the compositor bind themselves; the fusion's, upload and deterministic-mode
//! kernels are bound here. A render-only scene binds no backward pass.

use super::compositor::Compositor;
use super::field::Field;
use super::media::Media;
use super::{Ids, Kernels};
use crate::error::Result;
use crate::fit::config::FitConfig;
use crate::gpu::{Arena, BoundKernel, BufferSlice, Context};
use crate::kernels::{dehaze_fused, fixed_to_float, frame_upload, render_surface};
use crate::model::FieldLayout;
use std::sync::Arc;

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
        let sl = |id| arena.slice(id);
        let bind = |decl, spec: &[i32], slices: &[BufferSlice], label| -> Result<BoundKernel> {
            BoundKernel::new(ctx, ctx.pipeline(decl, spec)?, slices, label)
        };
        let det = config.deterministic && training;
        if det && !ctx.caps().int64_atomics {
            return Err(crate::Error::Config(
                "the deterministic mode needs 64-bit integer atomics (shaderInt64, shaderBufferInt64Atomics), which this device lacks".into(),
            ));
        }
        // Where the grids' atomic gradient adds go: the gradients, or the fixed-point sums.
        let atomic_grads = if det { sl(ids.grads_fixed) } else { sl(ids.grads) };
        let field = Field::bind(ctx, arena, ids, layout, config, training, atomic_grads)?;
        let n = config.rays_per_step * config.samples_per_ray;
        let media = Media::bind(ctx, arena, ids, layout, config, &field.outputs(layout, n), atomic_grads)?;
        let linear = config.color_space == crate::data::color::ColorSpace::Linear;
        Ok(Kernels {
            compositor: Compositor::bind(ctx, arena, ids, config, training)?,
            field,
            media,
            surface: bind(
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
            dehaze: bind(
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
            upload: bind(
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
                Some(bind(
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
