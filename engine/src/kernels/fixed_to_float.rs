//! `fixed_to_float.comp`: adds the deterministic mode's fixed-point gradient sums to the
//! gradients and zeroes them (NaN everywhere when a summed value was not finite).

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// Bytes per accumulator element (int64).
pub const ELEMENT_BYTES: u64 = 8;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "fixed_to_float",
    spirv: super::spv!("fixed_to_float"),
    bindings: &[
        BindingDecl { name: "acc", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::ReadWrite },
    ],
    push_size: 4,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Gradients to convert (from index 0).
    pub count: u32,
}
super::push_size!(Push, 4);

/// Named buffers.
pub struct Bindings {
    /// One int64 per gradient, then the poison flag.
    pub acc: BufferSlice,
    /// The gradients.
    pub grads: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 2] {
        [self.acc, self.grads]
    }
}
