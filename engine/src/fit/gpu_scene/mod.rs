//! A scene on the GPU, composed of its parts: the one place that declares every buffer of a fit
//! ([`plan`]: sized from the config and the frames, checked against the budget before anything
//! is allocated); the field ([`field`]: encoding, both networks, colour input, occupancy), the
//! medium ([`media`]: every medium model's head and its backward) and the compositor
//! ([`compositor`]: sampler and render_loss), each binding and recording itself; the training
//! programs ([`train`]) that compose them per step, the render loop ([`render`]) and the
//! trainable state's snapshot ([`snapshot`]). Every Vulkan object of a scene is made by
//! [`GpuScene::create`]: the kernels of every medium model its buffers hold and, for each, the
//! training and render programs; the dehaze, upload, clear and transfer programs. What changes
//! later (frames, normalisation, airlight prior, parameters, medium model) travels through
//! buffers, so nothing is created after it. A render-only capacity (a loaded scene) binds no
//! backward pass and records no training program.

mod bind;
mod compositor;
mod field;
mod frames;
mod media;
mod plan;
mod render;
mod skip;
mod snapshot;
mod train;

use plan::Ids;
pub use plan::{Capacity, Normalization};
pub use render::DehazedPixel;
pub use snapshot::Snapshot;
pub use train::{budget_progress, StepReport, BUDGET_HOLD};

use super::config::FitConfig;
use crate::data::scene::Scene;
use crate::error::{Error, Result};
use crate::gpu::{Arena, BoundKernel, BufferId, Context, Program, Transfer};
use crate::kernels::{frame_upload, hash_encode, sample_rays};
use crate::model::{FieldLayout, MediumKind};
use crate::network::{Adam, AdamBuffers};
use std::sync::Arc;

const F32: u64 = 4;

/// Everything of one scene on the GPU. Field order is drop order: programs and kernels first.
pub struct GpuScene {
    /// Moves a chunk of a frame from the staging buffer into the frame buffers.
    upload_program: Program,
    upload_push: frame_upload::Push,
    /// Copies the medium block of the parameters to the staging buffer (reading the fog).
    medium_program: Program,
    /// Copies the scene constants (normalisation, airlight prior) from the staging buffer.
    constants_program: Program,
    /// Zeroes gradients, moments, the optimiser state and the occupancy grid.
    clear_program: Program,
    /// Per medium model of `kernels.media`: its training and render programs.
    programs: Vec<MediumPrograms>,
    /// The dehaze program (every chunk and frame).
    dehaze: Program,
    /// Rebuilds the render grid ([`skip`]), before a skipping render after any change
    /// (recorded at creation, after the kernels it runs).
    grid_program: Option<Program>,
    transfers: Transfers,
    kernels: Kernels,
    /// None in a render-only scene.
    adam: Option<Adam>,
    /// The arena holding every buffer.
    pub arena: Arena,
    ids: Ids,
    ctx: Arc<Context>,
    /// The parameter layout (of the medium model in use).
    pub layout: FieldLayout,
    /// The configuration.
    pub config: FitConfig,
    norm: Normalization,
    /// Frame sizes and first pixel, in scene order.
    pub frames: Vec<(u32, u32, u32)>,
    /// How the frames' depth was read from their haze, where it was (a foggy clip without
    /// depth, [`crate::fit::run::depth_from_haze`]; frames added later are read the same way):
    /// trained on, not fused through ([`crate::render::fused::fusion`] says why).
    pub depth_from_haze: Option<crate::fit::run::HazeReading>,
    /// Whether the frames last set carry measured depth (a sensor's, not read from the haze):
    /// a homogeneous fog then starts from a multi-view measurement, and the automatic
    /// [`FitConfig::medium_lr_scale`] moves it slowly.
    measured_depth: bool,
    prior: [f64; 3],
    capacity: Capacity,
    /// The camera in the new-camera slot, once set: its size and words (copied into the slot
    /// by the render program itself, so that setting a camera creates nothing).
    new_camera: Option<((u32, u32), [f32; sample_rays::CAM])>,
    /// Parameters the buffers hold (the layout may use fewer: see [`GpuScene::set_medium`]).
    param_capacity: u32,
    /// Index of the medium model in use, in `kernels.media` and `programs`.
    active: usize,
    /// The optimiser's step counter as last read back.
    steps_done: u32,
    /// The learning-rate decay progress the last applied step took (0 to 1; the host's
    /// schedule, [`GpuScene::run_steps`]; 0 before any).
    lr_progress: f64,
    /// Wall seconds per training step, as the last fit measured them (plans a time budget's
    /// steps).
    pub step_seconds: Option<f64>,
    /// What the renders since the last change of parameters left for the fusion.
    rendered: render::Rendered,
    /// Whether renders skip empty space ([`GpuScene::set_skipping`]).
    skipping: bool,
}

