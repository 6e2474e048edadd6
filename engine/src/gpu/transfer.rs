//! Copies between one device buffer and the staging buffer through programs recorded once, at
//! creation, a program per staging-sized chunk and direction: a scene that saves, restores or
//! re-initialises its parameters creates no Vulkan object ([`Arena::upload`] records one per
//! call and is for set-up only).

use super::{Arena, BufferId, BufferSlice, Context, Program};
use crate::error::{Error, Result};
use std::sync::Arc;

/// The recorded copies of one buffer.
pub struct Transfer {
    up: Vec<Program>,
    down: Vec<Program>,
    staging: BufferId,
    chunk: usize,
    range: usize,
}

impl Transfer {
    /// Records the copies of `target` through `staging` (chunks as large as the staging buffer).
    pub fn record(ctx: &Arc<Context>, arena: &Arena, staging: BufferId, target: BufferSlice) -> Result<Transfer> {
        let st = arena.slice(staging);
        let chunk = (st.range / 4 * 4).min(target.range).max(4);
        let (mut up, mut down) = (Vec::new(), Vec::new());
        let mut at = 0u64;
        while at < target.range {
            let len = chunk.min(target.range - at);
            let d = BufferSlice { buffer: target.buffer, offset: target.offset + at, range: len };
            let s = st.sub(0, len);
            up.push(Program::record(ctx, 1, false, |r| r.copy(s, d, "upload"))?);
            down.push(Program::record(ctx, 1, false, |r| r.copy(d, s, "download"))?);
            at += len;
        }
        Ok(Transfer { up, down, staging, chunk: chunk as usize, range: target.range as usize })
    }

    /// Writes `data` at the start of the buffer; the rest of the last chunk it reaches is zeroed.
    pub fn upload(&mut self, arena: &mut Arena, data: &[u8]) -> Result<()> {
        if data.len() > self.range {
            return Err(Error::Config(format!("upload of {} bytes into a {}-byte buffer", data.len(), self.range)));
        }
        for (k, piece) in data.chunks(self.chunk).enumerate() {
            let m = arena.mapped_mut(self.staging)?;
            m[..piece.len()].copy_from_slice(piece);
            let len = self.chunk.min(self.range - k * self.chunk);
            m[piece.len()..len].fill(0);
            self.up[k].run()?;
        }
        Ok(())
    }

    /// Reads the start of the buffer into `out`.
    pub fn download(&mut self, arena: &mut Arena, out: &mut [u8]) -> Result<()> {
        if out.len() > self.range {
            return Err(Error::Config(format!("download of {} bytes from a {}-byte buffer", out.len(), self.range)));
        }
        for (k, piece) in out.chunks_mut(self.chunk).enumerate() {
            self.down[k].run()?;
            piece.copy_from_slice(&arena.mapped(self.staging)?[..piece.len()]);
        }
        Ok(())
    }

    /// Writes f32 values at the start of the buffer.
    pub fn upload_f32(&mut self, arena: &mut Arena, data: &[f32]) -> Result<()> {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.upload(arena, &bytes)
    }

    /// Reads `n` f32 values from the start of the buffer.
    pub fn download_f32(&mut self, arena: &mut Arena, n: usize) -> Result<Vec<f32>> {
        let mut bytes = vec![0u8; n * 4];
        self.download(arena, &mut bytes)?;
        Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
}
