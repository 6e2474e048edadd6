//! `occupancy_update.comp`: the occupancy grid of cleared sampling. Mode 0 writes a jittered
//! point per cell for the density MLP; mode 1 folds the density it produced into the grid
//! (`grid = max(DECAY * grid, sigma_c)`, from the warm-up step on).

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Mode: write the cells' sample points.
pub const MODE_POINTS: i32 = 0;
/// Mode: fold the density into the grid.
pub const MODE_UPDATE: i32 = 1;
/// Decay of the grid per update, so that density the fit removed stops attracting samples.
pub const DECAY: f32 = 0.9;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "occupancy_update",
    spirv: super::spv!("occupancy_update"),
    bindings: &[
        BindingDecl { name: "positions", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "density_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "grid", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "optim_state", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 24,
    spec_count: 3,
};

/// Specialization constants: WG, RES, MODE.
pub fn spec(res: u32, mode: i32) -> [i32; 3] {
    [WG as i32, res as i32, mode]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Floats per row of the density output.
    pub d_stride: u32,
    /// First optimiser step at which the grid is filled.
    pub warmup: u32,
    /// Decay per update.
    pub decay: f32,
    /// Mixed into the points' jitter (0 in training; the probe index for the render grid).
    pub salt: u32,
    /// First cell of this chunk (cells in x-fastest order).
    pub first: u32,
    /// Cells in this chunk: their points and density rows are 0 .. count.
    pub count: u32,
}
super::push_size!(Push, 24);

/// The chunks (first cell, cells) in which a grid of `cells` cells is updated through a batch
/// of `rows` rows.
pub fn chunks(cells: u32, rows: u32) -> impl Iterator<Item = (u32, u32)> {
    let rows = rows.max(1);
    (0..cells.div_ceil(rows)).map(move |k| (k * rows, rows.min(cells - k * rows)))
}

/// Named buffers.
pub struct Bindings {
    /// 3 floats per cell of the chunk (mode 0).
    pub positions: BufferSlice,
    /// Density MLP output rows, one per cell of the chunk (mode 1).
    pub density_out: BufferSlice,
    /// RES^3 sigma_c.
    pub grid: BufferSlice,
    /// Optimiser state (step).
    pub optim_state: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 4] {
        [self.positions, self.density_out, self.grid, self.optim_state]
    }
}
