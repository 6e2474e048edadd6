//! A scene on the GPU, composed of its parts: the one place that declares every buffer of a fit
//! ([`plan`]: sized from the config and the frames, checked against the budget before anything
//! is allocated), the kernels bound once at creation, the training programs ([`train`]), the
//! render loop ([`render`]) and the trainable state's snapshot ([`snapshot`]).

mod bind;
mod plan;
mod render;
mod snapshot;
mod train;

pub use plan::{Capacity, Normalization};
pub use render::DehazedPixel;
pub use snapshot::Snapshot;
pub use train::StepReport;

use super::config::FitConfig;
use crate::data::scene::{Scene, Split};
use crate::error::{Error, Result};
use crate::gpu::{Arena, BoundKernel, BufferId, Context, Program};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::kernels::{frame_upload, hash_encode, sample_rays, PushConstants};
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
        let staging_words = (arena.slice(ids.staging).range / F32) as usize;
        let train_capacity = cap.frames + 1;
        let fixed = frame_upload::HEADER + sample_rays::CAM + train_capacity as usize;
        let max_pixels = cap.max_size.0 as usize * cap.max_size.1 as usize;
        let chunk = (staging_words.saturating_sub(fixed) / 2).min(max_pixels).max(1) as u32;
        let upload_push = frame_upload::Push { train_capacity, chunk };
        let groups =
            crate::kernels::groups_for(chunk.max(train_capacity).max(sample_rays::CAM as u32), frame_upload::WG);
        let upload_program =
            Program::record(ctx, 1, false, |rec| rec.dispatch(&kernels.upload, upload_push.bytes(), [groups, 1, 1]))?;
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

    /// Uploads the frames of `scene` (cameras, pixels, depth, the training list) and sets the
    /// sampler's normalisation from them. Recorded programs are dropped (they carry the
    /// normalisation) and recorded again on next use.
    pub fn set_frames(&mut self, scene: &Scene) -> Result<()> {
        self.upload_frames(scene, Normalization::of(scene))
    }

    /// Uploads the frames of `scene` keeping the normalisation a fit started with (frames that
    /// join a fitted scene must not move its coordinates). Parameters and optimiser stay.
    pub fn set_frames_keeping_normalization(&mut self, scene: &Scene) -> Result<()> {
        self.upload_frames(scene, self.norm)
    }

    fn upload_frames(&mut self, scene: &Scene, norm: Normalization) -> Result<()> {
        let cap = self.capacity;
        if scene.frames.len() as u64 > u64::from(cap.frames) || scene.pixel_count() > cap.pixels {
            return Err(Error::Config(format!(
                "{} frames of {} pixels do not fit a scene made for {} frames of {} pixels",
                scene.frames.len(),
                scene.pixel_count(),
                cap.frames,
                cap.pixels
            )));
        }
        let train = train_list(scene)?;
        self.frames.clear();
        let mut packed = 0u64;
        for (i, f) in scene.frames.iter().enumerate() {
            let first = self.slot_first(i as u32, packed);
            self.write_frame(i as u32, f, first)?;
            packed = first + f.image.pixels() as u64;
        }
        self.write_train(&train)?;
        if norm != self.norm {
            // The programs carry the normalisation in their push constants.
            self.train = None;
            self.render = None;
        }
        self.norm = norm;
        self.rendered.clear();
        Ok(())
    }

    /// Puts `frame` into slot `slot` of a scene made for frames of up to a size (a new slot
    /// after the last, or one a ring overwrites) and uploads `scene`'s training list, keeping
    /// the normalisation, the parameters, the optimiser and the recorded programs: one run of
    /// the upload program per chunk, nothing created. Only that slot's renders are stale.
    pub fn set_frame(&mut self, slot: u32, frame: &crate::data::scene::Frame, scene: &Scene) -> Result<()> {
        let cap = self.capacity;
        let max_pixels = u64::from(cap.max_size.0) * u64::from(cap.max_size.1);
        if cap.pixels < u64::from(cap.frames) * max_pixels {
            return Err(Error::State("this scene was sized for its frames exactly: it takes no frame later".into()));
        }
        if slot as usize > self.frames.len() || slot >= cap.frames {
            return Err(Error::Config(format!("no frame slot {slot} ({} frames)", self.frames.len())));
        }
        let train = train_list(scene)?;
        self.write_frame(slot, frame, self.slot_first(slot, 0))?;
        self.write_train(&train)?;
        self.rendered.frame_changed(slot);
        Ok(())
    }

    /// First pixel of slot `slot`: slots of the largest frame's size where the capacity holds
    /// one per frame (any frame fits any slot, as a ring needs), else `packed` (right after the
    /// frames before it, in a scene sized exactly for its frames).
    fn slot_first(&self, slot: u32, packed: u64) -> u64 {
        let cap = self.capacity;
        let max_pixels = u64::from(cap.max_size.0) * u64::from(cap.max_size.1);
        if cap.pixels >= u64::from(cap.frames) * max_pixels {
            u64::from(slot) * max_pixels
        } else {
            packed
        }
    }

    /// Uploads one frame's camera words, RGBA8 pixels (as loaded: sRGB-encoded) and z-depth
    /// (0 = none) into slot `slot` from pixel `first` on, chunk by chunk through the upload
    /// program.
    fn write_frame(&mut self, slot: u32, f: &crate::data::scene::Frame, first: u64) -> Result<()> {
        let (mw, mh) = self.capacity.max_size;
        if f.image.width > mw || f.image.height > mh {
            return Err(Error::Config(format!(
                "frame {} is {}x{}, larger than the scene's maximum {mw}x{mh}",
                f.stem, f.image.width, f.image.height
            )));
        }
        let n = f.image.pixels();
        let camera = sample_rays::camera_words(&f.intrinsics, &f.pose, first as u32);
        let chunk = self.upload_push.chunk as usize;
        let pw = self.upload_push.pixel_words();
        let mut start = 0usize;
        loop {
            let count = (n - start).min(chunk);
            let m = self.arena.mapped_mut(self.ids.staging)?;
            let header = [slot, (first as usize + start) as u32, count as u32, 0];
            put_words(m, 0, header.iter().copied());
            put_words(m, frame_upload::HEADER, camera.iter().map(|v| v.to_bits()));
            let px = f.image.data[3 * start..3 * (start + count)].chunks_exact(3).map(|c| {
                let b = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u32;
                b(c[0]) | (b(c[1]) << 8) | (b(c[2]) << 16) | (255 << 24)
            });
            put_words(m, pw, px);
            let z = |z: f32| if z.is_finite() && z > 0.0 { z } else { 0.0 };
            match &f.depth {
                Some(d) => put_words(m, pw + chunk, d[start..start + count].iter().map(|&v| z(v).to_bits())),
                None => put_words(m, pw + chunk, std::iter::repeat_n(0, count)),
            }
            self.upload_program.run()?;
            start += count;
            if start >= n {
                break;
            }
        }
        let entry = (f.image.width, f.image.height, first as u32);
        match self.frames.get_mut(slot as usize) {
            Some(e) => *e = entry,
            None => self.frames.push(entry),
        }
        Ok(())
    }

    /// Uploads the training list (its count, then the frames' indices).
    fn write_train(&mut self, train: &[u32]) -> Result<()> {
        let m = self.arena.mapped_mut(self.ids.staging)?;
        put_words(m, 0, [frame_upload::NO_SLOT, 0, 0, train.len() as u32 + 1].into_iter());
        let list = std::iter::once(train.len() as u32).chain(train.iter().copied());
        put_words(m, frame_upload::HEADER + sample_rays::CAM, list);
        self.upload_program.run()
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

/// The training frames of `scene`, by index (at least one).
fn train_list(scene: &Scene) -> Result<Vec<u32>> {
    let train: Vec<u32> =
        scene.frames.iter().enumerate().filter(|(_, f)| f.split == Split::Train).map(|(i, _)| i as u32).collect();
    if train.is_empty() {
        return Err(Error::Data {
            file: scene.root.display().to_string(),
            field: "split".into(),
            msg: "no training frames".into(),
        });
    }
    Ok(train)
}

/// Writes little-endian words into mapped memory from word `at` on.
fn put_words(m: &mut [u8], at: usize, words: impl Iterator<Item = u32>) {
    for (k, w) in words.enumerate() {
        let b = 4 * (at + k);
        m[b..b + 4].copy_from_slice(&w.to_le_bytes());
    }
}
