//! `adam.comp`: one AdamW step over the flat parameter buffer using the decisions of
//! `optim_schedule`, then clears the gradients.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "adam",
    spirv: super::spv!("adam"),
    bindings: &[
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "adam_m", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "adam_v", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "state", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 28,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Number of parameters.
    pub n: u32,
    /// Adam beta1.
    pub beta1: f32,
    /// Adam beta2.
    pub beta2: f32,
    /// Adam epsilon.
    pub eps: f32,
    /// Decoupled weight decay.
    pub weight_decay: f32,
    /// First parameter that steps at `tail_lr_scale` times the rate.
    pub split: u32,
    /// The rate's factor from `split` on.
    pub tail_lr_scale: f32,
}
super::push_size!(Push, 28);

/// Named buffers.
pub struct Bindings {
    /// Parameters.
    pub params: BufferSlice,
    /// Gradients (cleared after the step).
    pub grads: BufferSlice,
    /// First moments.
    pub adam_m: BufferSlice,
    /// Second moments.
    pub adam_v: BufferSlice,
    /// Optimiser state.
    pub state: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 5] {
        [self.params, self.grads, self.adam_m, self.adam_v, self.state]
    }
}
