//! Rendering a fitted scene: every pixel of a frame's camera or of the reserved new-camera
//! slot, chunk by chunk through one recorded program (frame, first ray, fog scale and the new
//! camera travel through mapped staging memory that the program copies in), handed out from
//! mapped memory; and dehazing a frame from what the renders keep on the GPU (each frame's
//! surfaces, the last camera's clear render), by the same means. Nothing is created per
//! chunk, frame, camera or fog scale.

use super::{GpuScene, Ids, Kernels, F32};
use crate::data::camera::{check_pose, Intrinsics, Pose};
use crate::error::{Error, Result};
use crate::fit::config::FitConfig;
use crate::gpu::{Arena, Context, KernelTiming, Program};
use crate::kernels::dehaze_fused::{self, Fusion};
use crate::kernels::render_loss::{RayOut, RAY_OUT};
use crate::kernels::{self, optim_schedule, render_surface, sample_rays, PushConstants};
use crate::reference::fusion::Calibration;

/// Where the programs' inputs sit in the staging buffer (after the readback region).
pub(super) struct StagingLayout {
    /// A skipping render's counter words (rows of its last round, of the chunk), where a
    /// training submit leaves the optimiser state: no render reads that.
    skip_counter: u64,
    params: u64,
    camera: u64,
    /// The host's learning-rate schedule, which each training submit copies after the
    /// optimiser state.
    pub(super) schedule: u64,
    dehaze: u64,
    pub(super) constants: u64,
}

/// The staging layout of a scene's buffers (plan.rs sizes the staging buffer for it).
pub(super) fn staging_layout(arena: &Arena, ids: &Ids) -> StagingLayout {
    let readback = arena.slice(ids.ray_out).range + optim_schedule::STATE_BYTES;
    let params = readback.div_ceil(256) * 256;
    let dehaze = params + 768;
    StagingLayout {
        skip_counter: arena.slice(ids.ray_out).range,
        params,
        camera: params + 256,
        schedule: params + 512,
        dehaze,
        constants: dehaze + dehaze_fused::PARAMS_BYTES.div_ceil(256) * 256,
    }
}

/// Pixels per run of the dehaze program: its output shares the ray outputs' buffer and
/// readback, OUT floats per pixel.
fn dehaze_chunk(config: &FitConfig) -> u32 {
    config.rays_per_step * RAY_OUT as u32 / dehaze_fused::OUT as u32
}

/// Records the dehaze program (at creation: every chunk and frame runs it).
pub(super) fn record_dehaze(
    ctx: &std::sync::Arc<Context>,
    arena: &Arena,
    ids: &Ids,
    kernels: &Kernels,
    config: &FitConfig,
) -> Result<Program> {
    let at = staging_layout(arena, ids);
    let chunk = dehaze_chunk(config);
    let (out, staging, params) = (arena.slice(ids.ray_out), arena.slice(ids.staging), arena.slice(ids.dehaze_params));
    let push = dehaze_fused::Push { count: chunk };
    Program::record(ctx, 4, false, |rec| {
        rec.copy(staging.sub(at.dehaze, params.range), params, "dehaze_params")?;
        rec.dispatch(&kernels.dehaze, push.bytes(), [kernels::groups_for(chunk, dehaze_fused::WG), 1, 1])?;
        rec.copy(out, staging.sub(0, out.range), "readback")
    })
}

/// What the renders left on the GPU for the fusion, and at which optimiser step.
#[derive(Debug, Clone)]
pub(super) struct Rendered {
    /// Per frame, once rendered at fog scale 1 since the parameters were set (its surfaces are
    /// on the GPU): the step it was rendered at, and the mean squared difference of its foggy
    /// render and its pixels (mean over channels).
    residual: Vec<Option<(u32, f64)>>,
    /// The camera whose clear render and transmission at fog scale 1 the target buffer holds,
    /// and the step it was rendered at.
    target: Option<(u32, u32)>,
    /// Cameras rendered in all (every pixel of one camera counts one).
    pub(super) renders: u64,
    /// The optimiser step the render grid was built at.
    pub(super) grid: Option<u32>,
    /// Samples the renders evaluated the networks at, and samples they composited.
    pub(super) samples: (u64, u64),
    /// GPU time of the renders by kernel, summed over every run since the scene was made.
    kernel_ms: Vec<KernelTiming>,
    /// The fusion's noise measured on the data, and the step it was measured at.
    /// (None where the data gave too few samples).
    calibration: Option<(u32, Option<Calibration>)>,
}

