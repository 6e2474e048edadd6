//! `hash_encode_backward.comp`: scatters encoding gradients into the hash tables with float
//! atomics or the compare-and-swap fallback.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

pub use super::hash_encode::{spec, WG};

const BINDINGS: &[BindingDecl] = &[
    BindingDecl { name: "pos", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "levels", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "d_enc", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::ReadWrite },
];

/// Float-atomic variant.
pub static DECL_ATOMIC_FLOAT: KernelDecl = KernelDecl {
    name: "hash_encode_backward_atomic_float",
    spirv: super::spv!("hash_encode_backward_atomic_float"),
    bindings: BINDINGS,
    push_size: 8,
    spec_count: 3,
};

/// Compare-and-swap variant.
pub static DECL_ATOMIC_CAS: KernelDecl = KernelDecl {
    name: "hash_encode_backward_atomic_cas",
    spirv: super::spv!("hash_encode_backward_atomic_cas"),
    bindings: BINDINGS,
    push_size: 8,
    spec_count: 3,
};

/// Fixed-point variant (64-bit integer atomics into an accumulator that
/// [`super::fixed_to_float`] adds to the gradients): the deterministic mode.
pub static DECL_FIXED: KernelDecl = KernelDecl {
    name: "hash_encode_backward_fixed",
    spirv: super::spv!("hash_encode_backward_fixed"),
    bindings: BINDINGS,
    push_size: 8,
    spec_count: 3,
};

/// The variant for a device and mode: fixed point when deterministic, else float atomics
/// when available.
pub fn decl(float_atomics: bool, deterministic: bool) -> &'static KernelDecl {
    match (deterministic, float_atomics) {
        (true, _) => &DECL_FIXED,
        (false, true) => &DECL_ATOMIC_FLOAT,
        (false, false) => &DECL_ATOMIC_CAS,
    }
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Points.
    pub points: u32,
    /// Floats per d_enc row.
    pub in_stride: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// 3 floats per point.
    pub pos: BufferSlice,
    /// The level table.
    pub levels: BufferSlice,
    /// Gradient rows of the encoding.
    pub d_enc: BufferSlice,
    /// Parameter gradients (accumulated).
    pub grads: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.pos, self.levels, self.d_enc, self.grads]
    }
}
