//! A fitting session: the one owner of a scene's frames, its GPU state, the priors computed
//! from the frames (once per change of frames), the medium choice and its reason, and the
//! memory-budget policy. The command line, the C ABI and the benchmark are thin adapters over
//! it, so that a fit is orchestrated in one place.
//!
//! Life of a session: [`Session::create`] allocates every device buffer for a [`Capacity`]
//! (nothing is allocated on the device afterwards); frames arrive by [`Session::add_frame`]
//! (or all at once, [`Session::from_scene`]); [`Session::fit`] prepares on first use after new
//! frames (uploads them, computes the priors, chooses the medium, starts the parameters) and
//! then continues the optimiser from where it stopped, call after call; frames added after a
//! fit join it (warm start: uploaded with the fit's normalisation, nothing reset) and render
//! without refitting; render, fog and save need a fit (or a loaded scene), and a loaded scene
//! renders but holds no frames to fit.

use super::gpu_scene::{Capacity, GpuScene};
use super::run::{
    check_frame, choose_medium_from, depth_from_haze, fog_from_geometry, measure_on_geometry, restart_medium,
    start_from_priors, train, upload_frames, Control, FitOutcome, FogEstimate, HazeReading, Horizon, Initialisation,
    Priors, Progress, TrainEnd, GEOMETRY_WARMUP_STEPS, HAZE_DEPTH_AGREEMENT, HAZE_DEPTH_MIN_OPTICAL_DEPTH,
};
use super::{FitConfig, LrSchedule, SavedCamera, SavedScene};
use crate::data::camera::{Intrinsics, Pose};
use crate::data::image::RgbImage;
use crate::data::scene::{look_at, Frame, Scene, Split};
use crate::error::{Error, Result};
use crate::gpu::{Context, MemoryPlan};
use crate::kernels::render_loss::RayOut;
use crate::model::MediumKind;
use crate::render::upsample::{bilinear, to_input_resolution, Fitted, Upsampled};
use crate::render::{z_depth, FrameRender, OBSERVATION_TAU};
use std::sync::Arc;

/// Frames rendered to measure the fog of a fit that did not start from a measurement (each
/// costs a render: 0.5 s for 128x80 on lavapipe).
pub const MEASURED_FOG_FRAMES: usize = 8;

/// Steps a fog measured after the warm-up is held at while the clear scene adapts to it.
pub const MEASURED_FOG_HOLD_STEPS: u32 = 60;

/// Pixels fitted at most (all frames of a capacity together) unless the caller says otherwise;
/// larger captures are fitted downscaled ([`fitted_downscale`]) and their outputs brought back
/// to the input resolution ([`Session::render_at_input`]). A fit of minutes samples far fewer
/// rays than this (a 60 s fit on lavapipe: ~100k), while every fitted pixel costs render time
/// for the outputs (a 30-frame 1920x1080 clip at the old 8 Mi limit, 1/3, spent over 20
/// minutes rendering them).
pub const MAX_FITTED_PIXELS: u64 = 1 << 20;

/// The smallest integer factor that shrinks `pixels` (all frames together) to at most
/// `max_pixels` ([`Frame::downscaled`]: each side divided by it).
pub fn fitted_downscale(pixels: u64, max_pixels: u64) -> u32 {
    let mut factor = 1u64;
    while pixels / (factor * factor) > max_pixels.max(1) {
        factor += 1;
    }
    u32::try_from(factor).unwrap_or(u32::MAX)
}

/// Which medium model a session fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Medium {
    /// Chosen from the frames' multi-view fog estimates at the first fit
    /// ([`super::choose_medium`]); the buffers are planned for the largest model.
    Auto,
    /// This one.
    Fixed(MediumKind),
}

/// What to do when the planned footprint exceeds the memory budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BudgetPolicy {
    /// Reduce the capacity until it fits ([`GpuScene::fit_to_budget`]: hash table, then
    /// batch), saying what changed: for capacities left at their defaults.
    Shrink,
    /// Refuse: for capacities the caller chose.
    Exact,
}

/// A session's plan before anything is allocated.
#[derive(Debug)]
pub struct Plan {
    /// The configuration the buffers are sized for (after the budget policy).
    pub config: FitConfig,
    /// Every device buffer, itemised.
    pub memory: MemoryPlan,
    /// What the budget policy changed, in order (empty when the capacity fitted as asked).
    pub changes: Vec<String>,
    /// Why the scene has this capacity, in words (report.json's `capacity_reason`).
    pub capacity_reason: String,
}

/// The capacity a fit learns with, in words: the hash grid, the networks and the batch.
pub fn capacity_text(c: &FitConfig) -> String {
    let (f, g) = (&c.field, &c.field.grid);
    format!(
        "{} levels of 2^{} entries x {} features ({}..{} cells per axis), networks {} wide ({} + {} hidden layers), {} rays x {} samples a step",
        g.levels,
        g.log2_table,
        g.features,
        g.base_resolution,
        g.max_resolution,
        f.width,
        f.density_hidden,
        f.color_hidden,
        c.rays_per_step,
        c.samples_per_ray
    )
}

/// Whether two configurations give the fit the same capacity ([`capacity_text`]'s parts).
fn same_capacity(a: &FitConfig, b: &FitConfig) -> bool {
    let (fa, fb) = (&a.field, &b.field);
    fa.grid == fb.grid
        && (fa.width, fa.density_hidden, fa.color_hidden, fa.geo_features)
            == (fb.width, fb.density_hidden, fb.color_hidden, fb.geo_features)
        && (a.rays_per_step, a.samples_per_ray) == (b.rays_per_step, b.samples_per_ray)
}

