//! `mlp_layer_backward.comp`: input gradient of one dense layer. Turns the output gradient
//! into `dz = dy * act'(y)` in place and writes `dx = W^T dz`.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::LayerLayout;

// Same workgroup size as the forward kernel.
pub use super::mlp_layer_forward::WG;

/// Rows one invocation computes for `layer`: as many as keep its input-gradient accumulators
/// within 32 vec4 (128 floats a lane), 2 to 4; they are read and written for every output, so
/// they cost more than the forward kernel's read-only inputs when they spill. A 100-step street
/// fit (32-wide layers, this kernel's ms per 10 steps): 2 rows 599-659, 4 rows 485-524, 8 rows
/// 1632-1732.
pub fn rows_per_invocation(layer: &LayerLayout) -> u32 {
    (32 / (layer.n_in / 4).max(1)).clamp(2, 4)
}

/// Workgroups for `rows` rows.
pub fn groups(layer: &LayerLayout, rows: u32) -> [u32; 3] {
    [super::groups_for(rows.div_ceil(rows_per_invocation(layer)), WG), 1, 1]
}

/// Specialization constants: WG, IN4, OUT, ACT, R.
pub fn spec(layer: &LayerLayout) -> [i32; 5] {
    [WG as i32, (layer.n_in / 4) as i32, layer.n_out as i32, layer.act as i32, rows_per_invocation(layer) as i32]
}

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
    spec_count: 5,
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
