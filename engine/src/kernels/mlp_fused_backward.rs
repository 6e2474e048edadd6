//! `mlp_fused_backward.comp`: backpropagation through the whole MLP in one dispatch; leaves
//! `dz` of every layer in the gradient blocks for the weight-gradient pass.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

pub use super::mlp_fused_forward::{spec, SHARED_FLOATS, WG};

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "mlp_fused_backward",
    spirv: super::spv!("mlp_fused_backward"),
    bindings: &[
        BindingDecl { name: "acts", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "dx", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 16,
    spec_count: 7,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rows to process.
    pub rows: u32,
    /// Rows per activation block.
    pub capacity: u32,
    /// Float offset of the network in `params`.
    pub param_base: u32,
    /// 1 to write the input gradient.
    pub write_dx: u32,
}
super::push_size!(Push, 16);

/// Named buffers.
pub struct Bindings {
    /// All layers' outputs from the forward pass.
    pub acts: BufferSlice,
    /// Output gradient in the last block on entry; dz of every layer on exit.
    pub grads: BufferSlice,
    /// Input gradient, rows x n_in (padded).
    pub dx: BufferSlice,
    /// The parameter buffer.
    pub params: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.acts, self.grads, self.dx, self.params]
    }
}