/// Why a fit of `requested` runs with `chosen` under `policy` ([`Plan::capacity_reason`]):
/// the default and why it is the default, or the caller's choice, and what the memory budget
/// took away.
fn capacity_reason(
    requested: &FitConfig,
    chosen: &FitConfig,
    changes: &[String],
    policy: BudgetPolicy,
    object_centric: bool,
) -> String {
    let default = same_capacity(requested, &FitConfig::default());
    let mib = chosen.memory_budget >> 20;
    let budget = match (policy, changes.is_empty()) {
        (BudgetPolicy::Shrink, false) => {
            format!(", reduced to fit the memory budget of {mib} MiB ({})", changes.join(", then "))
        }
        (BudgetPolicy::Shrink, true) => format!(", within the memory budget of {mib} MiB"),
        (BudgetPolicy::Exact, _) => format!(", checked against the memory budget of {mib} MiB, not reduced"),
    };
    let why = if default {
        ". The default because in 60 s fits of 30-frame 160x96 streets it was the best use of the time among the capacities measured (the foggy re-render 0.3-2.3 dB, the clear render 0.6-1.0 dB and depth 0.2-0.4 m better than 16 levels of 2^17 or networks 64 wide, which run half the steps; the dehazed output level; docs/bench/capacity_2026-12-24.md); it is not scaled with the time budget (not measured beyond 60 s, nor on a GPU)"
    } else {
        ""
    };
    let start = match (default, object_centric) {
        (true, true) => "the default grid and networks, with an object-centric capture's rays and samples",
        (true, false) => "the default",
        (false, _) => "as configured",
    };
    let sampling = if object_centric { OBJECT_CENTRIC_WHY } else { "" };
    format!("{}: {start}{budget}{why}{sampling}", capacity_text(chosen))
}

/// Rays and samples of a step for an object-centric capture ([`look_at`]) when the caller left
/// the default 1024 x 48: the same samples a step, twice as many a ray.
pub const OBJECT_CENTRIC_SAMPLING: (u32, u32) = (512, 96);

/// The occupancy grid (cells per axis) of the cleared sampling an object-centric capture takes.
pub const OBJECT_CENTRIC_GRID: u32 = 64;

const OBJECT_CENTRIC_WHY: &str = ". An object-centric capture takes 512 rays x 96 samples a step instead of 1024 x 48 (the same samples a step), with cleared sampling on a 64^3 occupancy grid: its cameras stand at the normalisation's radius from the subject, so samples uniform in contracted distance put most of a ray's on the air before the subject and on the room behind it. On instant-ngp's fox, 120 s, held-out re-render: 21.21 dB at 512 x 96 against 20.14 at 1024 x 48 (docs/bench/sampling_object_centric_2026-12-24.md); then 21.44 and 21.28 dB with the 64^3 grid against 20.64 and 20.76 without it and 20.75 with a 32^3 one, in one sitting (docs/bench/fox_occupancy_2026-12-25.md); on the generated streets (not object-centric) 512 x 96 was level with 1024 x 48, and the 64^3 grid gained on the clear street but not on the foggy ones, so driving clips keep uniform sampling";

/// `config` with [`OBJECT_CENTRIC_SAMPLING`] when `scene` is an object-centric capture
/// ([`look_at`]) and `config` has the default rays and samples, and with cleared sampling on an
/// [`OBJECT_CENTRIC_GRID`]^3 occupancy grid where it has the default sampler; None otherwise.
pub fn object_centric_sampling(scene: &Scene, config: &FitConfig) -> Option<FitConfig> {
    let d = FitConfig::default();
    let default = (config.rays_per_step, config.samples_per_ray) == (d.rays_per_step, d.samples_per_ray);
    let (rays_per_step, samples_per_ray) = OBJECT_CENTRIC_SAMPLING;
    let uniform = (config.cleared_sampling, config.occupancy_grid) == (d.cleared_sampling, d.occupancy_grid);
    let (cleared_sampling, occupancy_grid) =
        if uniform { (true, OBJECT_CENTRIC_GRID) } else { (config.cleared_sampling, config.occupancy_grid) };
    (default && look_at(scene).is_some()).then_some(FitConfig {
        rays_per_step,
        samples_per_ray,
        cleared_sampling,
        occupancy_grid,
        ..*config
    })
}

/// What to render.
#[derive(Debug, Clone, Copy)]
pub enum Target<'a> {
    /// A frame of the session, by index.
    Frame(usize),
    /// A new camera (rendered in the slot reserved for it; at most the capacity's size).
    Camera(&'a Intrinsics, &'a Pose),
}

/// One rendered pixel.
#[derive(Debug, Clone, Copy)]
pub struct Pixel {
    /// Row-major pixel index.
    pub index: usize,
    /// The ray's outputs (compositing space).
    pub out: RayOut,
    /// z-depth along the camera axis, scene units.
    pub z_depth: f32,
}

/// A scene being fitted (or a fitted one loaded from a file). Field order is drop order.
pub struct Session {
    gpu: GpuScene,
    scene: Scene,
    medium: Medium,
    reason: String,
    init: Option<Initialisation>,
    /// The priors of a fit that did not start from a measured sigma_p, kept until the warm-up
    /// has fitted a geometry to measure it on ([`Session::fit`]).
    unmeasured: Option<Priors>,
    /// The step up to which sigma_p is held at its measurement, and its log.
    held: Option<(u32, f32)>,
    /// Frames were added since the last preparation.
    dirty: bool,
    /// Frame slots written since the last preparation of a fitted session.
    changed: Vec<u32>,
    /// Whether a full session drops its oldest frame for a new one ([`Session::set_ring`]).
    ring: bool,
    /// The slot holding the oldest frame (frames are kept in slot order; 0 until the ring
    /// first wraps).
    oldest: usize,
    /// The saved scene it was loaded from, if loaded: cameras only, no pixels to fit, and
    /// saving gives it back (its render-only GPU state holds no optimiser state).
    loaded: Option<Box<SavedScene>>,
    changes: Vec<String>,
    capacity_reason: String,
    /// The frames as the caller gave them, when they are fitted shrunk
    /// ([`Session::set_input_downscale`]).
    input: Option<InputFrames>,
    /// Seconds spent in [`Session::prepare`] and [`Session::fit`] so far: a configured time
    /// budget (`FitConfig::time_limit_s`) is the whole fit's, over calls, and the learning
    /// rate's schedule ends with it.
    spent_s: f64,
}

/// The frames of a session as the caller gave them, when the fit sees them shrunk by an
/// integer factor: the outputs come back at their size ([`Session::render_at_input`]).
struct InputFrames {
    factor: u32,
    /// In slot order, as the fitted frames.
    frames: Vec<InputFrame>,
}

/// One frame as the caller gave it.
struct InputFrame {
    /// Its camera.
    intrinsics: Intrinsics,
    /// Its image (the fit has the depth, shrunk); none for a loaded scene's camera.
    image: Option<RgbImage>,
}

