//! A scene on the GPU: the one place that declares every buffer of a fit (sized from the
//! config and the frames, checked against the budget before anything is allocated), binds
//! every kernel once, and records the training and rendering programs.

use super::config::FitConfig;
use crate::data::scene::{Scene, Split};
use crate::error::{Error, Result};
use crate::gpu::{Arena, BoundKernel, BufferId, BufferKind, BufferSlice, Context, MemoryPlan, Program, Recorder};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::kernels::render_loss::{RayOut, RAY_GRAD, RAY_IN, RAY_OUT, SAMPLE_GRAD, SAMPLE_IN};
use crate::kernels::{
    self, field_color_input as k_cin, field_color_input_backward as k_cinb, field_head as k_head,
    field_head_backward as k_headb, hash_encode as k_enc, hash_encode_backward as k_encb, occupancy_update as k_occ,
    optim_schedule, reduce_partials, render_loss as k_rl, sample_rays as k_rays, PushConstants,
};
use crate::model::FieldLayout;
use crate::network::{Adam, AdamBuffers, Mlp, MlpBuffers};
use std::sync::Arc;

const F32: u64 = 4;

/// Where the scene sits for the sampler: contraction centre and radius, sample range.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalization {
    /// Contraction centre (scene units).
    pub centre: [f64; 3],
    /// Inner radius: linear sampling and encoding inside, contracted outside.
    pub radius: f64,
    /// First sample distance.
    pub near: f64,
    /// Last sample distance; the medium continues analytically beyond.
    pub far: f64,
}

impl Normalization {
    /// From the camera path and the depth maps: centre = mean camera position; radius = the
    /// path's half extent plus the median measured ray distance; without depth, three times the
    /// path's half extent (scenes in arbitrary units, e.g. COLMAP's, then still get a radius of
    /// their own scale). near = 1% of the radius, far = 20 radii.
    pub fn of(scene: &Scene) -> Normalization {
        let n = scene.frames.len().max(1) as f64;
        let mut centre = [0.0; 3];
        for f in &scene.frames {
            for (a, c) in centre.iter_mut().enumerate() {
                *c += f.pose[a][3] / n;
            }
        }
        let spread = scene
            .frames
            .iter()
            .map(|f| (0..3).map(|a| (f.pose[a][3] - centre[a]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        let mut depths: Vec<f32> =
            scene.frames.iter().filter_map(|f| f.depth.as_ref()).flatten().copied().filter(|d| *d > 0.0).collect();
        let median = if depths.is_empty() {
            // A single camera (or cameras at one spot) gives no scale at all: one unit.
            if spread > 0.0 {
                2.0 * spread
            } else {
                1.0
            }
        } else {
            let k = depths.len() / 2;
            depths.select_nth_unstable_by(k, f32::total_cmp);
            f64::from(depths[k])
        };
        let radius = (spread + median).max(1e-3);
        Normalization { centre, radius, near: 0.01 * radius, far: 20.0 * radius }
    }
}

/// How many frames and pixels a scene's buffers hold: the fixed size a scene is created with.
/// One camera slot more than `frames` is reserved for rendering new poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Frames.
    pub frames: u32,
    /// Pixels of all frames together.
    pub pixels: u64,
    /// Largest width and height of one frame (and of a rendered new camera).
    pub max_size: (u32, u32),
}

impl Capacity {
    /// Exactly what `scene` needs.
    pub fn of(scene: &Scene) -> Capacity {
        let w = scene.frames.iter().map(|f| f.image.width).max().unwrap_or(1);
        let h = scene.frames.iter().map(|f| f.image.height).max().unwrap_or(1);
        Capacity { frames: scene.frames.len() as u32, pixels: scene.pixel_count(), max_size: (w, h) }
    }

    /// `frames` frames of at most `width` x `height` pixels.
    pub fn frames_of(frames: u32, width: u32, height: u32) -> Capacity {
        Capacity { frames, pixels: u64::from(frames) * u64::from(width) * u64::from(height), max_size: (width, height) }
    }
}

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
    adam_m: BufferId,
    adam_v: BufferId,
    norm_partials: BufferId,
    state: BufferId,
    head_partials: BufferId,
    render_params: BufferId,
    occupancy: BufferId,
    staging: BufferId,
}

/// Everything of one scene on the GPU. Field order is drop order: programs and kernels first.
pub struct GpuScene {
    /// Training programs: `steps_per_submit` steps, and one step (for a budget's remainder).
    train: Option<(Program, Program)>,
    /// Render programs, recorded on first use of a fog scale (keyed by its bits) and reused for
    /// every chunk and frame after that.
    render: Vec<(u32, Program)>,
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
    n_train: u32,
    prior: [f64; 3],
    capacity: Capacity,
    /// Size of the camera in the new-camera slot, once set.
    new_camera: Option<(u32, u32)>,
    /// Parameters the buffers hold (the layout may use fewer: see [`GpuScene::set_medium`]).
    param_capacity: u32,
    /// The optimiser's step counter as last read back.
    steps_done: u32,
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
}

impl GpuScene {
    /// Plans every buffer for `scene` under `config` (no allocation).
    pub fn plan(scene: &Scene, config: &FitConfig) -> Result<(MemoryPlan, FieldLayout)> {
        Self::plan_capacity(Capacity::of(scene), config)
    }

