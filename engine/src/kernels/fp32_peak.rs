//! `fp32_peak.comp`: eight independent vec4 multiply-add chains per invocation, 64 FLOP per
//! iteration; the benchmark's measure of the device's FP32 peak.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// FLOP per invocation and iteration.
pub const FLOP_PER_ITERATION: u64 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "fp32_peak",
    spirv: super::spv!("fp32_peak"),
    bindings: &[BindingDecl { name: "outv", kind: BindingKind::Storage, access: Access::Write }],
    push_size: 12,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Loop iterations per invocation.
    pub iterations: u32,
    /// Multiplier (keep |m| < 1 so values stay finite).
    pub m: f32,
    /// Addend.
    pub c: f32,
}
super::push_size!(Push, 12);

/// Named buffers.
pub struct Bindings {
    /// One float per invocation.
    pub out: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 1] {
        [self.out]
    }
}
