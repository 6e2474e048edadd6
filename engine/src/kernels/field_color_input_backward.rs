//! `field_color_input_backward.comp`: colour-input gradients back to the density MLP's
//! geometry outputs.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "field_color_input_backward",
    spirv: super::spv!("field_color_input_backward"),
    bindings: &[
        BindingDecl { name: "c_din", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "d_grads", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 12,
    spec_count: 2,
};

/// Specialization constants: WG, GEO.
pub fn spec(geo: u32) -> [i32; 2] {
    [WG as i32, geo as i32]
}

pub use super::field_color_input::Push;

/// Named buffers.
pub struct Bindings {
    /// Colour MLP input gradient rows.
    pub c_din: BufferSlice,
    /// Density MLP output gradient rows.
    pub d_grads: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 2] {
        [self.c_din, self.d_grads]
    }
}
