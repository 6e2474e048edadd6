//! The compositor as one object: the sampler that turns a batch of pixels (training) or a
//! run of a camera's pixels (rendering) into rays and samples, and render_loss, which
//! composites the samples' clear and medium terms into each ray's colours, depth and
//! transmission and, in the same pass, the loss and its gradients.

use super::bind::Binder;
use crate::error::{Error, Result};
use crate::gpu::{BoundKernel, Recorder};
use crate::kernels::{self, render_loss, sample_rays, PushConstants};
use crate::reference::render::LossConfig;

/// The bound compositor.
pub(super) struct Compositor {
    /// None in a render-only scene.
    sample_train: Option<BoundKernel>,
    sample_render: BoundKernel,
    render_loss: BoundKernel,
}

impl Compositor {
    /// Binds the sampler (both modes, or the render mode alone) and render_loss.
    pub(super) fn bind(b: &Binder<'_>) -> Result<Compositor> {
        let (ids, config) = (b.ids, b.config);
        let sl = |id| b.slice(id);
        let s = config.samples_per_ray;
        let linear = config.color_space == crate::data::color::ColorSpace::Linear;
        let rays = sample_rays::Bindings {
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
        let sampler = |mode| {
            let spec = sample_rays::spec(s, mode, linear, config.occupancy_res());
            b.kernel(&sample_rays::DECL, &spec, &rays, "sample_rays")
        };
        let render_loss = b.kernel(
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
        )?;
        Ok(Compositor {
            sample_train: if b.training { Some(sampler(sample_rays::MODE_TRAIN)?) } else { None },
            sample_render: sampler(sample_rays::MODE_RENDER)?,
            render_loss,
        })
    }

    /// Samples a training batch of `rays` rays (pixels drawn from the training frames by the
    /// step's seed).
    pub(super) fn record_train_batch(&self, rec: &mut Recorder<'_>, rays: u32, seed: u32) -> Result<()> {
        let k = self.sample_train.as_ref().ok_or_else(|| Error::State("a render-only scene does not train".into()))?;
        rec.dispatch(k, sample_rays::Push { rays, seed }.bytes(), [kernels::groups_for(rays, sample_rays::WG), 1, 1])
    }

    /// Samples the rays of the run of pixels that the render parameters name.
    pub(super) fn record_render_batch(&self, rec: &mut Recorder<'_>, rays: u32) -> Result<()> {
        let push = sample_rays::Push { rays, seed: 0 };
        rec.dispatch(&self.sample_render, push.bytes(), [kernels::groups_for(rays, sample_rays::WG), 1, 1])
    }

    /// Composites `rays` rays and computes their loss (scaled by 1 / rays) and gradients.
    pub(super) fn record_composite(&self, rec: &mut Recorder<'_>, rays: u32, loss: &LossConfig) -> Result<()> {
        let push = render_loss::Push::new(rays, 1.0 / rays as f32, loss);
        rec.dispatch(&self.render_loss, push.bytes(), [kernels::groups_for(rays, render_loss::WG), 1, 1])
    }
}
