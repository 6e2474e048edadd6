//! The AdamW step on the GPU: `grad_norm` -> `optim_schedule` -> `adam`, three dispatches per
//! step with no host involvement, so many steps fit in one submit.

use crate::error::{Error, Result};
use crate::gpu::{BoundKernel, BufferSlice, Context, Recorder};
use crate::kernels::{self, adam as k_adam, grad_norm, optim_schedule, PushConstants};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Optimiser settings. Defaults follow the published ScatterNeRF setup (Adam, betas
/// (0.9, 0.999), lr 5e-4 decaying exponentially to 5e-6) without weight decay, which
/// the caller enables per use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Initial learning rate. Default 5e-4.
    pub lr: f32,
    /// Learning rate after `decay_steps` (exponential decay). Default 5e-6.
    pub lr_final: f32,
    /// Steps over which lr decays to `lr_final`; 0 keeps it constant. Default 10000.
    pub decay_steps: u32,
    /// Linear warm-up steps; 0 for none. Default 0.
    pub warmup_steps: u32,
    /// Global gradient-norm clip; 0 disables. Default 0.
    pub max_grad_norm: f32,
    /// Default 0.9.
    pub beta1: f32,
    /// Default 0.999.
    pub beta2: f32,
    /// Default 1e-15 (tiny, as in instant-ngp: hash-grid entries see rare, small gradients).
    pub eps: f32,
    /// Decoupled (AdamW) weight decay. Default 0.
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 5e-4,
            lr_final: 5e-6,
            decay_steps: 10_000,
            warmup_steps: 0,
            max_grad_norm: 0.0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// Rejects settings that cannot work (non-positive or non-finite rates, betas outside [0,1)).
    pub fn validate(&self) -> Result<()> {
        let finite = [self.lr, self.lr_final, self.max_grad_norm, self.beta1, self.beta2, self.eps, self.weight_decay];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(Error::Config("optimiser settings must be finite".into()));
        }
        if self.lr <= 0.0 || self.lr_final <= 0.0 {
            return Err(Error::Config(format!(
                "learning rates must be > 0 (lr {}, lr_final {})",
                self.lr, self.lr_final
            )));
        }
        if !(0.0..1.0).contains(&self.beta1) || !(0.0..1.0).contains(&self.beta2) {
            return Err(Error::Config(format!("betas must be in [0, 1) (got {}, {})", self.beta1, self.beta2)));
        }
        if self.eps < 0.0 || self.weight_decay < 0.0 || self.max_grad_norm < 0.0 {
            return Err(Error::Config("eps, weight_decay and max_grad_norm must be >= 0".into()));
        }
        Ok(())
    }
}

/// The parameters at the end of the buffer that step at a scaled learning rate: from float
/// `first` on, the rate is `scale` times the schedule's. A fitted scene's medium block is last
/// in its layout and takes `FitConfig::medium_lr_scale_for` this way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LrTail {
    /// First parameter of the tail.
    pub first: u32,
    /// Factor on the learning rate there.
    pub scale: f32,
}

impl LrTail {
    /// Every parameter at the schedule's rate.
    pub const NONE: LrTail = LrTail { first: u32::MAX, scale: 1.0 };
}

/// Buffers the optimiser works on.
pub struct AdamBuffers {
    /// Flat parameters.
    pub params: BufferSlice,
    /// Their gradients (accumulated by backward passes, cleared by the step).
    pub grads: BufferSlice,
    /// First moments.
    pub adam_m: BufferSlice,
    /// Second moments.
    pub adam_v: BufferSlice,
    /// `2 * grad_norm::GROUPS` floats.
    pub norm_partials: BufferSlice,
    /// 40-byte optimiser state.
    pub state: BufferSlice,
}

impl AdamBuffers {
    /// Bytes of the norm partials buffer.
    pub const NORM_PARTIALS_BYTES: u64 = 8 * grad_norm::GROUPS as u64;
}

/// A bound optimiser over `n` parameters.
pub struct Adam {
    config: AdamConfig,
    n: u32,
    norm: BoundKernel,
    schedule: BoundKernel,
    step: BoundKernel,
}

impl Adam {
    /// Binds the three kernels.
    pub fn new(ctx: &Arc<Context>, config: AdamConfig, n: u32, b: &AdamBuffers) -> Result<Self> {
        config.validate()?;
        let wg = |w: u32| [w as i32];
        let norm = BoundKernel::new(
            ctx,
            ctx.pipeline(&grad_norm::DECL, &wg(grad_norm::WG))?,
            &grad_norm::Bindings { grads: b.grads, partials: b.norm_partials }.slices(),
            "grad_norm",
        )?;
        let schedule = BoundKernel::new(
            ctx,
            ctx.pipeline(&optim_schedule::DECL, &wg(optim_schedule::WG))?,
            &optim_schedule::Bindings { partials: b.norm_partials, state: b.state }.slices(),
            "optim_schedule",
        )?;
        let step = BoundKernel::new(
            ctx,
            ctx.pipeline(&k_adam::DECL, &wg(k_adam::WG))?,
            &k_adam::Bindings { params: b.params, grads: b.grads, adam_m: b.adam_m, adam_v: b.adam_v, state: b.state }
                .slices(),
            "adam",
        )?;
        Ok(Adam { config, n, norm, schedule, step })
    }

    /// The settings.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Records one optimiser step (three dispatches).
    pub fn record_step(&self, rec: &mut Recorder<'_>) -> Result<()> {
        self.record_step_of(rec, self.n, LrTail::NONE)
    }

    /// Records one optimiser step over the first `n` parameters only (at most those it was
    /// made for: one optimiser serves every parameter layout that its buffers hold), those
    /// from `tail.first` on at `tail.scale` times the rate.
    pub fn record_step_of(&self, rec: &mut Recorder<'_>, n: u32, tail: LrTail) -> Result<()> {
        let (c, n) = (&self.config, n.min(self.n));
        rec.dispatch(&self.norm, grad_norm::Push { n }.bytes(), [grad_norm::GROUPS, 1, 1])?;
        let push = optim_schedule::Push {
            groups: grad_norm::GROUPS,
            lr0: c.lr,
            lr_final: c.lr_final,
            decay_steps: c.decay_steps,
            warmup_steps: c.warmup_steps,
            max_norm: c.max_grad_norm,
            beta1: c.beta1,
            beta2: c.beta2,
        };
        rec.dispatch(&self.schedule, push.bytes(), [1, 1, 1])?;
        let push = k_adam::Push {
            n,
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
            weight_decay: c.weight_decay,
            split: tail.first,
            tail_lr_scale: tail.scale,
        };
        rec.dispatch(&self.step, push.bytes(), [kernels::groups_for(n, k_adam::WG), 1, 1])
    }
}
