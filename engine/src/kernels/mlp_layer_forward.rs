//! `mlp_layer_forward.comp`: one dense layer `y = act(W x + b)`, one invocation per two rows,
//! weights from a uniform buffer (the fast path on lavapipe), biases from the parameter SSBO.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::LayerLayout;

/// Workgroup size (invocations per workgroup).
pub const WG: u32 = 64;
/// Rows computed by one invocation (each weight load feeds this many rows).
pub const ROWS_PER_INVOCATION: u32 = 2;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "mlp_layer_forward",
    spirv: super::spv!("mlp_layer_forward"),
    bindings: &[
        BindingDecl { name: "x", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "y", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "w", kind: BindingKind::Uniform, access: Access::Read },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 8,
    spec_count: 4,
};

/// Specialization constants: WG, IN4, OUT, ACT.
pub fn spec(layer: &LayerLayout) -> [i32; 4] {
    [WG as i32, (layer.n_in / 4) as i32, layer.n_out as i32, layer.act as i32]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rows to process.
    pub rows: u32,
    /// Float offset of the layer's biases in `params`.
    pub bias_offset: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// Layer input, rows x n_in (padded).
    pub x: BufferSlice,
    /// Layer output, rows x n_out (padded).
    pub y: BufferSlice,
    /// The layer's weights W\[out\]\[in\], bound as a uniform buffer.
    pub w: BufferSlice,
    /// The whole parameter buffer (biases are read at `bias_offset`).
    pub params: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.x, self.y, self.w, self.params]
    }
}