impl Rendered {
    pub(super) fn new(frames: u32) -> Rendered {
        Rendered {
            residual: vec![None; frames as usize],
            target: None,
            renders: 0,
            grid: None,
            samples: (0, 0),
            kernel_ms: Vec::new(),
            calibration: None,
        }
    }

    /// Frame `slot` holds another frame: its renders are stale.
    pub(super) fn frame_changed(&mut self, slot: u32) {
        if let Some(r) = self.residual.get_mut(slot as usize) {
            *r = None;
        }
        if self.target.is_some_and(|t| t.0 == slot) {
            self.target = None;
        }
    }

    /// The parameters were set (not trained): every render is stale.
    pub(super) fn clear(&mut self) {
        self.residual.iter_mut().for_each(|r| *r = None);
        self.target = None;
        self.grid = None;
        self.calibration = None;
    }
}

/// One dehazed pixel as the kernel hands it out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DehazedPixel {
    /// Clear colour, compositing space.
    pub color: [f32; 3],
    /// Its standard deviation (mean over channels).
    pub std: f32,
    /// Observations fused.
    pub views: u32,
    /// Whether it was fused (it has a measured surface).
    pub fused: bool,
    /// The observation's weight in `color` ([`crate::reference::fusion::Dehazed::observed`]):
    /// the part of the kernel's 8-bit copy of the pixel that the caller replaces by the input.
    pub observed: f32,
}

impl GpuScene {
    pub(super) fn render_staging(&self) -> StagingLayout {
        staging_layout(&self.arena, &self.ids)
    }

    /// Records the render program of medium model `m` (every chunk, frame, camera and fog scale
    /// runs it): with `skipping` the networks run only on the samples that need them
    /// ([`super::skip`]), else on every sample.
    pub(super) fn record_render(&self, m: usize, skipping: bool) -> Result<Program> {
        let r = self.config.rays_per_step;
        let at = self.render_staging();
        let out = self.arena.slice(self.ids.ray_out);
        let staging = self.arena.slice(self.ids.staging);
        let params = self.arena.slice(self.ids.render_params);
        let cam_bytes = sample_rays::CAM as u64 * F32;
        let slot = self.arena.slice(self.ids.cameras).sub(u64::from(self.new_camera_slot()) * cam_bytes, cam_bytes);
        let surface = render_surface::Push { rays: r, frames: self.new_camera_slot() };
        let k = &self.kernels;
        // Timestamps: a render's time by kernel is reported (report.json's render_kernel_ms).
        Program::record(&self.ctx, 256, true, |rec| {
            rec.copy(staging.sub(at.params, params.range), params, "render_params")?;
            rec.copy(staging.sub(at.camera, cam_bytes), slot, "new_camera")?;
            k.compositor.record_render_batch(rec, r)?;
            if skipping {
                let layout = &k.media.models[m].layout;
                k.skipping.record_field(rec, &k.field, layout, &self.config, r)?;
                k.media.record_slot_head(rec, m, r * self.config.samples_per_ray)?;
                k.compositor.record_composite(rec, r, &self.config.loss)?;
            } else {
                self.record_forward(rec, m, None)?;
            }
            rec.dispatch(&self.kernels.surface, surface.bytes(), [kernels::groups_for(r, render_surface::WG), 1, 1])?;
            rec.copy(out, staging.sub(0, out.range), "readback")?;
            if skipping {
                rec.copy(k.skipping.counter(), staging.sub(at.skip_counter, 16), "readback")?;
            }
            Ok(())
        })
    }

