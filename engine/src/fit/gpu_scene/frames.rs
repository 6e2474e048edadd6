//! The frames on the GPU: their camera words, RGBA8 pixels and z-depth in slots, and the
//! training list, all written through one upload program recorded at creation (a frame that
//! joins a fitted scene, or overwrites a ring slot, creates nothing and leaves the recorded
//! programs and the other frames' renders as they are).

use super::{Capacity, GpuScene, F32};
use crate::data::scene::{Frame, Normalization, Scene, Split};
use crate::error::{Error, Result};
use crate::gpu::{BoundKernel, Context, Program};
use crate::kernels::{frame_upload, sample_rays, PushConstants};
use std::sync::Arc;

/// Records the upload program of a scene of `cap` over a staging buffer of `staging_bytes`:
/// chunks as large as the staging buffer holds (at most one frame).
pub(super) fn record_upload(
    ctx: &Arc<Context>,
    kernel: &BoundKernel,
    cap: Capacity,
    staging_bytes: u64,
) -> Result<(Program, frame_upload::Push)> {
    let staging_words = (staging_bytes / F32) as usize;
    let train_capacity = cap.frames + 1;
    let fixed = frame_upload::HEADER + sample_rays::CAM + train_capacity as usize;
    let max_pixels = cap.max_size.0 as usize * cap.max_size.1 as usize;
    let chunk = (staging_words.saturating_sub(fixed) / 2).min(max_pixels).max(1) as u32;
    let push = frame_upload::Push { train_capacity, chunk };
    let words = chunk.max(train_capacity).max(sample_rays::CAM as u32);
    let groups = crate::kernels::groups_for(words, frame_upload::WG);
    let program = Program::record(ctx, 1, false, |rec| rec.dispatch(kernel, push.bytes(), [groups, 1, 1]))?;
    Ok((program, push))
}

impl GpuScene {
    /// Uploads the frames of `scene` (cameras, pixels, depth, the training list) and sets the
    /// sampler's normalisation from them (in the scene constants: the recorded programs stay).
    pub fn set_frames(&mut self, scene: &Scene) -> Result<()> {
        let norm = Normalization::of(scene);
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
        self.measured_depth = self.depth_from_haze.is_none() && scene.frames.iter().any(|f| f.depth.is_some());
        self.norm = norm;
        self.write_constants()?;
        self.rendered.clear();
        Ok(())
    }

    /// Puts `frame` into slot `slot` of a scene made for frames of up to a size (a new slot
    /// after the last, or one a ring overwrites) and uploads `scene`'s training list, keeping
    /// the normalisation, the parameters and the optimiser: one run of
    /// the upload program per chunk, nothing created. Only that slot's renders are stale.
    pub fn set_frame(&mut self, slot: u32, frame: &Frame, scene: &Scene) -> Result<()> {
        let cap = self.capacity;
        if !self.slots_take_any_frame() {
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

    /// Whether every frame slot holds a frame of the largest size (a scene made for frames of up
    /// to a size, as the C ABI's are): then any frame can replace any other.
    pub fn slots_take_any_frame(&self) -> bool {
        let cap = self.capacity;
        cap.pixels >= u64::from(cap.frames) * u64::from(cap.max_size.0) * u64::from(cap.max_size.1)
    }

    /// First pixel of slot `slot`: slots of the largest frame's size where the capacity holds
    /// one per frame (any frame fits any slot, as a ring needs), else `packed` (right after the
    /// frames before it, in a scene sized exactly for its frames).
    /// In a render-only scene every camera renders from pixel 0 (it holds no pixels).
    fn slot_first(&self, slot: u32, packed: u64) -> u64 {
        let (w, h) = self.capacity.max_size;
        if self.capacity.render_only {
            0
        } else if self.slots_take_any_frame() {
            u64::from(slot) * u64::from(w) * u64::from(h)
        } else {
            packed
        }
    }

    /// Uploads one frame's camera words, RGBA8 pixels (as loaded: sRGB-encoded) and z-depth
    /// (0 = none) into slot `slot` from pixel `first` on, chunk by chunk through the upload
    /// program.
    fn write_frame(&mut self, slot: u32, f: &Frame, first: u64) -> Result<()> {
        let (mw, mh) = self.capacity.max_size;
        if f.image.width > mw || f.image.height > mh {
            return Err(Error::Config(format!(
                "frame {} is {}x{}, larger than the scene's maximum {mw}x{mh}",
                f.stem, f.image.width, f.image.height
            )));
        }
        // A render-only scene takes the camera alone.
        let n = if self.capacity.render_only { 0 } else { f.image.pixels() };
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
pub(super) fn put_words(m: &mut [u8], at: usize, words: impl Iterator<Item = u32>) {
    for (k, w) in words.enumerate() {
        let b = 4 * (at + k);
        m[b..b + 4].copy_from_slice(&w.to_le_bytes());
    }
}