impl Session {
    /// Plans a session of `cap` under `config` without allocating: the medium's buffers (the
    /// largest model under [`Medium::Auto`]) and the budget policy. The one place both are
    /// decided, for every caller.
    pub fn plan(cap: Capacity, config: &FitConfig, medium: Medium, policy: BudgetPolicy) -> Result<Plan> {
        let mut c = *config;
        c.field.medium = match medium {
            Medium::Auto => MediumKind::Field,
            Medium::Fixed(m) => m,
        };
        let (c, changes) = match policy {
            BudgetPolicy::Shrink => GpuScene::fit_to_budget(cap, &c)?,
            BudgetPolicy::Exact => (c, Vec::new()),
        };
        let (memory, _) = GpuScene::plan_capacity(cap, &c)?;
        let capacity_reason = capacity_reason(config, &c, &changes, policy, false);
        Ok(Plan { config: c, memory, changes, capacity_reason })
    }

    /// Allocates a session of `cap` (see [`Session::plan`]); no frames yet.
    pub fn create(
        ctx: &Arc<Context>,
        cap: Capacity,
        config: &FitConfig,
        medium: Medium,
        policy: BudgetPolicy,
    ) -> Result<Session> {
        let plan = Self::plan(cap, config, medium, policy)?;
        let gpu = GpuScene::create(ctx, cap, &plan.config)?;
        let scene = Scene {
            root: "<session>".into(),
            frames: Vec::with_capacity(cap.frames as usize),
            fog_truth: None,
            depth_unit_scale: 0.001,
            warnings: Vec::new(),
            inputs: Vec::new(),
        };
        let reason = match medium {
            Medium::Auto => "auto: not chosen yet (the first fit chooses)".to_string(),
            Medium::Fixed(m) => format!("requested: {m:?}"),
        };
        Ok(Session {
            gpu,
            scene,
            medium,
            reason,
            init: None,
            unmeasured: None,
            held: None,
            dirty: true,
            changed: Vec::new(),
            ring: false,
            oldest: 0,
            loaded: None,
            changes: plan.changes,
            capacity_reason: plan.capacity_reason,
            input: None,
            spent_s: 0.0,
        })
    }

    /// A session sized for `scene` exactly, holding its frames. An object-centric capture
    /// given the default rays and samples takes [`OBJECT_CENTRIC_SAMPLING`] (the reason says
    /// so).
    pub fn from_scene(
        ctx: &Arc<Context>,
        scene: Scene,
        config: &FitConfig,
        medium: Medium,
        policy: BudgetPolicy,
    ) -> Result<Session> {
        let sampled = object_centric_sampling(&scene, config);
        let mut s = Self::create(ctx, Capacity::of(&scene), sampled.as_ref().unwrap_or(config), medium, policy)?;
        if sampled.is_some() {
            s.capacity_reason = capacity_reason(config, &s.gpu.config, &s.changes, policy, true);
        }
        s.scene = scene;
        Ok(s)
    }

    /// Makes a full session keep its newest frames: when it holds `max_frames`, adding one
    /// drops the oldest (a ring in the fixed memory of the capacity). Frame indices stay in
    /// age order: 0 is the oldest frame held, `frame_count() - 1` the newest.
    pub fn set_ring(&mut self, on: bool) {
        self.ring = on;
    }

    /// Makes the session take frames at `factor` times its capacity's size and fit them shrunk
    /// by that integer factor ([`Frame::downscaled`]), keeping each frame's image as given
    /// (12 bytes a pixel on the host) so that [`Session::render_at_input`] brings every output
    /// back to its size. Factor 1 fits frames as given. Only before the first frame.
    pub fn set_input_downscale(&mut self, factor: u32) -> Result<()> {
        if !self.scene.frames.is_empty() || self.loaded.is_some() {
            return Err(Error::State("the input downscale is set before the first frame".into()));
        }
        if factor == 0 {
            return Err(Error::Config("the input downscale must be >= 1".into()));
        }
        self.input = (factor > 1).then(|| InputFrames { factor, frames: Vec::new() });
        Ok(())
    }

    /// The integer factor frames are shrunk by for the fit (1: fitted as given).
    pub fn input_downscale(&self) -> u32 {
        self.input.as_ref().map_or(1, |i| i.factor)
    }

    /// The camera of frame `index` (age order) as the caller gave it: the size its outputs
    /// come back at ([`Session::render_at_input`]; the fitted camera, [`Session::frame`], when
    /// frames are fitted as given).
    pub fn input_camera(&self, index: usize) -> Option<(Intrinsics, Pose)> {
        let slot = self.slot(index)?;
        let f = &self.scene.frames[slot];
        Some((self.input.as_ref().map_or(f.intrinsics, |i| i.frames[slot].intrinsics), f.pose))
    }

    /// Adds a frame (checked against the capacity). The next fit prepares again; a fitted
    /// session uploads just this frame's slot, keeping everything else. A full session takes
    /// it only as a ring ([`Session::set_ring`]), in place of its oldest frame.
    pub fn add_frame(&mut self, frame: Frame) -> Result<()> {
        if self.loaded.is_some() {
            return Err(Error::State("a loaded scene holds no frames and takes none".into()));
        }
        check_frame(&frame)?;
        let cap = self.gpu.capacity();
        let (frame, given) = match &self.input {
            Some(input) => {
                let k = input.factor;
                let (w, h) = (frame.image.width, frame.image.height);
                if u64::from(w) > u64::from(cap.max_size.0) * u64::from(k)
                    || u64::from(h) > u64::from(cap.max_size.1) * u64::from(k)
                {
                    return Err(Error::Config(format!(
                        "frame {} is {w}x{h}, larger than the scene's maximum {}x{}",
                        frame.stem,
                        cap.max_size.0 * k,
                        cap.max_size.1 * k
                    )));
                }
                (frame.downscaled(k), Some(InputFrame { intrinsics: frame.intrinsics, image: Some(frame.image) }))
            }
            None => (frame, None),
        };
        let full = self.scene.frames.len() as u32 >= cap.frames;
        if full && !self.ring {
            return Err(Error::Config(format!("the scene is full: it was created for max_frames = {}", cap.frames)));
        }
        let (w, h) = (frame.image.width, frame.image.height);
        if w > cap.max_size.0 || h > cap.max_size.1 {
            return Err(Error::Config(format!(
                "frame {} is {w}x{h}, larger than the scene's maximum {}x{}",
                frame.stem, cap.max_size.0, cap.max_size.1
            )));
        }
        let slot = if full {
            if !self.gpu.slots_take_any_frame() {
                return Err(Error::State(
                    "a ring needs frame slots of the largest frame's size (Session::create); this session was sized for frames of several sizes exactly".into(),
                ));
            }
            let slot = self.oldest;
            if self.scene.frames.iter().enumerate().all(|(i, f)| i == slot || f.split != Split::Train)
                && frame.split != Split::Train
            {
                return Err(Error::Config(
                    "dropping the oldest frame for this held-out one would leave no training frame".into(),
                ));
            }
            self.scene.frames[slot] = frame;
            self.oldest = (slot + 1) % self.scene.frames.len();
            slot
        } else {
            self.scene.frames.push(frame);
            self.scene.frames.len() - 1
        };
        if let (Some(input), Some(given)) = (&mut self.input, given) {
            match input.frames.get_mut(slot) {
                Some(f) => *f = given,
                None => input.frames.push(given),
            }
        }
        if !self.changed.contains(&(slot as u32)) {
            self.changed.push(slot as u32);
        }
        self.dirty = true;
        Ok(())
    }