    /// The configuration with the capacity reduced until a scene of `cap` fits the memory
    /// budget: the hash table halves (down to 2^12 entries per level), then the batch halves
    /// (down to 256 rays). Returns it with what was changed (empty when it fitted as asked),
    /// or the over-budget error of the smallest one tried.
    pub fn fit_to_budget(cap: Capacity, config: &FitConfig) -> Result<(FitConfig, Vec<String>)> {
        let mut c = *config;
        let mut changes = Vec::new();
        loop {
            let (plan, _) = Self::plan_capacity(cap, &c)?;
            let needed = plan.total_bytes();
            if needed <= c.memory_budget {
                return Ok((c, changes));
            }
            if c.field.grid.log2_table > 12 {
                c.field.grid.log2_table -= 1;
                changes.push(format!("hash table 2^{} entries per level", c.field.grid.log2_table));
            } else if c.rays_per_step >= 512 {
                c.rays_per_step = (c.rays_per_step / 2).div_ceil(64) * 64;
                changes.push(format!("{} rays per step", c.rays_per_step));
            } else {
                return Err(Error::OverBudget {
                    needed,
                    budget: c.memory_budget,
                    largest: format!("even at the smallest capacity tried ({})", changes.join(", ")),
                });
            }
        }
    }

    /// Plans every buffer for a scene of `cap` under `config` (no allocation).
    pub fn plan_capacity(cap: Capacity, config: &FitConfig) -> Result<(MemoryPlan, FieldLayout)> {
        config.validate()?;
        if cap.frames == 0 || cap.pixels == 0 {
            return Err(Error::Config("a scene needs room for at least one frame of one pixel".into()));
        }
        let layout = config.field.layout()?;
        let (r, s) = (u64::from(config.rays_per_step), u64::from(config.samples_per_ray));
        let n = r * s;
        let pixels = cap.pixels;
        let frames = u64::from(cap.frames);
        let p = u64::from(layout.param_floats) * F32;
        let mut plan = MemoryPlan::new();
        plan.add("data.cameras", (frames + 1) * k_rays::CAM as u64 * F32, BufferKind::Storage)?;
        plan.add("data.pixels", pixels * 4, BufferKind::Storage)?;
        plan.add("data.depth", pixels * F32, BufferKind::Storage)?;
        plan.add("data.train_frames", frames * 4, BufferKind::Storage)?;
        plan.add("batch.samples", n * SAMPLE_IN as u64 * F32, BufferKind::Storage)?;
        plan.add("batch.rays", r * RAY_IN as u64 * F32, BufferKind::Storage)?;
        plan.add("batch.positions", n * 3 * F32, BufferKind::Storage)?;
        plan.add("batch.dirs", r * 4 * F32, BufferKind::Storage)?;
        plan.add("batch.sample_grads", n * SAMPLE_GRAD as u64 * F32, BufferKind::Storage)?;
        plan.add("batch.ray_out", r * RAY_OUT as u64 * F32, BufferKind::Storage)?;
        plan.add("batch.ray_grads", r * RAY_GRAD as u64 * F32, BufferKind::Storage)?;
        plan.add("batch.render_params", k_rays::RENDER_PARAMS_BYTES, BufferKind::Storage)?;
        // Without cleared sampling the sampler still binds the grid: one cell, never read.
        let cells = u64::from(config.occupancy_res()).pow(3).max(1);
        plan.add("field.occupancy", cells * F32, BufferKind::Storage)?;
        plan.add("field.grid_levels", layout.levels.len() as u64 * 16, BufferKind::Storage)?;
        plan.add("field.params", p, BufferKind::StorageUniform)?;
        plan.add("field.grads", p, BufferKind::Storage)?;
        plan.add("field.adam_m", p, BufferKind::Storage)?;
        plan.add("field.adam_v", p, BufferKind::Storage)?;
        plan.add("optim.norm_partials", AdamBuffers::NORM_PARTIALS_BYTES, BufferKind::Storage)?;
        plan.add("optim.state", optim_schedule::STATE_BYTES, BufferKind::Storage)?;
        plan.add(
            "field.head_partials",
            u64::from(kernels::groups_for(n as u32, k_headb::WG)) * u64::from(k_headb::PARTIAL_FLOATS) * F32,
            BufferKind::Storage,
        )?;
        Mlp::plan(&mut plan, "density", &layout.density, n as u32, GradReduce::Partials)?;
        Mlp::plan(&mut plan, "color", &layout.color, n as u32, GradReduce::Partials)?;
        let readback = r * RAY_OUT as u64 * F32 + optim_schedule::STATE_BYTES;
        plan.add("staging", readback.max(4 << 20), BufferKind::Staging)?;
        Ok((plan, layout))
    }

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
        let (plan, layout) = Self::plan_capacity(cap, config)?;
        let arena = Arena::new(ctx, plan, config.memory_budget)?;
        let id = |a: &Arena, n: &str| a.id(n);
        let ids = Ids {
            cameras: id(&arena, "data.cameras")?,
            pixels: id(&arena, "data.pixels")?,
            depth: id(&arena, "data.depth")?,
            train_frames: id(&arena, "data.train_frames")?,
            samples: id(&arena, "batch.samples")?,
            rays: id(&arena, "batch.rays")?,
            positions: id(&arena, "batch.positions")?,
            dirs: id(&arena, "batch.dirs")?,
            sample_grads: id(&arena, "batch.sample_grads")?,
            ray_out: id(&arena, "batch.ray_out")?,
            ray_grads: id(&arena, "batch.ray_grads")?,
            levels: id(&arena, "field.grid_levels")?,
            params: id(&arena, "field.params")?,
            grads: id(&arena, "field.grads")?,
            adam_m: id(&arena, "field.adam_m")?,
            adam_v: id(&arena, "field.adam_v")?,
            norm_partials: id(&arena, "optim.norm_partials")?,
            state: id(&arena, "optim.state")?,
            head_partials: id(&arena, "field.head_partials")?,
            render_params: id(&arena, "batch.render_params")?,
            occupancy: id(&arena, "field.occupancy")?,
            staging: id(&arena, "staging")?,
        };

