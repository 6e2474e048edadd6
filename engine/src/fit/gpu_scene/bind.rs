//! Every kernel of a scene bound once, at creation, to the named buffers of its plan: the
//! medium's two kernels once for each medium model the buffers hold.

use super::{Ids, Kernels, MediumKernels, F32};
use crate::error::Result;
use crate::fit::config::FitConfig;
use crate::gpu::{Arena, BoundKernel, BufferId, BufferSlice, Context};
use crate::kernels::{
    dehaze_fused, field_color_input, field_color_input_backward, field_head, field_head_backward, fixed_to_float,
    frame_upload, hash_encode, hash_encode_backward, occupancy_update, reduce_partials, render_loss, render_surface,
    sample_rays,
};
use crate::model::{FieldLayout, MediumKind};
use crate::network::Mlp;
use std::sync::Arc;

impl Kernels {
    /// Binds every kernel of the scene to its buffers (pipelines come from the context's cache).
    pub(super) fn bind(
        ctx: &Arc<Context>,
        arena: &Arena,
        ids: &Ids,
        layout: &FieldLayout,
        config: &FitConfig,
        density: &Mlp,
        color: &Mlp,
    ) -> Result<Kernels> {
        let (r, s) = (config.rays_per_step, config.samples_per_ray);
        let n = r * s;
        let sl = |id: BufferId| arena.slice(id);
        let d_out = density
            .buffers()
            .acts
            .sub(density.output_offset() * F32, u64::from(n) * u64::from(layout.density.shape.out_padded()) * F32);
        let d_grads = density.buffers().act_grads.sub(density.output_offset() * F32, d_out.range);
        let c_out = color
            .buffers()
            .acts
            .sub(color.output_offset() * F32, u64::from(n) * u64::from(layout.color.shape.out_padded()) * F32);
        let c_grads = color.buffers().act_grads.sub(color.output_offset() * F32, c_out.range);
        let linear = config.color_space == crate::data::color::ColorSpace::Linear;
        let bind = |decl, spec: &[i32], slices: &[BufferSlice], label| -> Result<BoundKernel> {
            BoundKernel::new(ctx, ctx.pipeline(decl, spec)?, slices, label)
        };
        let det = config.deterministic;
        if det && !ctx.caps().int64_atomics {
            return Err(crate::Error::Config(
                "the deterministic mode needs 64-bit integer atomics (shaderInt64, shaderBufferInt64Atomics), which this device lacks".into(),
            ));
        }
        // Where the grids' atomic gradient adds go: the gradients, or the fixed-point sums.
        let atomic_grads = if det { sl(ids.grads_fixed) } else { sl(ids.grads) };
        let ray_bindings = sample_rays::Bindings {
            cameras: sl(ids.cameras),
            pixels: sl(ids.pixels),
            depth: sl(ids.depth),
            train_frames: sl(ids.train_frames),
            optim_state: sl(ids.state),
            samples: sl(ids.samples),
            rays: sl(ids.rays),
            positions: sl(ids.positions),
            dirs: sl(ids.dirs),
            render_params: sl(ids.render_params),
            occupancy: sl(ids.occupancy),
            scene_constants: sl(ids.scene_constants),
        }
        .slices();
        let head_bindings = field_head::Bindings {
            d_out,
            c_out,
            params: sl(ids.params),
            samples: sl(ids.samples),
            rays: sl(ids.rays),
            pos: sl(ids.positions),
            render_params: sl(ids.render_params),
        }
        .slices();
        let head_backward_bindings = field_head_backward::Bindings {
            d_out,
            sample_grads: sl(ids.sample_grads),
            ray_grads: sl(ids.ray_grads),
            params: sl(ids.params),
            c_grads,
            d_grads,
            partials: sl(ids.head_partials),
            pos: sl(ids.positions),
            grads: atomic_grads,
        }
        .slices();
        let mut media = Vec::new();
        for kind in [MediumKind::None, MediumKind::Homogeneous, MediumKind::Field] {
            let variant = crate::model::FieldConfig { medium: kind, ..layout.config }.layout()?;
            if variant.param_floats <= layout.param_floats {
                let (head, head_backward) = medium_kernels(ctx, s, kind, det, &head_bindings, &head_backward_bindings)?;
                media.push(MediumKernels { kind, layout: variant, head, head_backward });
            }
        }
        let occ_res = config.occupancy_res();
        let occ_bindings = occupancy_update::Bindings {
            positions: sl(ids.positions),
            density_out: d_out,
            grid: sl(ids.occupancy),
            optim_state: sl(ids.state),
        }
        .slices();
        let occupancy = if occ_res > 0 {
            Some((
                bind(
                    &occupancy_update::DECL,
                    &occupancy_update::spec(occ_res, occupancy_update::MODE_POINTS),
                    &occ_bindings,
                    "occupancy_update",
                )?,
                bind(
                    &occupancy_update::DECL,
                    &occupancy_update::spec(occ_res, occupancy_update::MODE_UPDATE),
                    &occ_bindings,
                    "occupancy_update",
                )?,
            ))
        } else {
            None
        };
        let kernels = Kernels {
            occupancy,
            sample_train: bind(
                &sample_rays::DECL,
                &sample_rays::spec(s, sample_rays::MODE_TRAIN, linear, config.occupancy_res()),
                &ray_bindings,
                "sample_rays",
            )?,
            sample_render: bind(
                &sample_rays::DECL,
                &sample_rays::spec(s, sample_rays::MODE_RENDER, linear, config.occupancy_res()),
                &ray_bindings,
                "sample_rays",
            )?,
            encode: bind(
                &hash_encode::DECL,
                &hash_encode::spec(layout),
                &hash_encode::Bindings {
                    pos: sl(ids.positions),
                    levels: sl(ids.levels),
                    params: sl(ids.params),
                    enc: density.buffers().input,
                }
                .slices(),
                "hash_encode",
            )?,
            encode_backward: bind(
                hash_encode_backward::decl(ctx.caps().float32_atomic_add, det),
                &hash_encode_backward::spec(layout),
                &hash_encode_backward::Bindings {
                    pos: sl(ids.positions),
                    levels: sl(ids.levels),
                    d_enc: density.buffers().d_input,
                    grads: atomic_grads,
                }
                .slices(),
                "hash_encode_backward",
            )?,
            color_input: bind(
                &field_color_input::DECL,
                &field_color_input::spec(layout.config.geo_features, s, layout.config.view_dependent),
                &field_color_input::Bindings { d_out, dirs: sl(ids.dirs), c_in: color.buffers().input }.slices(),
                "field_color_input",
            )?,
            color_input_backward: bind(
                &field_color_input_backward::DECL,
                &field_color_input_backward::spec(layout.config.geo_features),
                &field_color_input_backward::Bindings { c_din: color.buffers().d_input, d_grads }.slices(),
                "field_color_input_backward",
            )?,
            media,
            render_loss: bind(
                &render_loss::DECL,
                &render_loss::spec(s),
                &render_loss::Bindings {
                    samples: sl(ids.samples),
                    rays: sl(ids.rays),
                    sample_grads: sl(ids.sample_grads),
                    ray_out: sl(ids.ray_out),
                    ray_grads: sl(ids.ray_grads),
                    scene_constants: sl(ids.scene_constants),
                }
                .slices(),
                "render_loss",
            )?,
            reduce_head: bind(
                &reduce_partials::DECL,
                &[reduce_partials::WG as i32],
                &reduce_partials::Bindings { partials: sl(ids.head_partials), dst: sl(ids.grads) }.slices(),
                "reduce_partials",
            )?,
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
        };
        Ok(kernels)
    }
}

/// `field_head` and `field_head_backward` for a medium model.
fn medium_kernels(
    ctx: &Arc<Context>,
    samples: u32,
    medium: MediumKind,
    deterministic: bool,
    head: &[BufferSlice],
    head_backward: &[BufferSlice],
) -> Result<(BoundKernel, BoundKernel)> {
    Ok((
        BoundKernel::new(
            ctx,
            ctx.pipeline(&field_head::DECL, &field_head::spec(samples, medium))?,
            head,
            "field_head",
        )?,
        BoundKernel::new(
            ctx,
            ctx.pipeline(
                field_head_backward::decl(ctx.caps().float32_atomic_add, deterministic),
                &field_head_backward::spec(samples, medium),
            )?,
            head_backward,
            "field_head_backward",
        )?,
    ))
}
