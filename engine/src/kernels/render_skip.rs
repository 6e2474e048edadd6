//! `render_skip.comp`: which samples of a render round are evaluated (empty-space skipping
//! through the render grid, early termination on the clear transmittance) and their rows; the
//! spec is [`crate::reference::skipping`].

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Row of a skipped sample.
pub const NONE: u32 = u32::MAX;
/// Bytes of the counter buffer: the rows counter (16 B), then up to
/// [`MAX_DISPATCHES`] indirect dispatch commands of 12 B.
pub const COUNTER_BYTES: u64 = 16 + 12 * MAX_DISPATCHES as u64;
/// Indirect dispatches a round can have ([`crate::kernels::render_dispatch`]).
pub const MAX_DISPATCHES: usize = 15;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "render_skip",
    spirv: super::spv!("render_skip"),
    bindings: &[
        BindingDecl { name: "samples", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "positions", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "dirs", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "grid", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "slot_raw", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "tau", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "slot_row", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "row_pos", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "row_dir", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "counter", kind: BindingKind::Storage, access: Access::ReadWrite },
    ],
    push_size: 16,
    spec_count: 3,
};

/// Specialization constants: WG, SAMPLES, RES.
pub fn spec(samples: u32, res: u32) -> [i32; 3] {
    [WG as i32, samples as i32, res as i32]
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
    /// The previous round's samples per ray (0 in the first round).
    pub previous: u32,
}
super::push_size!(Push, 16);

/// Named buffers.
pub struct Bindings {
    /// sample_rays' samples (delta).
    pub samples: BufferSlice,
    /// Contracted positions, 3 floats per sample.
    pub positions: BufferSlice,
    /// 4 floats per ray.
    pub dirs: BufferSlice,
    /// RES^3 max sigma_c.
    pub grid: BufferSlice,
    /// Raw density per sample (render_scatter's).
    pub slot_raw: BufferSlice,
    /// Clear optical depth per ray.
    pub tau: BufferSlice,
    /// Row per sample, or [`NONE`].
    pub slot_row: BufferSlice,
    /// 3 floats per row.
    pub row_pos: BufferSlice,
    /// 4 floats per row.
    pub row_dir: BufferSlice,
    /// [`COUNTER_BYTES`]: rows, then the indirect commands.
    pub counter: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 10] {
        [
            self.samples,
            self.positions,
            self.dirs,
            self.grid,
            self.slot_raw,
            self.tau,
            self.slot_row,
            self.row_pos,
            self.row_dir,
            self.counter,
        ]
    }
}
