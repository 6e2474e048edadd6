//! `render_surface.comp`: what the fusion needs of a render, kept on the GPU by the render
//! program (the spec is [`crate::reference::fusion::surface`]): each frame pixel's surface
//! distance, its standard deviation and the render's transmission, and the last rendered
//! camera's clear render and transmission.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Floats per frame pixel in `surfaces`: distance, its standard deviation, the render's
/// medium transmission.
pub const SURFACE: usize = 3;
/// Floats per pixel in `target`: clear render r, g, b (compositing space), transmission.
pub const TARGET: usize = 4;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "render_surface",
    spirv: super::spv!("render_surface"),
    bindings: &[
        BindingDecl { name: "cameras", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "rays", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "ray_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "render_params", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "surfaces", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "target", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 8,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rays in the chunk.
    pub rays: u32,
    /// Cameras below this index are frames (the new-camera slot has no surfaces).
    pub frames: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// CAM words per camera.
    pub cameras: BufferSlice,
    /// sample_rays' rays (slot 4: the measured distance, or -1).
    pub rays: BufferSlice,
    /// render_loss's outputs.
    pub ray_out: BufferSlice,
    /// Camera and first ray of the chunk.
    pub render_params: BufferSlice,
    /// [`SURFACE`] floats per pixel of every frame.
    pub surfaces: BufferSlice,
    /// [`TARGET`] floats per pixel of the largest camera.
    pub target: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 6] {
        [self.cameras, self.rays, self.ray_out, self.render_params, self.surfaces, self.target]
    }
}
