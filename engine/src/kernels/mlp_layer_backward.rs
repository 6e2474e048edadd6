//! `mlp_layer_backward.comp`: input gradient of one dense layer. Turns the output gradient
//! into `dz = dy * act'(y)` in place and writes `dx = W^T dz`.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

// Same workgroup, rows per invocation and specialization constants as the forward kernel.
pub use super::mlp_layer_forward::{spec, ROWS_PER_INVOCATION, WG};

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "mlp_layer_backward",
    spirv: super::spv!("mlp_layer_backward"),
    bindings: &[
        BindingDecl { name: "y", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "g", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "dx", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "w", kind: BindingKind::Uniform, access: Access::Read },
    ],
    push_size: 8,
    spec_count: 4,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rows to process.
    pub rows: u32,
    /// 1 to write `dx`, 0 to skip it (first layer without input gradients).
    pub write_dx: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// The layer's stored output.
    pub y: BufferSlice,
    /// dy on entry, dz on exit.
    pub grad: BufferSlice,
    /// Gradient with respect to the layer input.
    pub dx: BufferSlice,
    /// The layer's weights as a uniform buffer.
    pub w: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.y, self.grad, self.dx, self.w]
    }
}
