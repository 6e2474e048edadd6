//! `field_head_backward.comp`: gradients through the field head; shared medium and background
//! gradients as per-workgroup partial sums (8 floats each) for `reduce_partials`.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Floats of partial sums per workgroup.
pub const PARTIAL_FLOATS: u32 = 8;

const BINDINGS: &[BindingDecl] = &[
    BindingDecl { name: "d_out", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "sg", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "rg", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "c_grads", kind: BindingKind::Storage, access: Access::Write },
    BindingDecl { name: "d_grads", kind: BindingKind::Storage, access: Access::Write },
    BindingDecl { name: "partials", kind: BindingKind::Storage, access: Access::Write },
    BindingDecl { name: "pos", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "grads", kind: BindingKind::Storage, access: Access::ReadWrite },
];

/// Compare-and-swap variant (core Vulkan).
pub static DECL: KernelDecl = KernelDecl {
    name: "field_head_backward",
    spirv: super::spv!("field_head_backward"),
    bindings: BINDINGS,
    push_size: 24,
    spec_count: 3,
};

/// Float-atomic variant.
pub static DECL_ATOMIC_FLOAT: KernelDecl = KernelDecl {
    name: "field_head_backward_atomic_float",
    spirv: super::spv!("field_head_backward_atomic_float"),
    bindings: BINDINGS,
    push_size: 24,
    spec_count: 3,
};

/// Fixed-point variant (binding 8 is the deterministic mode's accumulator).
pub static DECL_FIXED: KernelDecl = KernelDecl {
    name: "field_head_backward_fixed",
    spirv: super::spv!("field_head_backward_fixed"),
    bindings: BINDINGS,
    push_size: 24,
    spec_count: 3,
};

/// The variant for a device and mode: fixed point when deterministic, else float atomics
/// when available, else compare-and-swap.
pub fn decl(float_atomics: bool, deterministic: bool) -> &'static KernelDecl {
    match (deterministic, float_atomics) {
        (true, _) => &DECL_FIXED,
        (false, true) => &DECL_ATOMIC_FLOAT,
        (false, false) => &DECL,
    }
}

pub use super::field_head::spec;

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Samples.
    pub samples: u32,
    /// Floats per density-output row.
    pub d_stride: u32,
    /// Floats per colour-output row.
    pub c_stride: u32,
    /// First float of the medium block in params.
    pub medium_offset: u32,
    /// First float of the medium grid (MEDIUM 2).
    pub grid_offset: u32,
    /// Grid vertices per axis (MEDIUM 2).
    pub grid: u32,
}
super::push_size!(Push, 24);

/// Named buffers.
pub struct Bindings {
    /// Density MLP output rows.
    pub d_out: BufferSlice,
    /// render_loss sample gradients.
    pub sample_grads: BufferSlice,
    /// render_loss ray gradients.
    pub ray_grads: BufferSlice,
    /// Parameters.
    pub params: BufferSlice,
    /// Colour MLP output gradient rows.
    pub c_grads: BufferSlice,
    /// Density MLP output gradient rows (column 0).
    pub d_grads: BufferSlice,
    /// Workgroup partial sums.
    pub partials: BufferSlice,
    /// Contracted sample positions.
    pub pos: BufferSlice,
    /// Parameter gradients (the medium grid's are added atomically).
    pub grads: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 9] {
        [
            self.d_out,
            self.sample_grads,
            self.ray_grads,
            self.params,
            self.c_grads,
            self.d_grads,
            self.partials,
            self.pos,
            self.grads,
        ]
    }
}