/// The training programs of one medium model (`steps_per_submit` steps, and one step for a
/// budget's remainder; none in a render-only scene) and its render program.
struct MediumPrograms {
    train: Option<(Program, Program)>,
    /// With empty-space skipping ([`skip`]).
    render: Program,
    /// Every sample evaluated.
    render_full: Program,
}

/// The recorded copies of the trainable state (saves, restores, parameter uploads).
struct Transfers {
    params: Transfer,
    adam_m: Transfer,
    adam_v: Transfer,
    state: Transfer,
    occupancy: Transfer,
    /// The fusion's target (a kept render put back: [`GpuScene::restore_target`]).
    target: Transfer,
}

/// Every kernel of a scene: the field, the medium and the compositor as objects, and the
/// fusion's, upload and deterministic-mode kernels.
struct Kernels {
    field: field::Field,
    media: media::Media,
    skipping: skip::Skipping,
    compositor: compositor::Compositor,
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

    /// Allocates every buffer of a scene of `cap`, binds every kernel and records every program;
    /// no frames yet. Nothing is allocated on the device and no Vulkan object is created after
    /// this.
    pub fn create(ctx: &Arc<Context>, cap: Capacity, config: &FitConfig) -> Result<GpuScene> {
        let (plan, layout, ids) = Self::plan_with_ids(cap, config)?;
        let arena = Arena::new(ctx, plan, config.memory_budget)?;
        let training = !cap.render_only;
        let adam = match training {
            true => Some(Adam::new(ctx, config.adam, layout.param_floats, &adam_buffers(&arena, &ids))?),
            false => None,
        };
        let kernels = Kernels::bind(ctx, &arena, &ids, &layout, config, training)?;
        let param_capacity = layout.param_floats;
        let active = kernels.media.models.iter().position(|m| m.kind == config.field.medium).unwrap_or(0);
        let (upload_program, upload_push) =
            frames::record_upload(ctx, &kernels.upload, cap, arena.slice(ids.staging).range)?;
        let sl = |id: BufferId| arena.slice(id);
        let block = u64::from(param_capacity - layout.medium_offset) * F32;
        let medium_program = Program::record(ctx, 1, false, |rec| {
            rec.copy(
                sl(ids.params).sub(u64::from(layout.medium_offset) * F32, block),
                sl(ids.staging).sub(0, block),
                "medium",
            )
        })?;
        let constants = sl(ids.scene_constants);
        let at = render::staging_layout(&arena, &ids);
        let constants_program = Program::record(ctx, 1, false, |rec| {
            rec.copy(sl(ids.staging).sub(at.constants, constants.range), constants, "scene_constants")
        })?;
        let cleared = [ids.grads, ids.grads_fixed, ids.adam_m, ids.adam_v, ids.state, ids.occupancy];
        let clear_program = Program::record(ctx, 8, false, |rec| {
            for id in cleared {
                rec.fill(sl(id), 0, "clear")?;
            }
            Ok(())
        })?;
        let transfer = |id: BufferId| Transfer::record(ctx, &arena, ids.staging, sl(id));
        let transfers = Transfers {
            params: transfer(ids.params)?,
            adam_m: transfer(ids.adam_m)?,
            adam_v: transfer(ids.adam_v)?,
            state: transfer(ids.state)?,
            occupancy: transfer(ids.occupancy)?,
            target: transfer(ids.target)?,
        };
        let dehaze = render::record_dehaze(ctx, &arena, &ids, &kernels, config)?;
        let mut gs = GpuScene {
            upload_program,
            medium_program,
            constants_program,
            clear_program,
            upload_push,
            programs: Vec::new(),
            dehaze,
            grid_program: None,
            transfers,
            kernels,
            adam,
            arena,
            ids,
            ctx: ctx.clone(),
            layout,
            config: *config,
            norm: Normalization { centre: [0.0; 3], radius: 1.0, near: 0.01, far: 20.0 },
            frames: Vec::new(),
            depth_from_haze: None,
            measured_depth: false,
            prior: [0.0; 3],
            capacity: cap,
            new_camera: None,
            param_capacity,
            active,
            steps_done: 0,
            lr_progress: 0.0,
            step_seconds: None,
            rendered: render::Rendered::new(cap.frames),
            skipping: true,
        };
        gs.set_medium(gs.kernels.media.models[active].kind)?;
        for m in 0..gs.kernels.media.models.len() {
            let programs = gs.record_programs(m)?;
            gs.programs.push(programs);
        }
        gs.grid_program = Some(gs.record_grid()?);
        let table = hash_encode::level_table(&gs.layout.levels, 0);
        gs.upload(gs.ids.levels, &table.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        gs.write_constants()?;
        gs.clear_optimizer()?;
        Ok(gs)
    }

    /// Set-up uploads of creation only (this records a program per call).
    fn upload(&mut self, id: BufferId, bytes: &[u8]) -> Result<()> {
        let dst = self.arena.slice(id).sub(0, bytes.len() as u64);
        self.arena.upload(self.ids.staging, dst, bytes)
    }

    /// Writes the scene constants (the normalisation and the airlight prior) through the
    /// staging buffer.
    fn write_constants(&mut self) -> Result<()> {
        let (n, p) = (self.norm, self.prior);
        let at = render::staging_layout(&self.arena, &self.ids).constants as usize;
        let bytes = sample_rays::scene_constants(
            n.near as f32,
            n.far as f32,
            n.radius as f32,
            n.centre.map(|v| v as f32),
            p.map(|v| v as f32),
        );
        self.arena.mapped_mut(self.ids.staging)?[at..at + bytes.len()].copy_from_slice(&bytes);
        self.constants_program.run()
    }

    /// The sampler's normalisation (set from the frames by [`GpuScene::set_frames`]).
    pub fn normalization(&self) -> Normalization {
        self.norm
    }

    /// Sets the sampler's normalisation (a reloaded scene's, whatever its frames' would be).
    pub fn set_normalization(&mut self, norm: Normalization) -> Result<()> {
        self.norm = norm;
        self.rendered.clear();
        self.write_constants()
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
        self.transfers.params.upload_f32(&mut self.arena, params)?;
        self.prior = airlight_prior;
        self.write_constants()?;
        self.rendered.clear();
        self.clear_optimizer()
    }

    /// Switches to another medium model that the buffers hold (the `field` layout holds every
    /// other): its kernels and programs were made at creation, so this creates nothing.
    pub fn set_medium(&mut self, medium: MediumKind) -> Result<()> {
        let Some(i) = self.kernels.media.models.iter().position(|m| m.kind == medium) else {
            let mut field = self.config.field;
            field.medium = medium;
            return Err(Error::Config(format!(
                "the {medium:?} medium needs {} parameters; this scene was made for {}",
                field.layout()?.param_floats,
                self.param_capacity
            )));
        };
        self.active = i;
        self.layout = self.kernels.media.models[i].layout.clone();
        self.config.field.medium = medium;
        self.rendered.clear();
        Ok(())
    }

    /// Zeroes gradients, moments and the optimiser state (the step counter that dates the
    /// renders included: they are stale).
    pub fn clear_optimizer(&mut self) -> Result<()> {
        self.clear_program.run()?;
        self.steps_done = 0;
        self.lr_progress = 0.0;
        self.rendered.clear();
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
        self.transfers.params.download_f32(&mut self.arena, self.layout.param_floats as usize)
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
