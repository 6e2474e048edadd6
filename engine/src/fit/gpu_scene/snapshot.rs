//! The trainable state of a scene on the host: parameters, Adam moments, optimiser state and
//! occupancy grid (what a saved scene holds), and one parameter set in place.

use super::{GpuScene, F32};
use crate::error::{Error, Result};
use crate::gpu::{Arena, BufferId};
use crate::kernels::optim_schedule;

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
        self.rendered.clear();
        Ok(())
    }

    /// Sets parameter `index` (of the current layout) to `value`, keeping the optimiser's state.
    pub fn set_param(&mut self, index: u32, value: f32) -> Result<()> {
        if index >= self.layout.param_floats {
            return Err(Error::Config(format!("parameter {index} of {}", self.layout.param_floats)));
        }
        let dst = self.arena.slice(self.ids.params).sub(u64::from(index) * F32, F32);
        self.arena.upload(self.ids.staging, dst, &value.to_le_bytes())?;
        self.rendered.clear();
        Ok(())
    }
}
