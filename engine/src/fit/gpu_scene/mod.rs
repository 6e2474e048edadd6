//! A scene on the GPU, composed of its parts: the one place that declares every buffer of a fit
//! ([`plan`]: sized from the config and the frames, checked against the budget before anything
//! is allocated), the kernels bound once at creation, the training programs ([`train`]), the
//! render loop ([`render`]) and the trainable state's snapshot ([`snapshot`]).

mod bind;
mod frames;
mod plan;
mod render;
mod snapshot;
mod train;

pub use plan::{Capacity, Normalization};
pub use render::DehazedPixel;
pub use snapshot::Snapshot;
pub use train::StepReport;

use super::config::FitConfig;
use crate::data::scene::Scene;
use crate::error::{Error, Result};
use crate::gpu::{Arena, BoundKernel, BufferId, Context, Program};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::kernels::{frame_upload, hash_encode, sample_rays};
use crate::model::FieldLayout;
use crate::network::{Adam, AdamBuffers, Mlp, MlpIds};
use std::sync::Arc;

const F32: u64 = 4;

/// Named buffer ids of a scene.
struct Ids {
    cameras: BufferId,
    pixels: BufferId,
    depth: BufferId,
    train_frames: BufferId,
    samples: BufferId,
    rays: BufferId,
    positions: BufferId,
    dirs: BufferId,
    sample_grads: BufferId,
    ray_out: BufferId,
    ray_grads: BufferId,
    levels: BufferId,
    params: BufferId,
    grads: BufferId,
    grads_fixed: BufferId,
    adam_m: BufferId,
    adam_v: BufferId,
    norm_partials: BufferId,
    state: BufferId,
    head_partials: BufferId,
    render_params: BufferId,
    surfaces: BufferId,
    target: BufferId,
    dehaze_params: BufferId,
    occupancy: BufferId,
    staging: BufferId,
    density: MlpIds,
    color: MlpIds,
}

/// Everything of one scene on the GPU. Field order is drop order: programs and kernels first.
pub struct GpuScene {
    /// Moves a chunk of a frame from the staging buffer into the frame buffers (recorded at
    /// creation: adding a frame creates nothing).
    upload_program: Program,
    upload_push: frame_upload::Push,
    /// Copies the medium block of the parameters to the staging buffer (recorded at creation:
    /// reading the fog creates nothing).
    medium_program: Program,
    /// Training programs: `steps_per_submit` steps, and one step (for a budget's remainder).
    train: Option<(Program, Program)>,
    /// The render program, recorded on the first render after a change of frames, parameters
    /// or medium and reused for every chunk, frame, camera and fog scale after that.
    render: Option<Program>,
    /// The dehaze program, recorded on first use like `render`.
    dehaze: Option<Program>,
    kernels: Kernels,
    density: Mlp,
    color: Mlp,
    adam: Adam,
    /// The arena holding every buffer.
    pub arena: Arena,
    ids: Ids,
    ctx: Arc<Context>,
    /// The parameter layout.
    pub layout: FieldLayout,
    /// The configuration.
    pub config: FitConfig,
    /// Sampler normalisation.
    pub norm: Normalization,
    /// Frame sizes and first pixel, in scene order.
    pub frames: Vec<(u32, u32, u32)>,
    prior: [f64; 3],
    capacity: Capacity,
    /// The camera in the new-camera slot, once set: its size and words (copied into the slot
    /// by the render program itself, so that setting a camera creates nothing).
    new_camera: Option<((u32, u32), [f32; sample_rays::CAM])>,
    /// Parameters the buffers hold (the layout may use fewer: see [`GpuScene::set_medium`]).
    param_capacity: u32,
    /// The optimiser's step counter as last read back.
    steps_done: u32,
    /// What the renders since the last change of parameters left for the fusion.
    rendered: render::Rendered,
}