    /// Places a new camera in the slot reserved for it (after the frames' slots); render it with
    /// [`GpuScene::render_into`] at index [`GpuScene::new_camera_slot`]. Creates nothing: the
    /// render program copies it into the slot.
    pub fn set_new_camera(&mut self, intr: &Intrinsics, pose: &Pose) -> Result<()> {
        let (mw, mh) = self.capacity.max_size;
        if intr.width == 0 || intr.height == 0 || intr.width > mw || intr.height > mh {
            return Err(Error::Config(format!(
                "a new camera of {}x{} does not fit the scene's maximum {mw}x{mh}",
                intr.width, intr.height
            )));
        }
        check_pose(pose).map_err(Error::Config)?;
        // The renderer reads (and ignores) a pixel per ray: point it at the first frame's.
        self.new_camera = Some(((intr.width, intr.height), sample_rays::camera_words(intr, pose, 0)));
        Ok(())
    }

    /// Renders with empty-space skipping and early ray termination where it pays
    /// ([`super::skip`], the default: a camera whose middle chunk evaluated more than
    /// [`super::skip::PAYS_BELOW`] of its samples is rendered on without it) or evaluates the
    /// networks at every sample (`false`: the reference the skipping is measured against).
    /// Creates nothing: both render programs are recorded at creation.
    pub fn set_skipping(&mut self, on: bool) {
        self.skipping = on;
    }

    /// Samples at which the renders so far evaluated the networks, and samples they
    /// composited (whole batches: a frame's last chunk counts in full).
    pub fn render_samples(&self) -> (u64, u64) {
        self.rendered.samples
    }

    /// GPU time of every render so far by kernel, in first-recorded order (empty where the
    /// device has no timestamps).
    pub fn render_timings(&self) -> &[KernelTiming] {
        &self.rendered.kernel_ms
    }

