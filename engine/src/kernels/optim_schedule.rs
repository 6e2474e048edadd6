//! `optim_schedule.comp`: second pass of the gradient norm and the per-step optimiser
//! decisions (skip on non-finite, clip scale, learning rate, bias corrections), on the GPU.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "optim_schedule",
    spirv: super::spv!("optim_schedule"),
    bindings: &[
        BindingDecl { name: "partials", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "state", kind: BindingKind::Storage, access: Access::ReadWrite },
    ],
    push_size: 32,
    spec_count: 1,
};

/// The optimiser state words, as the kernel keeps them.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct State {
    /// Applied steps.
    pub step: u32,
    /// Skipped steps (non-finite gradients).
    pub skipped: u32,
    /// Global gradient norm of the last step (before clipping).
    pub grad_norm: f32,
    /// Learning rate of the last applied step.
    pub lr: f32,
    /// Clip scale of the last applied step.
    pub scale: f32,
    /// 1 if the last step was skipped.
    pub skip_now: u32,
    /// 1 - beta1^t.
    pub bc1: f32,
    /// 1 - beta2^t.
    pub bc2: f32,
    /// sum_{k<t} beta1^k (bc1 = (1 - beta1) * sum1, free of cancellation).
    pub sum1: f32,
    /// sum_{k<t} beta2^k.
    pub sum2: f32,
}

/// Bytes of [`State`] (what a snapshot saves).
pub const STATE_BYTES: u64 = 40;
const _: () = assert!(std::mem::size_of::<State>() == STATE_BYTES as usize);

/// Bytes of the state buffer: the [`State`], then the host's [`Schedule`].
pub const STATE_BUFFER_BYTES: u64 = STATE_BYTES + SCHEDULE_BYTES;

/// Decay progress of optimiser step `t` (from 1) on the configured pace, as the push constants
/// give it: `min(t - 1, decay_steps) / decay_steps`, 0 without a decay or before the first step.
pub fn paced_progress(t: u32, decay_steps: u32) -> f64 {
    if decay_steps == 0 || t == 0 {
        return 0.0;
    }
    f64::from((t - 1).min(decay_steps)) / f64::from(decay_steps)
}

/// A learning-rate schedule the host writes after the [`State`] between submits: applied step
/// t decays at progress `clamp(p0 + (t - 1 - base) * dp, 0, 1)` instead of the push constants'
/// `min(t - 1, decay_steps) / decay_steps`. A fit with a time budget knows its steps only as
/// they run, so the host re-plans them before each submit. All zero: the push constants'.
/// With `on`, a `tail_lr_scale` above 0 also replaces the learning-rate factor of the
/// parameters' tail that `adam` was recorded with: the host knows only when the frames arrive
/// whether they carry measured depth, which sets the medium's rate
/// (`FitConfig::medium_lr_scale_for`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Schedule {
    /// Steps applied before the first step this schedule plans.
    pub base: u32,
    /// Progress of step `base + 1`.
    pub p0: f32,
    /// Progress per applied step.
    pub dp: f32,
    /// 1: this schedule; 0: the push constants'.
    pub on: u32,
    /// The factor on the tail's learning rate (0: the one `adam` was recorded with).
    pub tail_lr_scale: f32,
}

/// Bytes of [`Schedule`].
pub const SCHEDULE_BYTES: u64 = 20;
const _: () = assert!(std::mem::size_of::<Schedule>() == SCHEDULE_BYTES as usize);

impl Schedule {
    /// The little-endian words the kernel reads.
    pub fn to_bytes(&self) -> [u8; SCHEDULE_BYTES as usize] {
        let mut b = [0u8; SCHEDULE_BYTES as usize];
        let words = [self.base, self.p0.to_bits(), self.dp.to_bits(), self.on, self.tail_lr_scale.to_bits()];
        for (i, w) in words.into_iter().enumerate() {
            b[4 * i..4 * i + 4].copy_from_slice(&w.to_le_bytes());
        }
        b
    }
}

impl State {
    /// Decodes the state from 10 little-endian words.
    pub fn from_bytes(b: &[u8]) -> State {
        let w = |i: usize| u32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]);
        State {
            step: w(0),
            skipped: w(1),
            grad_norm: f32::from_bits(w(2)),
            lr: f32::from_bits(w(3)),
            scale: f32::from_bits(w(4)),
            skip_now: w(5),
            bc1: f32::from_bits(w(6)),
            bc2: f32::from_bits(w(7)),
            sum1: f32::from_bits(w(8)),
            sum2: f32::from_bits(w(9)),
        }
    }
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Partials to add (grad_norm::GROUPS).
    pub groups: u32,
    /// Initial learning rate.
    pub lr0: f32,
    /// Learning rate reached after `decay_steps`.
    pub lr_final: f32,
    /// Steps of exponential decay (0: constant).
    pub decay_steps: u32,
    /// Steps of linear warm-up (0: none).
    pub warmup_steps: u32,
    /// Global-norm clip threshold (0: no clipping).
    pub max_norm: f32,
    /// Adam beta1.
    pub beta1: f32,
    /// Adam beta2.
    pub beta2: f32,
}
super::push_size!(Push, 32);

/// Named buffers.
pub struct Bindings {
    /// Output of grad_norm.
    pub partials: BufferSlice,
    /// The optimiser state ([`STATE_BUFFER_BYTES`]).
    pub state: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 2] {
        [self.partials, self.state]
    }
}
