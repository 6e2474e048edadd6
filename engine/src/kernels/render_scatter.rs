//! `render_scatter.comp`: a render round's network outputs from the evaluated rows back to
//! the samples (zero clear density for the skipped ones), for field_head.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Floats per sample in `slot_rgb`.
pub const RGB_STRIDE: u32 = 4;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "render_scatter",
    spirv: super::spv!("render_scatter"),
    bindings: &[
        BindingDecl { name: "slot_row", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "density_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "color_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "slot_raw", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "slot_rgb", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 20,
    spec_count: 2,
};

/// Specialization constants: WG, SAMPLES.
pub fn spec(samples: u32) -> [i32; 2] {
    [WG as i32, samples as i32]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rays in the chunk.
    pub rays: u32,
    /// The round's first sample of each ray.
    pub first: u32,
    /// The round's samples per ray.
    pub count: u32,
    /// Floats per density output row.
    pub d_stride: u32,
    /// Floats per colour output row.
    pub c_stride: u32,
}
super::push_size!(Push, 20);

/// Named buffers.
pub struct Bindings {
    /// Row per sample.
    pub slot_row: BufferSlice,
    /// The density network's output rows.
    pub density_out: BufferSlice,
    /// The colour network's output rows.
    pub color_out: BufferSlice,
    /// Raw density per sample.
    pub slot_raw: BufferSlice,
    /// [`RGB_STRIDE`] floats per sample.
    pub slot_rgb: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 5] {
        [self.slot_row, self.density_out, self.color_out, self.slot_raw, self.slot_rgb]
    }
}