    /// Frames held.
    pub fn frame_count(&self) -> usize {
        self.scene.frames.len()
    }

    /// Frame `index` in age order (0: the oldest held).
    pub fn frame(&self, index: usize) -> Option<&Frame> {
        self.slot(index).map(|s| &self.scene.frames[s])
    }

    /// The slot of frame `index` (age order).
    fn slot(&self, index: usize) -> Option<usize> {
        let n = self.scene.frames.len();
        (index < n).then(|| (self.oldest + index) % n)
    }

    fn frame_slot(&self, index: usize) -> Result<usize> {
        self.slot(index)
            .ok_or_else(|| Error::Config(format!("frame {index} out of range ({} frames)", self.scene.frames.len())))
    }

    /// Brings the GPU up to date with the frames, if they changed since the last time;
    /// otherwise nothing. The first time, it uploads them, computes the priors once, chooses the
    /// medium (under [`Medium::Auto`]) and starts the parameters from the priors. Once fitted,
    /// new frames join the fit instead: they are uploaded with the fit's normalisation and the
    /// parameters, the optimiser and the medium stay (a warm start; the next fit continues).
    /// [`Session::fit`] calls it, and so does rendering a frame added since; call it first to
    /// read the medium choice before fitting.
    pub fn prepare(&mut self) -> Result<()> {
        let start = std::time::Instant::now();
        let r = self.prepare_reporting(&mut |_| Control::Continue);
        self.spent_s += start.elapsed().as_secs_f64();
        r
    }

    /// [`Session::prepare`], `progress` hearing the submits of a warm-up fit (a clip without
    /// depth) and cancelling it.
    fn prepare_reporting(&mut self, progress: &mut dyn FnMut(&Progress) -> Control) -> Result<()> {
        if self.loaded.is_some() {
            return Err(Error::State("a loaded scene holds no frames to fit; it renders and reports its fog".into()));
        }
        if !self.dirty {
            return Ok(());
        }
        if self.init.is_some() {
            for slot in std::mem::take(&mut self.changed) {
                let f = &mut self.scene.frames[slot as usize];
                if let (Some(haze), None) = (&self.gpu.depth_from_haze, &f.depth) {
                    f.depth = Some(haze.read(f, self.gpu.config.color_space));
                }
                self.gpu.set_frame(slot, &self.scene.frames[slot as usize], &self.scene)?;
            }
            self.dirty = false;
            return Ok(());
        }
        self.changed.clear();
        if !self.scene.frames.iter().any(|f| f.split == Split::Train) {
            return Err(Error::Data {
                file: self.scene.root.display().to_string(),
                field: "frames".into(),
                msg: "no training frame: add frames that are not held out first".into(),
            });
        }
        upload_frames(&mut self.gpu, &self.scene)?;
        let mut priors = Priors::of(&self.scene, self.gpu.config.color_space);
        // Cameras only: the fog is measured on the geometry a short warm-up fit finds.
        let warmed = self.medium == Medium::Auto && self.scene.frames.iter().all(|f| f.depth.is_none());
        let mut haze = None;
        // The warm-up's radius (the cameras' path): the gate is measured across it, and the
        // priors on a depth read from the haze have their own.
        let warm_radius = priors.norm.radius;
        if warmed {
            priors = fog_from_geometry(&mut self.gpu, &self.scene, priors, progress)?;
            if let Some(s) = priors.sigma_multiview.filter(|s| s * warm_radius >= HAZE_DEPTH_MIN_OPTICAL_DEPTH) {
                let reading = HazeReading { sigma_p: s, airlight: priors.airlight };
                if let Some((p, measured)) = depth_from_haze(&mut self.scene, self.gpu.config.color_space, &reading) {
                    haze = Some((reading, measured));
                    priors = p;
                }
            }
        }
        let (mut medium, mut reason) = match self.medium {
            Medium::Auto => choose_medium_from(&priors, &self.scene),
            Medium::Fixed(m) => (m, format!("requested: {m:?}")),
        };
        let agrees = |(r, measured): &(HazeReading, f64)| {
            medium == MediumKind::Homogeneous
                && (HAZE_DEPTH_AGREEMENT.0..=HAZE_DEPTH_AGREEMENT.1).contains(&(measured / r.sigma_p))
        };
        if let Some((reading, measured)) = haze.filter(agrees) {
            // Fog thick enough to read depth from: the haze is the depth sensor. Dehazed
            // through the warm-up's fitted geometry alone, frames came out worse than their
            // input (moderate fog: 11.6 dB vs 14.4, light: 8.8 vs 18.6).
            reason = format!(
                "auto: no depth, so depth read from the haze (dark channel: t = 1 - dark(I / A) = exp(-sigma_p d)) at sigma_p {:.4}/unit (optical depth {:.3} across the warm-up's scene radius {warm_radius:.1}), measured on the fitted depth of a {GEOMETRY_WARMUP_STEPS}-step warm-up, where the fit continues from that warm-up (its fog started there); on the depth read, sigma_p {measured:.4} ({:.2}x, within {}-{}x), {}",
                reading.sigma_p,
                reading.sigma_p * warm_radius,
                measured / reading.sigma_p,
                HAZE_DEPTH_AGREEMENT.0,
                HAZE_DEPTH_AGREEMENT.1,
                reason.trim_start_matches("auto: ")
            );
            self.gpu.depth_from_haze = Some(reading);
            upload_frames(&mut self.gpu, &self.scene)?;
        } else if warmed {
            if haze.is_some() {
                self.scene.frames.iter_mut().for_each(|f| f.depth = None);
            }
            medium = MediumKind::None;
            let why = match (haze, priors.sigma_multiview) {
                (Some((r, measured)), _) => format!(
                    "the fog measured on the fitted depth of a {GEOMETRY_WARMUP_STEPS}-step warm-up, sigma_p {:.4}/unit ({:.3} across its scene radius {warm_radius:.1}), read as depth from the haze, gave sigma_p {measured:.4} on it ({:.2}x; {}): not one homogeneous fog within {}-{}x of it, so no evidence of fog",
                    r.sigma_p,
                    r.sigma_p * warm_radius,
                    measured / r.sigma_p,
                    reason.trim_start_matches("auto: "),
                    HAZE_DEPTH_AGREEMENT.0,
                    HAZE_DEPTH_AGREEMENT.1
                ),
                (None, Some(s)) => format!(
                    "the fog measured on the fitted depth of a {GEOMETRY_WARMUP_STEPS}-step warm-up is sigma_p {s:.4}/unit (visibility {:.1}, from {} estimates), {}",
                    3.0 / s,
                    priors.estimates.len(),
                    if s * warm_radius < HAZE_DEPTH_MIN_OPTICAL_DEPTH {
                        format!("too thin to read depth from (optical depth {:.3} across the scene radius {warm_radius:.1}, below {HAZE_DEPTH_MIN_OPTICAL_DEPTH})", s * warm_radius)
                    } else {
                        "and too few multi-view estimates on the depth read from its haze".into()
                    }
                ),
                (None, None) => format!("too few multi-view estimates on the fitted depth of a {GEOMETRY_WARMUP_STEPS}-step warm-up: no evidence of fog"),
            };
            reason = format!("auto: no depth; {why}: none modelled (the frames are returned as they are)");
        }
        if medium != self.gpu.config.field.medium {
            self.gpu.set_medium(medium)?;
        }
        // Depth read from the haze: the fit goes on from the warm-up's geometry.
        let init = if self.gpu.depth_from_haze.is_some() {
            restart_medium(&mut self.gpu, &priors)?
        } else {
            start_from_priors(&mut self.gpu, &priors)?
        };
        // A homogeneous fog that did not start from the data's multi-view measurement (a given
        // sigma_p_init, or no measurement from the sensor's depth) is measured on the fitted
        // geometry after the warm-up: the fit itself does not move sigma_p far from where it
        // starts (its clear scene adapts to whatever fog it is given; README, issue 11).
        let measured = priors.sigma_multiview.is_some_and(|m| m == init.sigma_init);
        if medium == MediumKind::Homogeneous && !measured && !warmed {
            self.unmeasured = Some(priors);
        }
        self.init = Some(init);
        self.reason = reason;
        self.dirty = false;
        Ok(())
    }

