//! `field_color_input.comp`: geometry features + SH(direction) as the colour MLP's input.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "field_color_input",
    spirv: super::spv!("field_color_input"),
    bindings: &[
        BindingDecl { name: "d_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "dirs", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "c_in", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 12,
    spec_count: 4,
};

/// Specialization constants: WG, GEO, SAMPLES, VIEW_DEPENDENT.
pub fn spec(geo: u32, samples: u32, view_dependent: bool) -> [i32; 4] {
    [WG as i32, geo as i32, samples as i32, i32::from(view_dependent)]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Samples.
    pub samples: u32,
    /// Floats per density-output row.
    pub d_stride: u32,
    /// Floats per colour-input row.
    pub in_stride: u32,
}
super::push_size!(Push, 12);

/// Named buffers.
pub struct Bindings {
    /// Density MLP output rows.
    pub d_out: BufferSlice,
    /// Ray directions.
    pub dirs: BufferSlice,
    /// Colour MLP input rows.
    pub c_in: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 3] {
        [self.d_out, self.dirs, self.c_in]
    }
}