        let (r, s) = (config.rays_per_step, config.samples_per_ray);
        let n = r * s;
        let sl = |id: BufferId| arena.slice(id);
        let mlp_buffers = |name: &str| -> Result<MlpBuffers> {
            let g = |k: &str| arena.id(&format!("{name}.{k}")).map(|i| arena.slice(i));
            Ok(MlpBuffers {
                input: g("input")?,
                d_input: g("d_input")?,
                acts: g("acts")?,
                act_grads: g("act_grads")?,
                params: sl(ids.params),
                param_grads: sl(ids.grads),
                partials: g("wgrad_partials")?,
            })
        };
        let density = Mlp::new(
            ctx,
            layout.density.clone(),
            n,
            layout.density_offset,
            GradReduce::Partials,
            mlp_buffers("density")?,
        )?;
        let color =
            Mlp::new(ctx, layout.color.clone(), n, layout.color_offset, GradReduce::Partials, mlp_buffers("color")?)?;
        let adam = Adam::new(ctx, config.adam, layout.param_floats, &adam_buffers(&arena, &ids))?;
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
        let medium = layout.config.medium;
        let bind = |decl, spec: &[i32], slices: &[BufferSlice], label| -> Result<BoundKernel> {
            BoundKernel::new(ctx, ctx.pipeline(decl, spec)?, slices, label)
        };
        let ray_bindings = k_rays::Bindings {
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
        }
        .slices();
        let head_bindings = k_head::Bindings {
            d_out,
            c_out,
            params: sl(ids.params),
            samples: sl(ids.samples),
            rays: sl(ids.rays),
            pos: sl(ids.positions),
        }
        .slices();
        let head_backward_bindings = k_headb::Bindings {
            d_out,
            sample_grads: sl(ids.sample_grads),
            ray_grads: sl(ids.ray_grads),
            params: sl(ids.params),
            c_grads,
            d_grads,
            partials: sl(ids.head_partials),
            pos: sl(ids.positions),
            grads: sl(ids.grads),
        }
        .slices();
        let (head, head_backward) = medium_kernels(ctx, s, medium, &head_bindings, &head_backward_bindings)?;
        let occ_res = config.occupancy_res();
        let occ_bindings = k_occ::Bindings {
            positions: sl(ids.positions),
            density_out: d_out,
            grid: sl(ids.occupancy),
            optim_state: sl(ids.state),
        }
        .slices();
        let occupancy = if occ_res > 0 {
            Some((
                bind(&k_occ::DECL, &k_occ::spec(occ_res, k_occ::MODE_POINTS), &occ_bindings, "occupancy_update")?,
                bind(&k_occ::DECL, &k_occ::spec(occ_res, k_occ::MODE_UPDATE), &occ_bindings, "occupancy_update")?,
            ))
        } else {
            None
        };
        let kernels = Kernels {
            occupancy,
            sample_train: bind(
                &k_rays::DECL,
                &k_rays::spec(s, k_rays::MODE_TRAIN, linear, config.occupancy_res()),
                &ray_bindings,
                "sample_rays",
            )?,
            sample_render: bind(
                &k_rays::DECL,
                &k_rays::spec(s, k_rays::MODE_RENDER, linear, config.occupancy_res()),
                &ray_bindings,
                "sample_rays",
            )?,
            encode: bind(
                &k_enc::DECL,
                &k_enc::spec(&layout),
                &k_enc::Bindings {
                    pos: sl(ids.positions),
                    levels: sl(ids.levels),
                    params: sl(ids.params),
                    enc: density.buffers().input,
                }
                .slices(),
                "hash_encode",
            )?,
            encode_backward: bind(
                k_encb::decl(ctx.caps().float32_atomic_add),
                &k_encb::spec(&layout),
                &k_encb::Bindings {
                    pos: sl(ids.positions),
                    levels: sl(ids.levels),
                    d_enc: density.buffers().d_input,
                    grads: sl(ids.grads),
                }
                .slices(),
                "hash_encode_backward",
            )?,
            color_input: bind(
                &k_cin::DECL,
                &k_cin::spec(layout.config.geo_features, s, layout.config.view_dependent),
                &k_cin::Bindings { d_out, dirs: sl(ids.dirs), c_in: color.buffers().input }.slices(),
                "field_color_input",
            )?,
            color_input_backward: bind(
                &k_cinb::DECL,
                &k_cinb::spec(layout.config.geo_features),
                &k_cinb::Bindings { c_din: color.buffers().d_input, d_grads }.slices(),
                "field_color_input_backward",
            )?,
            head,
            head_backward,
            render_loss: bind(
                &k_rl::DECL,
                &k_rl::spec(s),
                &k_rl::Bindings {
                    samples: sl(ids.samples),
                    rays: sl(ids.rays),
                    sample_grads: sl(ids.sample_grads),
                    ray_out: sl(ids.ray_out),
                    ray_grads: sl(ids.ray_grads),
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
        };
        let param_capacity = layout.param_floats;
        let mut gs = GpuScene {
            train: None,
            render: Vec::new(),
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
            n_train: 0,
            prior: [0.0; 3],
            capacity: cap,
            new_camera: None,
            param_capacity,
            steps_done: 0,
        };
        let table = k_enc::level_table(&gs.layout.levels, 0);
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
        let cap = self.capacity;
        let bad = |m: String| Err(Error::Config(m));
        if scene.frames.len() as u64 > u64::from(cap.frames) || scene.pixel_count() > cap.pixels {
            return bad(format!(
                "{} frames of {} pixels do not fit a scene made for {} frames of {} pixels",
                scene.frames.len(),
                scene.pixel_count(),
                cap.frames,
                cap.pixels
            ));
        }
        if let Some(f) = scene.frames.iter().find(|f| f.image.width > cap.max_size.0 || f.image.height > cap.max_size.1)
        {
            return bad(format!(
                "frame {} is {}x{}, larger than the scene's maximum {}x{}",
                f.stem, f.image.width, f.image.height, cap.max_size.0, cap.max_size.1
            ));
        }
        // Frames: cameras, RGBA8 pixels (as loaded: sRGB-encoded), z-depth (0 = none).
        let mut cams = Vec::new();
        let mut pixels: Vec<u8> = Vec::new();
        let mut depth: Vec<f32> = Vec::new();
        let mut frames = Vec::new();
        let mut train = Vec::new();
        for (i, f) in scene.frames.iter().enumerate() {
            let first = (pixels.len() / 4) as u32;
            cams.extend_from_slice(&k_rays::camera_words(&f.intrinsics, &f.pose, first));
            for px in f.image.data.chunks_exact(3) {
                pixels.extend(px.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
                pixels.push(255);
            }
            match &f.depth {
                Some(d) => depth.extend(d.iter().map(|&z| if z.is_finite() && z > 0.0 { z } else { 0.0 })),
                None => depth.extend(std::iter::repeat_n(0.0, f.image.pixels())),
            }
            frames.push((f.image.width, f.image.height, first));
            if f.split == Split::Train {
                train.push(i as u32);
            }
        }
        if train.is_empty() {
            return Err(Error::Data {
                file: scene.root.display().to_string(),
                field: "split".into(),
                msg: "no training frames".into(),
            });
        }
        self.upload(self.ids.cameras, &cams.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        self.upload(self.ids.pixels, &pixels)?;
        self.upload(self.ids.depth, &depth.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        self.upload(self.ids.train_frames, &train.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
        self.norm = Normalization::of(scene);
        self.frames = frames;
        self.n_train = train.len() as u32;
        self.train = None;
        self.render.clear();
        Ok(())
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
        self.render.clear();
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
        (self.kernels.head, self.kernels.head_backward) = medium_kernels(&ctx, s, medium, &head, &head_backward)?;
        self.adam = Adam::new(&ctx, self.config.adam, layout.param_floats, &adam_buffers(&self.arena, &self.ids))?;
        self.config.field = field;
        self.layout = layout;
        self.train = None;
        self.render.clear();
        Ok(())
    }

    /// Zeroes gradients, moments and the optimiser state.
    pub fn clear_optimizer(&mut self) -> Result<()> {
        let slices: Vec<_> = [self.ids.grads, self.ids.adam_m, self.ids.adam_v, self.ids.state, self.ids.occupancy]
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

    fn sampler_push(&self, seed: u32) -> k_rays::Push {
        let n = &self.norm;
        k_rays::Push {
            rays: self.config.rays_per_step,
            seed,
            n_train: self.n_train,
            near: n.near as f32,
            far: n.far as f32,
            radius: n.radius as f32,
            centre_x: n.centre[0] as f32,
            centre_y: n.centre[1] as f32,
            centre_z: n.centre[2] as f32,
        }
    }

    fn record_forward(&self, rec: &mut Recorder<'_>, head: &BoundKernel, fog_scale: f32) -> Result<()> {
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let n = r * s;
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        let d_stride = self.layout.density.shape.out_padded();
        let c_stride = self.layout.color.shape.out_padded();
        rec.dispatch(
            &self.kernels.encode,
            k_enc::Push { points: n, out_stride: self.layout.density.shape.in_padded() }.bytes(),
            g(k_enc::WG),
        )?;
        self.density.record_forward(rec, n)?;
        rec.dispatch(
            &self.kernels.color_input,
            k_cin::Push { samples: n, d_stride, in_stride: self.layout.color.shape.in_padded() }.bytes(),
            g(k_cin::WG),
        )?;
        self.color.record_forward(rec, n)?;
        let push = k_head::Push {
            samples: n,
            d_stride,
            c_stride,
            medium_offset: self.layout.medium_offset,
            fog_scale,
            grid_offset: self.layout.medium_grid_offset,
            grid: self.layout.config.medium_grid,
        };
        rec.dispatch(head, push.bytes(), g(k_head::WG))?;
        let rl = k_rl::Push::new(r, 1.0 / r as f32, &self.config.loss, self.airlight_prior());
        rec.dispatch(&self.kernels.render_loss, rl.bytes(), [kernels::groups_for(r, k_rl::WG), 1, 1])
    }

    /// The global airlight prior c_p0 used by the airlight loss (set by the fit).
    pub fn airlight_prior(&self) -> [f64; 3] {
        self.prior
    }

    fn record_step(&self, rec: &mut Recorder<'_>) -> Result<()> {
        let (r, s) = (self.config.rays_per_step, self.config.samples_per_ray);
        let n = r * s;
        let g = |wg| [kernels::groups_for(n, wg), 1, 1];
        rec.dispatch(
            &self.kernels.sample_train,
            self.sampler_push(self.config.seed as u32).bytes(),
            [kernels::groups_for(r, k_rays::WG), 1, 1],
        )?;
        self.record_forward(rec, &self.kernels.head, 1.0)?;
        let d_stride = self.layout.density.shape.out_padded();
        let c_stride = self.layout.color.shape.out_padded();
        let push = k_headb::Push {
            samples: n,
            d_stride,
            c_stride,
            medium_offset: self.layout.medium_offset,
            grid_offset: self.layout.medium_grid_offset,
            grid: self.layout.config.medium_grid,
        };
        rec.dispatch(&self.kernels.head_backward, push.bytes(), g(k_headb::WG))?;
        let groups = kernels::groups_for(n, k_headb::WG);
        let push = reduce_partials::Push {
            count: k_headb::PARTIAL_FLOATS,
            chunks: groups,
            dst_offset: self.layout.medium_offset,
        };
        rec.dispatch(&self.kernels.reduce_head, push.bytes(), [1, 1, 1])?;
        self.color.record_backward(rec, n, true)?;
        rec.dispatch(
            &self.kernels.color_input_backward,
            k_cinb::Push { samples: n, d_stride, in_stride: self.layout.color.shape.in_padded() }.bytes(),
            g(k_cinb::WG),
        )?;
        self.density.record_backward(rec, n, true)?;
        rec.dispatch(
            &self.kernels.encode_backward,
            k_encb::Push { points: n, in_stride: self.layout.density.shape.in_padded() }.bytes(),
            g(k_encb::WG),
        )?;
        self.adam.record_step(rec)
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

/// `field_head` and `field_head_backward` for a medium model (at creation and on a change of
/// model, which re-binds only these).
fn medium_kernels(
    ctx: &Arc<Context>,
    samples: u32,
    medium: crate::model::MediumKind,
    head: &[BufferSlice],
    head_backward: &[BufferSlice],
) -> Result<(BoundKernel, BoundKernel)> {
    Ok((
        BoundKernel::new(ctx, ctx.pipeline(&k_head::DECL, &k_head::spec(samples, medium))?, head, "field_head")?,
        BoundKernel::new(
            ctx,
            ctx.pipeline(k_headb::decl(ctx.caps().float32_atomic_add), &k_headb::spec(samples, medium))?,
            head_backward,
            "field_head_backward",
        )?,
    ))
}

/// What one submit of training steps reports (read from mapped memory: no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Mean weighted loss of the batch of the last step.
    pub loss: f64,
    /// Mean foggy photometric MSE of that batch.
    pub rgb_mse: f64,
    /// Optimiser state after the submit.
    pub state: optim_schedule::State,
}

impl GpuScene {
    /// Records the training programs (once; later calls keep them): an occupancy update, then
    /// `steps_per_submit` steps (or one step), then copies of the last batch's ray outputs and
    /// the optimiser state to the staging buffer.
    pub fn prepare_training(&mut self) -> Result<()> {
        if self.train.is_some() {
            return Ok(());
        }
        let out = self.arena.slice(self.ids.ray_out);
        let state = self.arena.slice(self.ids.state).sub(0, optim_schedule::STATE_BYTES);
        let staging = self.arena.slice(self.ids.staging);
        let record = |k: u32| {
            Program::record(&self.ctx, 64 * k + 16, true, |rec| {
                self.record_occupancy(rec)?;
                for _ in 0..k {
                    self.record_step(rec)?;
                }
                rec.copy(out, staging.sub(0, out.range), "readback")?;
                rec.copy(state, staging.sub(out.range, state.range), "readback")
            })
        };
        self.train = Some((record(self.config.steps_per_submit)?, record(1)?));
        Ok(())
    }

    /// Cells of the occupancy grid (0 without cleared sampling).
    pub fn occupancy_cells(&self) -> usize {
        (self.config.occupancy_res() as usize).pow(3)
    }

    /// One occupancy update (once per submit, before its steps): the density MLP at a jittered
    /// point per cell, folded into the grid. Uses the batch's buffers, which the steps after it
    /// overwrite.
    fn record_occupancy(&self, rec: &mut Recorder<'_>) -> Result<()> {
        let Some((points, update)) = &self.kernels.occupancy else { return Ok(()) };
        let cells = self.occupancy_cells() as u32;
        let push = k_occ::Push {
            d_stride: self.layout.density.shape.out_padded(),
            warmup: self.config.occupancy_warmup,
            decay: k_occ::DECAY,
        };
        let g = |wg| [kernels::groups_for(cells, wg), 1, 1];
        rec.dispatch(points, push.bytes(), g(k_occ::WG))?;
        rec.dispatch(
            &self.kernels.encode,
            k_enc::Push { points: cells, out_stride: self.layout.density.shape.in_padded() }.bytes(),
            g(k_enc::WG),
        )?;
        self.density.record_forward(rec, cells)?;
        rec.dispatch(update, push.bytes(), g(k_occ::WG))
    }

    /// Runs one submit of `steps_per_submit` training steps (`single`: of one step, for the
    /// remainder of a step budget) and reports. Allocates nothing.
    pub fn run_steps(&mut self, single: bool) -> Result<StepReport> {
        let (many, one) = self.train.as_mut().ok_or_else(|| Error::Config("prepare_training was not called".into()))?;
        if single { one } else { many }.run()?;
        let r = self.config.rays_per_step as usize;
        let m = self.arena.mapped(self.ids.staging)?;
        let (mut loss, mut mse) = (0.0f64, 0.0f64);
        for ray in m[..r * RAY_OUT * 4].chunks_exact(RAY_OUT * 4).map(RayOut::from_le_bytes) {
            loss += f64::from(ray.loss);
            mse += f64::from(ray.loss_rgb);
        }
        let sb = r * RAY_OUT * 4;
        let state = optim_schedule::State::from_bytes(&m[sb..sb + optim_schedule::STATE_BYTES as usize]);
        self.steps_done = state.step;
        Ok(StepReport { loss: loss / r as f64, rgb_mse: mse / r as f64, state })
    }

    /// Per-kernel GPU time of the last training submit.
    pub fn training_timings(&self) -> Vec<crate::gpu::KernelTiming> {
        self.train.as_ref().map(|p| p.0.timings()).unwrap_or_default()
    }

    /// Places a new camera in the slot reserved for it (after the frames' slots); render it with
    /// [`GpuScene::render_into`] at index [`GpuScene::new_camera_slot`].
    pub fn set_new_camera(
        &mut self,
        intr: &crate::data::camera::Intrinsics,
        pose: &crate::data::camera::Pose,
    ) -> Result<()> {
        let (mw, mh) = self.capacity.max_size;
        if intr.width == 0 || intr.height == 0 || intr.width > mw || intr.height > mh {
            return Err(Error::Config(format!(
                "a new camera of {}x{} does not fit the scene's maximum {mw}x{mh}",
                intr.width, intr.height
            )));
        }
        crate::data::camera::check_pose(pose).map_err(Error::Config)?;
        // The renderer reads (and ignores) a pixel per ray: point it at the first frame's.
        let words = k_rays::camera_words(intr, pose, 0);
        let at = u64::from(self.new_camera_slot()) * k_rays::CAM as u64 * F32;
        let dst = self.arena.slice(self.ids.cameras).sub(at, k_rays::CAM as u64 * F32);
        let bytes: Vec<u8> = words.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.arena.upload(self.ids.staging, dst, &bytes)?;
        self.new_camera = Some((intr.width, intr.height));
        Ok(())
    }

    /// Camera index of the new-camera slot.
    pub fn new_camera_slot(&self) -> u32 {
        self.capacity.frames
    }

    /// Renders every pixel of camera `index` (a frame, or [`GpuScene::new_camera_slot`]) with
    /// the medium scaled by `fog_scale`, handing `sink` each pixel's index and its ray outputs
    /// decoded straight from mapped memory (nothing allocated per chunk).
    pub fn render_into(&mut self, index: u32, fog_scale: f32, sink: &mut dyn FnMut(usize, &RayOut)) -> Result<()> {
        let (w, h) = if index == self.new_camera_slot() {
            self.new_camera.ok_or_else(|| Error::Config("no new camera was set".into()))?
        } else {
            let (w, h, _) =
                *self.frames.get(index as usize).ok_or_else(|| Error::Config(format!("no frame {index}")))?;
            (w, h)
        };
        let r = self.config.rays_per_step;
        let total = w * h;
        let out = self.arena.slice(self.ids.ray_out);
        let staging = self.arena.slice(self.ids.staging);
        // The chunk's render parameters sit in the staging buffer after the readback region.
        let params_at = (out.range + optim_schedule::STATE_BYTES).div_ceil(256) * 256;
        let key = fog_scale.to_bits();
        if !self.render.iter().any(|(k, _)| *k == key) {
            let params = self.arena.slice(self.ids.render_params);
            let push = self.sampler_push(0);
            let prog = Program::record(&self.ctx, 32, false, |rec| {
                rec.copy(staging.sub(params_at, params.range), params, "render_params")?;
                rec.dispatch(&self.kernels.sample_render, push.bytes(), [kernels::groups_for(r, k_rays::WG), 1, 1])?;
                self.record_forward(rec, &self.kernels.head, fog_scale)?;
                rec.copy(out, staging.sub(0, out.range), "readback")
            })?;
            self.render.push((key, prog));
        }
        let slot = self.render.iter().position(|(k, _)| *k == key).unwrap_or(0);
        let mut first = 0u32;
        while first < total {
            let p = params_at as usize;
            self.arena.mapped_mut(self.ids.staging)?[p..p + 16].copy_from_slice(&k_rays::render_params(index, first));
            self.render[slot].1.run()?;
            let m = self.arena.mapped(self.ids.staging)?;
            let n = (total - first).min(r) as usize;
            for (ray, bytes) in m.chunks_exact(RAY_OUT * 4).take(n).enumerate() {
                sink(first as usize + ray, &RayOut::from_le_bytes(bytes));
            }
            first += r;
        }
        Ok(())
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

/// The trainable state of a scene: parameters, Adam moments and the optimiser state words.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Parameters.
    pub params: Vec<f32>,
    /// First moments.
    pub adam_m: Vec<f32>,
    /// Second moments.
    pub adam_v: Vec<f32>,
    /// Optimiser state, `optim_schedule::STATE_BYTES` bytes.
    pub state: Vec<u8>,
    /// The occupancy grid of cleared sampling (empty without it).
    pub occupancy: Vec<f32>,
}

impl GpuScene {
    /// Downloads the trainable state.
    pub fn snapshot(&mut self) -> Result<Snapshot> {
        let n = self.layout.param_floats as usize;
        let st = self.ids.staging;
        let get = |a: &mut Arena, id: BufferId| {
            let s = a.slice(id);
            a.download_f32(st, s, n)
        };
        let params = get(&mut self.arena, self.ids.params)?;
        let adam_m = get(&mut self.arena, self.ids.adam_m)?;
        let adam_v = get(&mut self.arena, self.ids.adam_v)?;
        let mut state = vec![0u8; optim_schedule::STATE_BYTES as usize];
        let src = self.arena.slice(self.ids.state).sub(0, optim_schedule::STATE_BYTES);
        self.arena.download(st, src, &mut state)?;
        let cells = self.occupancy_cells();
        let occupancy = if cells > 0 {
            let src = self.arena.slice(self.ids.occupancy);
            self.arena.download_f32(st, src, cells)?
        } else {
            Vec::new()
        };
        Ok(Snapshot { params, adam_m, adam_v, state, occupancy })
    }

    /// Uploads a trainable state (sizes must match this scene's layout).
    pub fn restore(&mut self, s: &Snapshot) -> Result<()> {
        let n = self.layout.param_floats as usize;
        if s.params.len() != n
            || s.adam_m.len() != n
            || s.adam_v.len() != n
            || s.state.len() != optim_schedule::STATE_BYTES as usize
            || s.occupancy.len() != self.occupancy_cells()
        {
            return Err(Error::Config("snapshot does not match the scene's parameter layout".into()));
        }
        let st = self.ids.staging;
        for (id, v) in [(self.ids.params, &s.params), (self.ids.adam_m, &s.adam_m), (self.ids.adam_v, &s.adam_v)] {
            let dst = self.arena.slice(id);
            self.arena.upload_f32(st, dst, v)?;
        }
        let dst = self.arena.slice(self.ids.state).sub(0, optim_schedule::STATE_BYTES);
        self.arena.upload(st, dst, &s.state)?;
        if !s.occupancy.is_empty() {
            let dst = self.arena.slice(self.ids.occupancy);
            self.arena.upload_f32(st, dst, &s.occupancy)?;
        }
        self.steps_done = optim_schedule::State::from_bytes(&s.state).step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_shrinks_to_the_budget_or_says_it_cannot() {
        let cap = Capacity::frames_of(12, 128, 80);
        let config = FitConfig::default();
        let (same, none) = GpuScene::fit_to_budget(cap, &config).unwrap();
        assert!(none.is_empty() && same == config, "the default fits 512 MiB as asked");
        let small = FitConfig { memory_budget: 40 << 20, ..config };
        let (c, changes) = GpuScene::fit_to_budget(cap, &small).unwrap();
        let (plan, _) = GpuScene::plan_capacity(cap, &c).unwrap();
        assert!(plan.total_bytes() <= 40 << 20 && !changes.is_empty(), "{changes:?}");
        assert!(c.field.grid.log2_table < config.field.grid.log2_table || c.rays_per_step < config.rays_per_step);
        let tiny = FitConfig { memory_budget: 1 << 20, ..config };
        let e = GpuScene::fit_to_budget(cap, &tiny).unwrap_err().to_string();
        assert!(e.contains("smallest capacity"), "{e}");
    }
}
