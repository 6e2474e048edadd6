//! `render_dispatch.comp`: a render round's indirect workgroup counts from the rows that
//! render_skip counted.

use super::render_skip::MAX_DISPATCHES;
use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "render_dispatch",
    spirv: super::spv!("render_dispatch"),
    bindings: &[BindingDecl { name: "counter", kind: BindingKind::Storage, access: Access::ReadWrite }],
    push_size: 64,
    spec_count: 0,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Dispatches (at most [`MAX_DISPATCHES`]).
    pub dispatches: u32,
    /// Rows one workgroup of each dispatch covers.
    pub per_group: [u32; MAX_DISPATCHES],
}
super::push_size!(Push, 64);

/// Byte offset of dispatch `i`'s command in the counter buffer.
pub fn command_offset(i: usize) -> u64 {
    16 + 12 * i as u64
}

/// Named buffers.
pub struct Bindings {
    /// render_skip's counter buffer.
    pub counter: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 1] {
        [self.counter]
    }
}
