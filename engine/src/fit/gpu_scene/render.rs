//! Rendering a fitted scene: every pixel of a frame's camera or of the reserved new-camera slot,
//! chunk by chunk through one recorded program per fog scale, handed out from mapped memory.

use super::{GpuScene, F32};
use crate::error::{Error, Result};
use crate::gpu::Program;
use crate::kernels::render_loss::{RayOut, RAY_OUT};
use crate::kernels::{self, optim_schedule, sample_rays as k_rays, PushConstants};

impl GpuScene {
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
}
