//! `mlp_weight_grad.comp`: `dW = dz^T x`, `db = sum dz` of one layer, in tiles of up to 8x8
//! over chunks of rows. Three SPIR-V variants of one source differ only in how chunk results are combined:
//! partial sums for a deterministic second pass (`reduce_partials`), float atomics, or the
//! compare-and-swap fallback for devices without float atomics.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::LayerLayout;
use serde::{Deserialize, Serialize};

/// Workgroup size (tiles per workgroup).
pub const WG: u32 = 64;
/// Rows summed by one invocation before its result is emitted.
pub const ROWS_PER_CHUNK: u32 = 256;

const BINDINGS_PARTIALS: &[BindingDecl] = &[
    BindingDecl { name: "x", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "dz", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "target", kind: BindingKind::Storage, access: Access::Write },
];
const BINDINGS_ATOMIC: &[BindingDecl] = &[
    BindingDecl { name: "x", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "dz", kind: BindingKind::Storage, access: Access::Read },
    BindingDecl { name: "target", kind: BindingKind::Storage, access: Access::ReadWrite },
];

/// Deterministic variant: writes per-chunk partial sums.
pub static DECL_PARTIALS: KernelDecl = KernelDecl {
    name: "mlp_weight_grad",
    spirv: super::spv!("mlp_weight_grad"),
    bindings: BINDINGS_PARTIALS,
    push_size: 12,
    spec_count: 6,
};
/// Float-atomic variant (needs shaderBufferFloat32AtomicAdd).
pub static DECL_ATOMIC_FLOAT: KernelDecl = KernelDecl {
    name: "mlp_weight_grad_atomic_float",
    spirv: super::spv!("mlp_weight_grad_atomic_float"),
    bindings: BINDINGS_ATOMIC,
    push_size: 12,
    spec_count: 6,
};
/// Compare-and-swap variant (core Vulkan only).
pub static DECL_ATOMIC_CAS: KernelDecl = KernelDecl {
    name: "mlp_weight_grad_atomic_cas",
    spirv: super::spv!("mlp_weight_grad_atomic_cas"),
    bindings: BINDINGS_ATOMIC,
    push_size: 12,
    spec_count: 6,
};

/// How weight gradients are combined across row chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradReduce {
    /// Partial sums and a second pass: deterministic, no optional features.
    Partials,
    /// atomicAdd on float (optional device feature).
    AtomicFloat,
    /// Compare-and-swap loop on uint: the fallback when float atomics are missing.
    AtomicCas,
}

impl GradReduce {
    /// The kernel variant.
    pub fn decl(self) -> &'static KernelDecl {
        match self {
            GradReduce::Partials => &DECL_PARTIALS,
            GradReduce::AtomicFloat => &DECL_ATOMIC_FLOAT,
            GradReduce::AtomicCas => &DECL_ATOMIC_CAS,
        }
    }
}

/// A tile's size in vec4s of outputs and of inputs: 4 x 2 (16 outputs x 8 inputs) where the
/// layer's widths allow, else the largest that divides them. Measured on lavapipe (a 100-step
/// street fit, this kernel's ms per 10 steps): 4x4 tiles 713, 8x8 400-460, 16x8 400, 16x16
/// 2200-2400 (the 256 accumulators spill); `bench micro`'s 64- and 128-wide layers: 8x8 245
/// and 347 ms, 16x8 194 and 259.
fn tile(layer: &LayerLayout) -> (u32, u32) {
    let side = |n4: u32, most: u32| [4, 2, 1].into_iter().find(|&t| t <= most && n4 % t == 0).unwrap_or(1);
    (side(layer.n_out / 4, 4), side(layer.n_in / 4, 2))
}

/// Specialization constants: WG, IN4, OUT, ROWS_PER_CHUNK, TJ4, TI4.
pub fn spec(layer: &LayerLayout) -> [i32; 6] {
    let (tj, ti) = tile(layer);
    [WG as i32, (layer.n_in / 4) as i32, layer.n_out as i32, ROWS_PER_CHUNK as i32, tj as i32, ti as i32]
}

/// Workgroups: x over the layer's tiles, y over row chunks.
pub fn groups(layer: &LayerLayout, rows: u32) -> [u32; 3] {
    let (tj, ti) = tile(layer);
    let tiles = (layer.n_out / 4 / tj) * (layer.n_in / 4 / ti);
    [super::groups_for(tiles, WG), chunks(rows), 1]
}

/// Row chunks for `rows` rows.
pub fn chunks(rows: u32) -> u32 {
    rows.div_ceil(ROWS_PER_CHUNK).max(1)
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rows of the batch.
    pub rows: u32,
    /// Float offset of the layer's first weight in `target`.
    pub target_offset: u32,
    /// Floats between consecutive chunks' results (0 for the atomic variants).
    pub chunk_stride: u32,
}
super::push_size!(Push, 12);

/// Named buffers.
pub struct Bindings {
    /// The layer's input rows.
    pub x: BufferSlice,
    /// The layer's dz rows.
    pub dz: BufferSlice,
    /// Partials buffer, or the gradient buffer for the atomic variants.
    pub target: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 3] {
        [self.x, self.dz, self.target]
    }
}