    /// Measures the fog of a fit that did not start from a measurement on the geometry fitted so
    /// far (the sensor's depth where measured, the fitted one elsewhere) and restarts sigma_p
    /// there, keeping everything else; says so in the medium reason. Returns the log sigma_p
    /// set, if it was measured.
    fn measure_started_fog(&mut self) -> Result<Option<f32>> {
        let Some(priors) = self.unmeasured.take() else { return Ok(None) };
        let started = self.initialisation()?.sigma_init;
        let measured = measure_on_geometry(&mut self.gpu, &self.scene, priors, MEASURED_FOG_FRAMES)?;
        let Some(s) = measured.sigma_multiview else {
            self.reason += "; too few multi-view estimates on the fitted geometry to measure sigma_p: kept as started";
            return Ok(None);
        };
        let at = self.gpu.layout.medium_offset + crate::model::medium::LOG_SIGMA as u32;
        self.gpu.set_param(at, s.ln() as f32)?;
        if let Some(init) = self.init.as_mut() {
            init.sigma_remeasured = Some(s);
        }
        self.reason += &format!(
            "; sigma_p started at {started:.4} (not measured) and was measured on the geometry of the first {GEOMETRY_WARMUP_STEPS} steps: {s:.4}/unit, from {} estimates, held there for {MEASURED_FOG_HOLD_STEPS} steps",
            measured.estimates.len()
        );
        Ok(Some(s.ln() as f32))
    }

    /// Fits `steps` more steps (None: until the time limit) or for `time_limit_s` seconds
    /// (0: no limit) from the call, whichever ends first, continuing from the current state.
    /// A first fit's preparation is inside the time (for a clip without depth it holds a
    /// warm-up fit and the fog's measurement on its geometry: 46-57 s of instant-ngp's fox on
    /// lavapipe, run in whole however short the budget; one submit of the fit follows).
    /// `progress` is called after every submit and may cancel.
    pub fn fit(
        &mut self,
        steps: Option<u32>,
        time_limit_s: f64,
        progress: &mut dyn FnMut(&Progress) -> Control,
    ) -> Result<TrainEnd> {
        if steps.is_none() && time_limit_s <= 0.0 {
            return Err(Error::Config("a fit needs a step or a time budget".into()));
        }
        // The preparation (for a clip without depth, a warm-up fit and the fog measured on its
        // geometry), then for a fog that did not start from a measurement its warm-up,
        // measurement and hold, then the rest of the budget: one time budget and one clock for
        // the progress over all of them (and over calls: a caller fitting in short calls gets
        // the same warm-up and hold).
        let start = std::time::Instant::now();
        let end = self.fit_timed(steps, time_limit_s, start, progress);
        self.spent_s += start.elapsed().as_secs_f64();
        end
    }

