//! `reduce_partials.comp`: `dst[off + k] += sum_c partials[c * count + k]`, the deterministic
//! second pass of chunked reductions.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "reduce_partials",
    spirv: super::spv!("reduce_partials"),
    bindings: &[
        BindingDecl { name: "partials", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "dst", kind: BindingKind::Storage, access: Access::ReadWrite },
    ],
    push_size: 12,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Values per chunk.
    pub count: u32,
    /// Chunks to add up.
    pub chunks: u32,
    /// Float offset in `dst`.
    pub dst_offset: u32,
}
super::push_size!(Push, 12);

/// Named buffers.
pub struct Bindings {
    /// chunks x count partial sums.
    pub partials: BufferSlice,
    /// Accumulated into.
    pub dst: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 2] {
        [self.partials, self.dst]
    }
}
