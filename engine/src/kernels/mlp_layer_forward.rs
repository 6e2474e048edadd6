//! `mlp_layer_forward.comp`: one dense layer `y = act(W x + b)`, one invocation per few rows,
//! weights from a uniform buffer (the fast path on lavapipe), biases from the parameter SSBO.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::LayerLayout;

/// Workgroup size (invocations per workgroup).
pub const WG: u32 = 64;
/// Rows one invocation computes for `layer` (each weight load feeds that many): as many as keep
/// its input rows within 64 vec4 (256 floats a lane), 2 to 8. A 100-step street fit (32-wide
/// layers, this kernel's ms per 10 steps): 2 rows 485-553, 4 rows 367-401, 8 rows 318-360.
pub fn rows_per_invocation(layer: &LayerLayout) -> u32 {
    (64 / (layer.n_in / 4).max(1)).clamp(2, 8)
}

/// Workgroups for `rows` rows.
pub fn groups(layer: &LayerLayout, rows: u32) -> [u32; 3] {
    [super::groups_for(rows.div_ceil(rows_per_invocation(layer)), WG), 1, 1]
}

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
    spec_count: 5,
};

/// Specialization constants: WG, IN4, OUT, ACT, R.
pub fn spec(layer: &LayerLayout) -> [i32; 5] {
    [WG as i32, (layer.n_in / 4) as i32, layer.n_out as i32, layer.act as i32, rows_per_invocation(layer) as i32]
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