struct Kernels {
    /// Occupancy grid points and update (cleared sampling only).
    occupancy: Option<(BoundKernel, BoundKernel)>,
    sample_train: BoundKernel,
    sample_render: BoundKernel,
    encode: BoundKernel,
    encode_backward: BoundKernel,
    color_input: BoundKernel,
    color_input_backward: BoundKernel,
    head: BoundKernel,
    head_backward: BoundKernel,
    render_loss: BoundKernel,
    reduce_head: BoundKernel,
    /// The fusion's inputs kept from every render, and the fusion.
    surface: BoundKernel,
    dehaze: BoundKernel,
    upload: BoundKernel,
    /// The deterministic mode's conversion of the fixed-point gradient sums.
    fixed_to_float: Option<BoundKernel>,
}

impl GpuScene {
    /// Allocates, uploads the frames and initialises the parameters.
    pub fn new(
        ctx: &Arc<Context>,
        scene: &Scene,
        config: &FitConfig,
        init_params: &[f32],
        airlight_prior: [f64; 3],
    ) -> Result<GpuScene> {
        let mut gs = Self::create(ctx, Capacity::of(scene), config)?;
        gs.set_frames(scene)?;
        gs.set_params(init_params, airlight_prior)?;
        Ok(gs)
    }

    /// Allocates every buffer of a scene of `cap` and binds every kernel; no frames yet. Nothing
    /// is allocated on the device after this.
    pub fn create(ctx: &Arc<Context>, cap: Capacity, config: &FitConfig) -> Result<GpuScene> {
        let (plan, layout, ids) = Self::plan_with_ids(cap, config)?;
        let arena = Arena::new(ctx, plan, config.memory_budget)?;
        let (r, s) = (config.rays_per_step, config.samples_per_ray);
        let n = r * s;
        let (params, grads) = (arena.slice(ids.params), arena.slice(ids.grads));
        let density = Mlp::new(
            ctx,
            layout.density.clone(),
            n,
            layout.density_offset,
            GradReduce::Partials,
            ids.density.buffers(&arena, params, grads),
        )?;
        let color = Mlp::new(
            ctx,
            layout.color.clone(),
            n,
            layout.color_offset,
            GradReduce::Partials,
            ids.color.buffers(&arena, params, grads),
        )?;
        let adam = Adam::new(ctx, config.adam, layout.param_floats, &adam_buffers(&arena, &ids))?;
        let kernels = Kernels::bind(ctx, &arena, &ids, &layout, config, &density, &color)?;
        let param_capacity = layout.param_floats;
        let (upload_program, upload_push) =
            frames::record_upload(ctx, &kernels.upload, cap, arena.slice(ids.staging).range)?;
        let block = u64::from(param_capacity - layout.medium_offset) * F32;
        let (params_slice, staging) = (arena.slice(ids.params), arena.slice(ids.staging));
        let medium_program = Program::record(ctx, 1, false, |rec| {
            rec.copy(params_slice.sub(u64::from(layout.medium_offset) * F32, block), staging.sub(0, block), "medium")
        })?;
        let mut gs = GpuScene {
            upload_program,
            medium_program,
            upload_push,
            train: None,
            render: None,
            dehaze: None,
            kernels,
            density,
            color,
            adam,
            arena,
            ids,
            ctx: ctx.clone(),
            layout,
            config: *config,
            norm: Normalization { centre: [0.0; 3], radius: 1.0, near: 0.01, far: 20.0 },
            frames: Vec::new(),
            prior: [0.0; 3],
            capacity: cap,
            new_camera: None,
            param_capacity,
            steps_done: 0,
            rendered: render::Rendered::new(cap.frames),
        };
        let table = hash_encode::level_table(&gs.layout.levels, 0);
        gs.upload(gs.ids.levels, &table.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        gs.clear_optimizer()?;
        Ok(gs)
    }

    fn upload(&mut self, id: BufferId, bytes: &[u8]) -> Result<()> {
        let dst = self.arena.slice(id).sub(0, bytes.len() as u64);
        self.arena.upload(self.ids.staging, dst, bytes)
    }

    /// What the buffers were sized for.
    pub fn capacity(&self) -> Capacity {
        self.capacity
    }

    /// Uploads parameters (for the current layout), sets the airlight prior and clears the
    /// optimiser.
    pub fn set_params(&mut self, params: &[f32], airlight_prior: [f64; 3]) -> Result<()> {
        if params.len() != self.layout.param_floats as usize {
            return Err(Error::Config(format!("{} parameters for {}", params.len(), self.layout.param_floats)));
        }
        self.upload(self.ids.params, &params.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        self.prior = airlight_prior;
        self.train = None;
        self.render = None;
        self.rendered.clear();
        self.clear_optimizer()
    }

    /// Switches the medium model on buffers planned for a larger one (the `field` layout holds
    /// every other): re-binds the medium kernels and the optimiser, allocates no memory.
    pub fn set_medium(&mut self, medium: crate::model::MediumKind) -> Result<()> {
        let mut field = self.config.field;
        field.medium = medium;
        let layout = field.layout()?;
        if layout.param_floats > self.param_capacity {
            return Err(Error::Config(format!(
                "the {medium:?} medium needs {} parameters; this scene was made for {}",
                layout.param_floats, self.param_capacity
            )));
        }
        let ctx = self.ctx.clone();
        let s = self.config.samples_per_ray;
        let (head, head_backward) = (self.kernels.head.slices.clone(), self.kernels.head_backward.slices.clone());
        let det = self.config.deterministic;
        (self.kernels.head, self.kernels.head_backward) =
            bind::medium_kernels(&ctx, s, medium, det, &head, &head_backward)?;
        self.adam = Adam::new(&ctx, self.config.adam, layout.param_floats, &adam_buffers(&self.arena, &self.ids))?;
        self.config.field = field;
        self.layout = layout;
        self.train = None;
        self.render = None;
        self.rendered.clear();
        Ok(())
    }

    /// Zeroes gradients, moments and the optimiser state.
    pub fn clear_optimizer(&mut self) -> Result<()> {
        let ids = &self.ids;
        let slices: Vec<_> = [ids.grads, ids.grads_fixed, ids.adam_m, ids.adam_v, ids.state, ids.occupancy]
            .iter()
            .map(|&i| self.arena.slice(i))
            .collect();
        let mut p = Program::record(&self.ctx, 8, false, |r| {
            for s in &slices {
                r.fill(*s, 0, "clear")?;
            }
            Ok(())
        })?;
        p.run()?;
        self.steps_done = 0;
        Ok(())
    }

    /// Optimiser steps applied so far (as of the last submit, clear or restore).
    pub fn steps_done(&self) -> u32 {
        self.steps_done
    }

    /// The global airlight prior c_p0 used by the airlight loss (set by the fit).
    pub fn airlight_prior(&self) -> [f64; 3] {
        self.prior
    }

    /// The fitted fog, read from the medium block of the parameters by a program recorded at
    /// creation (nothing is created or allocated on the device).
    pub fn fog(&mut self) -> Result<crate::model::medium::FogEstimate> {
        self.medium_program.run()?;
        let n = (self.layout.param_floats - self.layout.medium_offset) as usize;
        let m = self.arena.mapped(self.ids.staging)?;
        let block: Vec<f32> =
            m[..4 * n].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(crate::model::medium::readout_block(&self.layout, &block, self.config.color_space))
    }

    /// Downloads the parameters.
    pub fn params(&mut self) -> Result<Vec<f32>> {
        let src = self.arena.slice(self.ids.params);
        self.arena.download_f32(self.ids.staging, src, self.layout.param_floats as usize)
    }

    /// The context.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }
}

/// The optimiser's buffers.
fn adam_buffers(arena: &Arena, ids: &Ids) -> AdamBuffers {
    let sl = |id: BufferId| arena.slice(id);
    AdamBuffers {
        params: sl(ids.params),
        grads: sl(ids.grads),
        adam_m: sl(ids.adam_m),
        adam_v: sl(ids.adam_v),
        norm_partials: sl(ids.norm_partials),
        state: sl(ids.state),
    }
}