    /// [`Session::fit`] from `start`.
    fn fit_timed(
        &mut self,
        steps: Option<u32>,
        time_limit_s: f64,
        start: std::time::Instant,
        progress: &mut dyn FnMut(&Progress) -> Control,
    ) -> Result<TrainEnd> {
        self.prepare_reporting(progress)?;
        let until = steps.map_or(u32::MAX, |s| self.gpu.steps_done().saturating_add(s));
        // The learning rate decays to its final value by the end of the fit's time budget: the
        // configured one, over calls, where there is one (a caller fitting in short calls), else
        // this call's; without either, at the configured pace.
        let configured = self.gpu.config.time_limit_s;
        let (total_s, spent_s) = if configured > 0.0 { (configured, self.spent_s) } else { (time_limit_s, 0.0) };
        let budget = total_s > 0.0 && self.gpu.config.lr_schedule == LrSchedule::Budget;
        let step_budget = steps.map(|_| (self.gpu.steps_done(), until));
        let mut leg = |gpu: &mut GpuScene, to: u32| -> Result<TrainEnd> {
            let t0 = start.elapsed().as_secs_f64();
            let left = if time_limit_s > 0.0 { (time_limit_s - t0).max(1e-3) } else { 0.0 };
            let horizon = budget.then_some(Horizon { total_s, spent_s: spent_s + t0, steps: step_budget });
            let end = train(gpu, to, left, horizon, &mut |p| {
                progress(&Progress { seconds: p.seconds + t0, steps: until, ..*p })
            })?;
            Ok(TrainEnd {
                seconds: start.elapsed().as_secs_f64(),
                last: Progress { seconds: end.last.seconds + t0, ..end.last },
                ..end
            })
        };
        if (self.unmeasured.is_none() && self.held.is_none()) || self.gpu.steps_done() >= until {
            return leg(&mut self.gpu, until);
        }
        let done = |e: &TrainEnd, gpu: &GpuScene| e.cancelled || e.time_limited || gpu.steps_done() >= until;
        let mut end = None;
        if self.unmeasured.is_some() {
            let warm = until.min(GEOMETRY_WARMUP_STEPS.max(self.gpu.steps_done()));
            let e = leg(&mut self.gpu, warm)?;
            if done(&e, &self.gpu) {
                return Ok(e);
            }
            end = Some(e);
            if let Some(log_sigma) = self.measure_started_fog()? {
                self.held = Some((self.gpu.steps_done().saturating_add(MEASURED_FOG_HOLD_STEPS), log_sigma));
            }
        }
        if let Some((hold, log_sigma)) = self.held {
            // Held at the measurement, one submit at a time, while the clear scene (adapted to
            // the fog it started with) adapts to it; released at once, the gradient pulled it
            // back towards the start (0.0405 -> 0.0475 in 40 steps from a start at 0.08).
            let at = self.gpu.layout.medium_offset + crate::model::medium::LOG_SIGMA as u32;
            while self.gpu.steps_done() < hold.min(until) {
                let to = (self.gpu.steps_done() + self.gpu.config.steps_per_submit).min(hold.min(until));
                let e = leg(&mut self.gpu, to)?;
                self.gpu.set_param(at, log_sigma)?;
                let stop = e.cancelled || e.time_limited;
                end = Some(e);
                if stop {
                    break;
                }
            }
            if self.gpu.steps_done() >= hold {
                self.held = None;
            }
            if let Some(e) = end.filter(|e| done(e, &self.gpu)) {
                return Ok(e);
            }
        }
        leg(&mut self.gpu, until)
    }

    /// The fit's record for a report: how `end` went and the initialisation it started from.
    pub fn outcome(&self, end: TrainEnd) -> Result<FitOutcome> {
        Ok(FitOutcome::new(end, self.initialisation()?))
    }

    fn initialisation(&self) -> Result<Initialisation> {
        self.init.ok_or_else(|| Error::State("the scene is not fitted yet: fit it first".into()))
    }

    /// The fog measured from the data (multi-view Koschmieder): after the warm-up when the fit
    /// could not start from a measurement, else at the start (on the sensor's depth, or on the
    /// warm-up's fitted geometry for frames without depth); None before a fit, for a loaded
    /// scene and where no measurement could be made.
    pub fn fog_measured(&self) -> Option<f64> {
        self.init.and_then(|i| i.sigma_remeasured.or(i.sigma_multiview))
    }

    /// The fitted fog.
    pub fn fog(&mut self) -> Result<FogEstimate> {
        self.initialisation()?;
        self.gpu.fog()
    }

    /// Renders every pixel of `target` with the medium scaled by `fog_scale`, handing `sink`
    /// each pixel (no allocation per pixel or chunk).
    pub fn render(&mut self, target: Target<'_>, fog_scale: f32, sink: &mut dyn FnMut(Pixel)) -> Result<()> {
        self.initialisation()?;
        // A frame added since the fit is rendered (and dehazed) without refitting.
        self.prepare_if_changed()?;
        if !(fog_scale.is_finite() && fog_scale >= 0.0) {
            return Err(Error::Config(format!("fog scale {fog_scale} must be finite and >= 0")));
        }
        let (slot, intr, pose) = match target {
            Target::Frame(i) => {
                let slot = self.frame_slot(i)?;
                let f = &self.scene.frames[slot];
                (slot as u32, f.intrinsics, f.pose)
            }
            Target::Camera(intr, pose) => {
                self.gpu.set_new_camera(intr, pose)?;
                (self.gpu.new_camera_slot(), *intr, *pose)
            }
        };
        self.gpu.render_into(slot, fog_scale, &mut |index, out| {
            sink(Pixel { index, out: *out, z_depth: z_depth(&intr, &pose, index, out.distance) })
        })
    }

    fn prepare_if_changed(&mut self) -> Result<()> {
        if self.dirty && self.loaded.is_none() {
            self.prepare()?;
        }
        Ok(())
    }

    /// Dehazes frame `index` through its own pixels and every other frame's
    /// ([`crate::render::fused`]: fused where it has a measured surface and the medium is
    /// homogeneous, per pixel with the `field` medium, the frame exactly as it is with none),
    /// handing `sink` each pixel's index and colour (input encoding). Returns how it was made.
    /// The first call after a fit or after new frames renders every frame once (the fusion
    /// needs each one's surface); a render of this frame at fog scale 1 just before makes its
    /// own render free. A loaded scene holds no pixels to dehaze: [`Error::State`].
    pub fn dehaze(
        &mut self,
        index: usize,
        sink: &mut dyn FnMut(usize, [f32; 3]),
    ) -> Result<crate::render::fused::DehazeMethod> {
        self.dehaze_weighted(index, &mut |i, c, _| sink(i, c))
    }

