//! The trainable state of a scene on the host: parameters, Adam moments, optimiser state and
//! occupancy grid (what a saved scene holds), and one parameter set in place.

use super::GpuScene;
use crate::error::{Error, Result};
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
    /// Downloads the trainable state (through copies recorded at creation). A render-only
    /// scene holds no optimiser state: [`Error::State`].
    pub fn snapshot(&mut self) -> Result<Snapshot> {
        if self.capacity.render_only {
            return Err(Error::State("a render-only scene holds no optimiser state to save".into()));
        }
        let (n, cells) = (self.layout.param_floats as usize, self.occupancy_cells());
        let (a, t) = (&mut self.arena, &mut self.transfers);
        let params = t.params.download_f32(a, n)?;
        let adam_m = t.adam_m.download_f32(a, n)?;
        let adam_v = t.adam_v.download_f32(a, n)?;
        let mut state = vec![0u8; optim_schedule::STATE_BYTES as usize];
        t.state.download(a, &mut state)?;
        let occupancy = if cells > 0 { t.occupancy.download_f32(a, cells)? } else { Vec::new() };
        Ok(Snapshot { params, adam_m, adam_v, state, occupancy })
    }

    /// Uploads a trainable state (sizes must match this scene's layout); a render-only scene
    /// takes all but the Adam moments.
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
        let (a, t) = (&mut self.arena, &mut self.transfers);
        t.params.upload_f32(a, &s.params)?;
        if !self.capacity.render_only {
            t.adam_m.upload_f32(a, &s.adam_m)?;
            t.adam_v.upload_f32(a, &s.adam_v)?;
        }
        t.state.upload(a, &s.state)?;
        if !s.occupancy.is_empty() {
            t.occupancy.upload_f32(a, &s.occupancy)?;
        }
        self.steps_done = optim_schedule::State::from_bytes(&s.state).step;
        // Where the steps' own schedule has it (a snapshot keeps no host schedule).
        self.lr_progress = optim_schedule::paced_progress(self.steps_done, self.config.adam.decay_steps);
        self.rendered.clear();
        Ok(())
    }

    /// Sets parameter `index` (of the current layout) to `value`, keeping the optimiser's state
    /// (a round trip of the parameters through the recorded copies: rare, and creates nothing).
    pub fn set_param(&mut self, index: u32, value: f32) -> Result<()> {
        if index >= self.layout.param_floats {
            return Err(Error::Config(format!("parameter {index} of {}", self.layout.param_floats)));
        }
        let mut params = self.params()?;
        params[index as usize] = value;
        self.transfers.params.upload_f32(&mut self.arena, &params)?;
        self.rendered.clear();
        Ok(())
    }
}