    /// Records the render grid's rebuild (at creation).
    pub(super) fn record_grid(&self) -> Result<Program> {
        let k = &self.kernels;
        Program::record(&self.ctx, 8 + 8 * super::skip::GRID_PROBES, false, |rec| {
            k.skipping.record_grid(rec, &k.field, &self.layout, &self.config)
        })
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
            self.new_camera.ok_or_else(|| Error::Config("no new camera was set".into()))?.0
        } else {
            let (w, h, _) =
                *self.frames.get(index as usize).ok_or_else(|| Error::Config(format!("no frame {index}")))?;
            (w, h)
        };
        let r = self.config.rays_per_step;
        let total = w * h;
        let at = self.render_staging();
        // The slot's words are copied in by every run; without a new camera they are never read.
        let camera = self.new_camera.map(|c| c.1).unwrap_or([0.0; sample_rays::CAM]);
        if self.skipping && self.rendered.grid != Some(self.steps_done) {
            self.grid_program.as_mut().ok_or_else(|| Error::State("no render grid program".into()))?.run()?;
            self.rendered.grid = Some(self.steps_done);
        }
        // The middle chunk goes first, with skipping: where it evaluated most of its samples
        // (a young fit's field is dense everywhere) the rest of the camera is rendered without
        // (skipping's compaction costs more than it saves there). The choice depends on the
        // parameters and the camera alone, so a camera renders the same image every time.
        let chunks = total.div_ceil(r);
        let depth_prior = self.depth_from_haze.is_some();
        let order = std::iter::once(chunks / 2).chain((0..chunks).filter(|&c| c != chunks / 2));
        let (mut skip_rest, mut residual) = (self.skipping, 0.0f64);
        for (k, chunk) in order.enumerate() {
            let first = chunk * r;
            let skipping = if k == 0 { self.skipping } else { skip_rest };
            let m = self.arena.mapped_mut(self.ids.staging)?;
            let p = at.params as usize;
            m[p..p + 16].copy_from_slice(&sample_rays::render_params(index, first, fog_scale, depth_prior));
            super::frames::put_words(m, at.camera as usize / 4, camera.iter().map(|v| v.to_bits()));
            let p = self.programs.get_mut(self.active).ok_or_else(|| Error::State("no render program".into()))?;
            let program = if skipping { &mut p.render } else { &mut p.render_full };
            program.run()?;
            program.add_timings(&mut self.rendered.kernel_ms);
            let m = self.arena.mapped(self.ids.staging)?;
            let n = (total - first).min(r) as usize;
            let all = u64::from(r * self.config.samples_per_ray);
            let evaluated = if skipping {
                let at = at.skip_counter as usize + 4;
                u64::from(u32::from_le_bytes([m[at], m[at + 1], m[at + 2], m[at + 3]]))
            } else {
                all
            };
            if k == 0 && skipping {
                skip_rest = (evaluated as f64) < super::skip::PAYS_BELOW * all as f64;
            }
            self.rendered.samples.0 += evaluated;
            self.rendered.samples.1 += all;
            for (ray, bytes) in m.chunks_exact(RAY_OUT * 4).take(n).enumerate() {
                let out = RayOut::from_le_bytes(bytes);
                residual += f64::from(out.loss_rgb);
                sink(first as usize + ray, &out);
            }
        }
        self.rendered.renders += 1;
        if fog_scale == 1.0 {
            let step = self.steps_done;
            if let Some(slot) = self.rendered.residual.get_mut(index as usize) {
                *slot = Some((step, residual / f64::from(total)));
            }
            self.rendered.target = Some((index, step));
        } else {
            self.rendered.target = None;
        }
        Ok(())
    }

    /// Root-mean-square difference of the foggy renders at fog scale 1 and the frames' pixels
    /// (compositing space), over every frame: the observation noise (and what the fit could
    /// not explain) of the fusion's noise model. Renders the frames whose renders are stale
    /// first ([`FitConfig::surface_max_age`](crate::fit::FitConfig::surface_max_age)), frame
    /// `next` last if it is one of them (the frame about to be dehazed: its clear render is
    /// then the one the fusion needs).
    pub fn observation_std(&mut self, next: Option<u32>) -> Result<f64> {
        self.render_stale_surfaces(next)?;
        let n = self.frames.len().max(1) as f64;
        let mean: f64 = self.rendered.residual.iter().take(self.frames.len()).flatten().map(|r| r.1).sum::<f64>() / n;
        Ok(mean.sqrt().max(0.5 / 255.0))
    }

    /// Cameras rendered so far, every pixel of one camera counting one (what the fusion's
    /// renders cost: [`FitConfig::surface_max_age`](crate::fit::FitConfig::surface_max_age)).
    pub fn renders(&self) -> u64 {
        self.rendered.renders
    }

    /// The fusion's noise as last measured on the data ([`crate::render::fused::calibrate`]),
    /// unless the parameters were set since or it is older than
    /// [`FitConfig::surface_max_age`](crate::fit::FitConfig::surface_max_age) steps.
    pub fn calibration(&self) -> Option<Calibration> {
        self.rendered.calibration.filter(|c| !self.too_old(c.0)).and_then(|c| c.1)
    }

    /// Whether the fusion's noise is due to be measured: never since the parameters were set,
    /// or too many steps ago.
    pub fn calibration_due(&self) -> bool {
        self.rendered.calibration.is_none_or(|c| self.too_old(c.0))
    }

    /// Keeps `calibration` (measured at the current step; None: the data gave too few
    /// samples) for the fusions that follow.
    pub fn set_calibration(&mut self, calibration: Option<Calibration>) {
        self.rendered.calibration = Some((self.steps_done, calibration));
    }

    /// Whether a render made at optimiser step `step` is too old for the fusion now.
    fn too_old(&self, step: u32) -> bool {
        self.steps_done.saturating_sub(step) > self.config.surface_max_age
    }

    /// Renders the frames whose surfaces are stale, frame `last` last.
    fn render_stale_surfaces(&mut self, last: Option<u32>) -> Result<()> {
        let n = self.frames.len() as u32;
        for i in (0..n).filter(|&i| Some(i) != last).chain(last.filter(|&l| l < n)) {
            if self.rendered.residual[i as usize].is_none_or(|(step, _)| self.too_old(step)) {
                self.render_into(i, 1.0, &mut |_, _| {})?;
            }
        }
        Ok(())
    }

    /// Puts back into the GPU's target buffer what a render of frame `index` at fog scale 1
    /// left there and the fusion reads (its clear render, compositing space, 3 floats per
    /// pixel, and its transmission), kept by the caller from such a render at the current
    /// step: a caller that renders every frame and then dehazes each needs no second render per
    /// frame. Refused unless frame `index` was rendered at fog scale 1 since the parameters
    /// last changed. Creates nothing.
    pub fn restore_target(&mut self, index: u32, clear: &[f32], transmission: &[f32]) -> Result<()> {
        let (w, h, _) = *self.frames.get(index as usize).ok_or_else(|| Error::Config(format!("no frame {index}")))?;
        let n = (w * h) as usize;
        if clear.len() != 3 * n || transmission.len() != n {
            return Err(Error::Config(format!(
                "frame {index} has {n} pixels: got {} clear values and {} transmissions",
                clear.len(),
                transmission.len()
            )));
        }
        let rendered = self.rendered.residual.get(index as usize).copied().flatten();
        if rendered.map(|r| r.0) != Some(self.steps_done) {
            return Err(Error::State(format!(
                "frame {index} was not rendered at the current step: its render is stale"
            )));
        }
        let target: Vec<f32> =
            clear.chunks_exact(3).zip(transmission).flat_map(|(c, &l)| [c[0], c[1], c[2], l]).collect();
        debug_assert_eq!(target.len(), n * render_surface::TARGET);
        self.transfers.target.upload_f32(&mut self.arena, &target)?;
        self.rendered.target = Some((index, self.steps_done));
        Ok(())
    }

    /// Dehazes every pixel of frame `index` as `fusion` says ([`crate::kernels::dehaze_fused`]),
    /// handing `sink` each pixel's index and result straight from mapped memory. Renders first
    /// what the fusion needs and the renders before did not leave: the surfaces of every frame
    /// whose surfaces are stale (never rendered since the parameters were set, or more than
    /// [`FitConfig::surface_max_age`](crate::fit::FitConfig::surface_max_age) steps old), then
    /// this frame's clear render at the current step (so a render of this frame at fog scale 1
    /// just before costs nothing more). Creates nothing.
    pub fn dehaze_into(
        &mut self,
        index: u32,
        fusion: &Fusion,
        sink: &mut dyn FnMut(usize, &DehazedPixel),
    ) -> Result<()> {
        let (w, h, _) = *self.frames.get(index as usize).ok_or_else(|| Error::Config(format!("no frame {index}")))?;
        self.render_stale_surfaces(Some(index))?;
        if self.rendered.target != Some((index, self.steps_done)) {
            self.render_into(index, 1.0, &mut |_, _| {})?;
        }
        let at = self.render_staging();
        let chunk = dehaze_chunk(&self.config);
        let (total, frames) = (w * h, self.frames.len() as u32);
        let mut first = 0u32;
        while first < total {
            let m = self.arena.mapped_mut(self.ids.staging)?;
            let p = at.dehaze as usize;
            m[p..p + dehaze_fused::PARAMS_BYTES as usize]
                .copy_from_slice(&dehaze_fused::params(index, first, frames, fusion));
            self.dehaze.run()?;
            let m = self.arena.mapped(self.ids.staging)?;
            let n = (total - first).min(chunk) as usize;
            for (i, bytes) in m.chunks_exact(dehaze_fused::OUT * 4).take(n).enumerate() {
                let f =
                    |k: usize| f32::from_le_bytes([bytes[4 * k], bytes[4 * k + 1], bytes[4 * k + 2], bytes[4 * k + 3]]);
                let px = DehazedPixel {
                    color: [f(0), f(1), f(2)],
                    std: f(3),
                    views: f(4) as u32,
                    fused: f(5) > 0.5,
                    observed: f(6),
                };
                sink(first as usize + i, &px);
            }
            first += chunk;
        }
        Ok(())
    }
}
