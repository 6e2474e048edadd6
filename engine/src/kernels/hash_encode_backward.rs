//! `hash_encode_backward.comp`: scatters encoding gradients into the hash tables with float
//! atomics (merged across a subgroup on the coarse levels where the device can), the
//! compare-and-swap fallback, or fixed point.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, Capabilities, KernelDecl};
use crate::model::FieldLayout;

pub use super::hash_encode::WG;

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

/// Float atomics, with the lanes of a subgroup that share a cell of one of the first
/// `MERGED_LEVELS` levels summing first (spec constant 3).
pub static DECL_MERGED: KernelDecl = KernelDecl {
    name: "hash_encode_backward_merged",
    spirv: super::spv!("hash_encode_backward_merged"),
    bindings: BINDINGS,
    push_size: 8,
    spec_count: 4,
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

/// The variant a fit uses: fixed point when deterministic, else float atomics when available.
/// Not the merged one: on lavapipe it was slower at every merge depth (`bench micro`,
/// 2026-12-24, two runs: ray-ordered points 2.00 / 1.44 M points/s plain, 1.46 / 0.92 merging
/// the coarsest level, 0.83 / 0.29 merging nine; a lavapipe atomic add costs about 2.5 ns
/// whether or not another lane or thread hits the entry, and the subgroup passes cost more
/// than the adds they save). It stays in
/// the micro-benchmark for devices where coarse-level contention is what costs (real GPUs).
pub fn decl(caps: &Capabilities, deterministic: bool) -> &'static KernelDecl {
    match (deterministic, caps.float32_atomic_add) {
        (true, _) => &DECL_FIXED,
        (false, true) => &DECL_ATOMIC_FLOAT,
        (false, false) => &DECL_ATOMIC_CAS,
    }
}

/// The specialization constants of variant `decl` for `layout`: the merged one also takes the
/// levels it merges (those no finer than `merge_max_resolution`; the others ignore it).
pub fn spec(decl: &KernelDecl, layout: &FieldLayout, merge_max_resolution: u32) -> Vec<i32> {
    let mut s = super::hash_encode::spec(layout).to_vec();
    if decl.spec_count == 4 {
        s.push(layout.levels.iter().filter(|l| l.resolution <= merge_max_resolution).count() as i32);
    }
    s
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