    /// [`Session::dehaze`], handing `sink` each pixel's weight of the observation as it is in
    /// its colour too ([`crate::reference::fusion::Dehazed::observed`]).
    fn dehaze_weighted(
        &mut self,
        index: usize,
        sink: &mut dyn FnMut(usize, [f32; 3], f32),
    ) -> Result<crate::render::fused::DehazeMethod> {
        self.initialisation()?;
        if self.loaded.is_some() {
            return Err(Error::State("a loaded scene holds no pixels to dehaze: render its clear scene".into()));
        }
        self.prepare_if_changed()?;
        let slot = self.frame_slot(index)?;
        crate::render::fused::calibrate_if_due(&mut self.gpu, &self.scene.frames, Some(slot))?;
        let frame = &self.scene.frames[slot];
        let (fusion, method) = crate::render::fused::fusion(&mut self.gpu, Some(slot))?;
        crate::render::fused::dehaze_into(&mut self.gpu, frame, slot, &fusion, &mut |i, c, px| {
            sink(i, c, px.observed)
        })?;
        Ok(method)
    }

    /// Renders frame `index` into images (input encoding).
    pub fn render_frame(&mut self, index: usize, fog_scale: f32) -> Result<FrameRender> {
        self.initialisation()?;
        self.prepare_if_changed()?;
        let slot = self.frame_slot(index)?;
        crate::render::render_frame(&mut self.gpu, &self.scene.frames[slot], slot, fog_scale)
    }

    /// Renders `target` at the size the caller gave ([`Session::set_input_downscale`]): a
    /// frame at its input size, a new camera at its own (at most the capacity's size times the
    /// factor). Rendered at the fitted size, then brought up by [`to_input_resolution`]: guided
    /// by the frame as given (a new camera, or a loaded scene's, which has none, by its foggy
    /// render interpolated bilinearly). `dehaze` (frames only): `dehazed` is the frame dehazed
    /// ([`Session::dehaze`]) with its own detail restored, and the method is returned; else
    /// `dehazed` is the clear render. Without a downscale, the outputs as rendered.
    pub fn render_at_input(
        &mut self,
        target: Target<'_>,
        fog_scale: f32,
        dehaze: bool,
    ) -> Result<(Upsampled, Option<crate::render::fused::DehazeMethod>)> {
        let k = self.input_downscale();
        let cs = self.gpu.config.color_space;
        let mut observed = Vec::new();
        let (render, size, slot, dehazed, method) = match target {
            Target::Frame(i) => {
                let render = self.render_frame(i, fog_scale)?;
                let (dehazed, method) = if dehaze {
                    let (w, h) = (render.foggy.width, render.foggy.height);
                    let mut img = RgbImage::new(w, h);
                    observed = vec![0.0; img.pixels()];
                    let m = self.dehaze_weighted(i, &mut |p, c, o| {
                        img.data[p * 3..p * 3 + 3].copy_from_slice(&c);
                        observed[p] = o;
                    })?;
                    (img, Some(m))
                } else {
                    (render.clear.clone(), None)
                };
                let slot = self.frame_slot(i)?;
                let (intr, _) = self.input_camera(i).ok_or_else(|| Error::Config(format!("frame {i} out of range")))?;
                (render, (intr.width, intr.height), Some(slot), dehazed, method)
            }
            Target::Camera(intr, pose) => {
                let small = intr.downscaled(k);
                self.initialisation()?;
                self.prepare_if_changed()?;
                self.gpu.set_new_camera(&small, pose)?;
                let slot = self.gpu.new_camera_slot();
                let r = crate::render::render_camera(&mut self.gpu, &small, pose, slot, fog_scale)?;
                let clear = r.clear.clone();
                (r, (intr.width, intr.height), None, clear, None)
            }
        };
        if k == 1 || size == (render.foggy.width, render.foggy.height) {
            return Ok((Upsampled { per_pixel: dehazed.clone(), dehazed, render }, method));
        }
        let as_is = method.is_some_and(|m| m.returns_frames_as_is());
        // The frame as given guides its upsampling; without one, the render interpolated.
        let given = slot.and_then(|s| self.input.as_ref().and_then(|i| i.frames[s].image.as_ref()));
        let interpolated;
        let (guide, fitted_input) = match (given, slot) {
            (Some(g), Some(s)) => (g, &self.scene.frames[s].image),
            _ => {
                interpolated = bilinear(&render.foggy, k, size.0, size.1);
                (&interpolated, &render.foggy)
            }
        };
        let fitted = Fitted {
            input: fitted_input,
            render: &render,
            dehazed: &dehazed,
            per_pixel: &dehazed,
            observed: &observed,
        };
        Ok((to_input_resolution(guide, k, &fitted, cs, OBSERVATION_TAU, as_is), method))
    }

    /// The fitted scene, for saving (a loaded scene: the scene it was loaded from).
    pub fn save(&mut self) -> Result<SavedScene> {
        if let Some(saved) = &self.loaded {
            return Ok((**saved).clone());
        }
        self.initialisation()?;
        self.prepare_if_changed()?;
        let mut saved = SavedScene::from_fit(&mut self.gpu, &self.scene)?;
        if let Some(input) = &self.input {
            saved.header.input_downscale = input.factor;
            for (c, f) in saved.header.cameras.iter_mut().zip(&input.frames) {
                c.input = Some(f.intrinsics);
            }
        }
        // Saved in age order, as the frames are indexed (a wrapped ring keeps slot order).
        saved.header.cameras.rotate_left(self.oldest);
        Ok(saved)
    }

    /// A session rendering a saved scene's cameras followed by `extra` ones; it reports its
    /// fog and renders, but holds no frames to fit.
    pub fn load(ctx: &Arc<Context>, saved: &SavedScene, extra: &[SavedCamera]) -> Result<Session> {
        let (gpu, scene) = saved.to_gpu(ctx, extra)?;
        let init = Initialisation {
            sigma_init: f64::NAN,
            sigma_multiview: None,
            sigma_remeasured: None,
            sigma_dcp: f64::NAN,
            airlight_prior: saved.header.airlight_prior,
        };
        let medium = gpu.config.field.medium;
        Ok(Session {
            gpu,
            scene,
            medium: Medium::Fixed(medium),
            reason: format!("loaded: {medium:?}"),
            init: Some(init),
            unmeasured: None,
            held: None,
            dirty: false,
            changed: Vec::new(),
            ring: false,
            oldest: 0,
            loaded: Some(Box::new(saved.clone())),
            changes: Vec::new(),
            capacity_reason: format!("{}: loaded, as the scene was fitted", capacity_text(&saved.header.config)),
            // Cameras saved with their input size render back at it; cameras added here
            // (`extra`) at their own.
            input: (saved.header.input_downscale > 1).then(|| InputFrames {
                factor: saved.header.input_downscale,
                frames: saved
                    .header
                    .cameras
                    .iter()
                    .chain(extra)
                    .map(|c| InputFrame { intrinsics: c.input.unwrap_or(c.intrinsics), image: None })
                    .collect(),
            }),
            spent_s: 0.0,
        })
    }

