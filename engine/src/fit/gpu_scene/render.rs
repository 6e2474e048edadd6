//! Rendering a fitted scene: every pixel of a frame's camera or of the reserved new-camera
//! slot, chunk by chunk through one recorded program (frame, first ray, fog scale and the new
//! camera travel through mapped staging memory that the program copies in), handed out from
//! mapped memory. Nothing is created per chunk, frame, camera or fog scale.

use super::{GpuScene, F32};
use crate::data::camera::{check_pose, Intrinsics, Pose};
use crate::error::{Error, Result};
use crate::gpu::Program;
use crate::kernels::render_loss::{RayOut, RAY_OUT};
use crate::kernels::{self, optim_schedule, sample_rays, PushConstants};

/// Where the render program's inputs sit in the staging buffer (after the readback region).
struct StagingLayout {
    params: u64,
    camera: u64,
}

impl GpuScene {
    fn render_staging(&self) -> StagingLayout {
        let readback = self.arena.slice(self.ids.ray_out).range + optim_schedule::STATE_BYTES;
        let params = readback.div_ceil(256) * 256;
        StagingLayout { params, camera: params + 256 }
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
        if self.render.is_none() {
            let out = self.arena.slice(self.ids.ray_out);
            let staging = self.arena.slice(self.ids.staging);
            let params = self.arena.slice(self.ids.render_params);
            let cam_bytes = sample_rays::CAM as u64 * F32;
            let slot = self.arena.slice(self.ids.cameras).sub(u64::from(self.new_camera_slot()) * cam_bytes, cam_bytes);
            let push = self.sampler_push(0);
            let prog = Program::record(&self.ctx, 32, false, |rec| {
                rec.copy(staging.sub(at.params, params.range), params, "render_params")?;
                rec.copy(staging.sub(at.camera, cam_bytes), slot, "new_camera")?;
                rec.dispatch(
                    &self.kernels.sample_render,
                    push.bytes(),
                    [kernels::groups_for(r, sample_rays::WG), 1, 1],
                )?;
                self.record_forward(rec, &self.kernels.head, None)?;
                rec.copy(out, staging.sub(0, out.range), "readback")
            })?;
            self.render = Some(prog);
        }
        // The slot's words are copied in by every run; without a new camera they are never read.
        let camera = self.new_camera.map(|c| c.1).unwrap_or([0.0; sample_rays::CAM]);
        let mut first = 0u32;
        while first < total {
            let m = self.arena.mapped_mut(self.ids.staging)?;
            let p = at.params as usize;
            m[p..p + 16].copy_from_slice(&sample_rays::render_params(index, first, fog_scale));
            for (k, v) in camera.iter().enumerate() {
                let c = at.camera as usize + 4 * k;
                m[c..c + 4].copy_from_slice(&v.to_le_bytes());
            }
            self.render.as_mut().ok_or_else(|| Error::State("no render program".into()))?.run()?;
            let m = self.arena.mapped(self.ids.staging)?;
            let n = (total - first).min(r) as usize;
            for (ray, bytes) in m.chunks_exact(RAY_OUT * 4).take(n).enumerate() {
                sink(first as usize + ray, &RayOut::from_le_bytes(bytes));
            }
            first += r;
        }
        Ok(())
    }
}
