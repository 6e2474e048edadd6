//! `hash_encode.comp`: multiresolution hash encoding of contracted positions.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::field_layout::{FieldLayout, GridLevel};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "hash_encode",
    spirv: super::spv!("hash_encode"),
    bindings: &[
        BindingDecl { name: "pos", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "levels", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "enc", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 8,
    spec_count: 3,
};

/// Specialization constants: WG, LEVELS, FEATURES.
pub fn spec(layout: &FieldLayout) -> [i32; 3] {
    [WG as i32, layout.levels.len() as i32, layout.config.grid.features as i32]
}

/// The level table the kernels read: uvec4(resolution, entries, hashed, offset) per level,
/// offsets relative to the start of the bound parameter buffer. Every offset is even: the
/// encoding reads the table in pairs of floats (the layout starts each level on 64 floats).
pub fn level_table(levels: &[GridLevel], param_base: u32) -> Vec<u32> {
    debug_assert!(levels.iter().all(|l| (param_base + l.offset) % 2 == 0), "a grid level starts on an odd float");
    levels.iter().flat_map(|l| [l.resolution, l.entries, u32::from(l.hashed), param_base + l.offset]).collect()
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Points to encode.
    pub points: u32,
    /// Floats per output row.
    pub out_stride: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// 3 floats per point, in [0, 1].
    pub pos: BufferSlice,
    /// The level table.
    pub levels: BufferSlice,
    /// Parameter buffer.
    pub params: BufferSlice,
    /// Output rows.
    pub enc: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.pos, self.levels, self.params, self.enc]
    }
}