    /// The frames in slot order (or, for a loaded scene, its cameras with black images);
    /// [`Session::frame`] gives them in age order, which differs once a ring has wrapped.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The GPU state.
    pub fn gpu(&mut self) -> &mut GpuScene {
        &mut self.gpu
    }

    /// The configuration in use (the medium is the chosen one after the first fit).
    pub fn config(&self) -> &FitConfig {
        &self.gpu.config
    }

    /// Why this medium model.
    pub fn medium_reason(&self) -> &str {
        &self.reason
    }

    /// What the budget policy changed at creation.
    pub fn budget_changes(&self) -> &[String] {
        &self.changes
    }

    /// Why the scene has its capacity, in words ([`Plan::capacity_reason`]).
    pub fn capacity_reason(&self) -> &str {
        &self.capacity_reason
    }

    /// The device memory plan, itemised.
    pub fn memory_plan(&self) -> &MemoryPlan {
        self.gpu.arena.plan()
    }

    /// Whether it was fitted (or loaded): render, fog and save need it.
    pub fn is_fitted(&self) -> bool {
        self.init.is_some()
    }

    /// Whether it was loaded from a saved scene.
    pub fn is_loaded(&self) -> bool {
        self.loaded.is_some()
    }

    /// Optimiser steps applied so far.
    pub fn steps_done(&self) -> u32 {
        self.gpu.steps_done()
    }

    /// The GPU state and the frames at once (disjoint borrows), for the report.
    pub fn parts_mut(&mut self) -> (&mut GpuScene, &Scene) {
        (&mut self.gpu, &self.scene)
    }

    /// The GPU state and the frames, for callers that take the session apart.
    pub fn into_parts(self) -> (GpuScene, Scene) {
        (self.gpu, self.scene)
    }
}

#[cfg(test)]
mod tests {
    use super::{
        fitted_downscale, object_centric_sampling, BudgetPolicy, Capacity, FitConfig, Medium, Session,
        MAX_FITTED_PIXELS, OBJECT_CENTRIC_GRID, OBJECT_CENTRIC_SAMPLING,
    };

    #[test]
    fn an_object_centric_capture_takes_more_samples_a_ray_unless_the_caller_chose() {
        let ring = crate::data::scene::arc_around([1.0, 2.0, -3.0]);
        let d = FitConfig::default();
        let c = object_centric_sampling(&ring, &d).expect("an arc of cameras around a subject");
        assert_eq!((c.rays_per_step, c.samples_per_ray), OBJECT_CENTRIC_SAMPLING);
        assert!(c.cleared_sampling && c.occupancy_res() == OBJECT_CENTRIC_GRID, "{c:?}");
        let grid = FitConfig { occupancy_grid: 16, ..d };
        let c = object_centric_sampling(&ring, &grid).unwrap();
        assert!(!c.cleared_sampling && c.occupancy_grid == 16, "the caller's sampler is kept");
        assert_eq!(c.rays_per_step * c.samples_per_ray, d.rays_per_step * d.samples_per_ray);
        let chosen = FitConfig { samples_per_ray: 32, ..d };
        assert!(object_centric_sampling(&ring, &chosen).is_none(), "the caller's samples are kept");
        let street = crate::data::synthetic::generate(&crate::data::synthetic::SyntheticConfig {
            width: 16,
            height: 8,
            frames: 12,
            ..Default::default()
        });
        assert!(object_centric_sampling(&street, &d).is_none(), "a driving clip keeps the default");
    }

    #[test]
    fn the_fitted_downscale_is_the_smallest_factor_that_fits() {
        assert_eq!(fitted_downscale(MAX_FITTED_PIXELS, MAX_FITTED_PIXELS), 1);
        assert_eq!(fitted_downscale(MAX_FITTED_PIXELS + 1, MAX_FITTED_PIXELS), 2);
        // 30 frames of 1920x1080: 62.2 M pixels; 1/7 leaves 1.27 M, 1/8 0.97 M.
        assert_eq!(fitted_downscale(30 * 1920 * 1080, MAX_FITTED_PIXELS), 8);
        assert_eq!(fitted_downscale(0, 0), 1);
        // No overflow where the factor's square leaves 32 bits.
        assert_eq!(fitted_downscale(1_000_000 * 70_000 * 70_000, 1_000_000), 70_000);
    }

    #[test]
    fn the_plan_says_why_the_capacity_is_what_it_is() {
        let cap = Capacity::frames_of(30, 160, 96);
        let plan = |c: &FitConfig, p| Session::plan(cap, c, Medium::Auto, p).unwrap().capacity_reason;
        let default = plan(&FitConfig::default(), BudgetPolicy::Shrink);
        assert!(default.starts_with("12 levels of 2^15 entries"), "{default}");
        assert!(default.contains("the default, within the memory budget of 512 MiB"), "{default}");
        assert!(default.contains("capacity_2026-12-24.md"), "{default}");
        let small = FitConfig { memory_budget: 40 << 20, ..FitConfig::default() };
        let reduced = plan(&small, BudgetPolicy::Shrink);
        assert!(
            reduced.contains("the default, reduced to fit the memory budget of 40 MiB (hash table 2^14"),
            "{reduced}"
        );
        assert!(!reduced.starts_with("12 levels of 2^15"), "the chosen capacity is named: {reduced}");
        let mut wide = FitConfig::default();
        wide.field.width = 64;
        let configured = plan(&wide, BudgetPolicy::Exact);
        assert!(
            configured.contains("networks 64 wide") && configured.contains("as configured, checked"),
            "{configured}"
        );
        assert!(!configured.contains("The default because"), "{configured}");
    }
}
