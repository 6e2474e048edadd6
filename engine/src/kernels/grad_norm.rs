//! `grad_norm.comp`: first pass of the global gradient norm; per workgroup the sum of
//! squares of the finite gradients and the count of non-finite ones.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Workgroups (fixed, so the partials buffer has a fixed size): 2 floats each.
pub const GROUPS: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "grad_norm",
    spirv: super::spv!("grad_norm"),
    bindings: &[
        BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "partials", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 4,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Number of gradients.
    pub n: u32,
}
super::push_size!(Push, 4);

/// Named buffers.
pub struct Bindings {
    /// The flat gradient buffer.
    pub grads: BufferSlice,
    /// 2 x GROUPS floats.
    pub partials: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 2] {
        [self.grads, self.partials]
    }
}
