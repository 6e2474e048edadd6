//! `field_head.comp`: densities, colours, medium and background from the network outputs.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "field_head",
    spirv: super::spv!("field_head"),
    bindings: &[
        BindingDecl { name: "d_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "c_out", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "samples", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "rays", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "pos", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "render_params", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 32,
    spec_count: 3,
};

/// Specialization constants: WG, SAMPLES, MEDIUM (0 none, 1 homogeneous, 2 grid field).
pub fn spec(samples: u32, medium: crate::model::MediumKind) -> [i32; 3] {
    [WG as i32, samples as i32, medium.shader_branch()]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Samples.
    pub samples: u32,
    /// Floats per density-output row.
    pub d_stride: u32,
    /// Floats per colour-output row.
    pub c_stride: u32,
    /// First float of the medium block in params.
    pub medium_offset: u32,
    /// Scale on sigma_p (1 while fitting; k for re-rendering at another density), unless
    /// `fog_from_render_params` is set.
    pub fog_scale: f32,
    /// First float of the medium grid (MEDIUM 2).
    pub grid_offset: u32,
    /// Grid vertices per axis (MEDIUM 2).
    pub grid: u32,
    /// 1: take the fog scale from the render parameters (one render program for every fog
    /// scale); 0: from `fog_scale`.
    pub fog_from_render_params: u32,
}
super::push_size!(Push, 32);

/// Named buffers.
pub struct Bindings {
    /// Density MLP output rows.
    pub d_out: BufferSlice,
    /// Colour MLP output rows.
    pub c_out: BufferSlice,
    /// Parameters.
    pub params: BufferSlice,
    /// render_loss samples.
    pub samples: BufferSlice,
    /// render_loss rays.
    pub rays: BufferSlice,
    /// Contracted sample positions.
    pub pos: BufferSlice,
    /// The render-parameter record ([`super::sample_rays::render_params`]).
    pub render_params: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 7] {
        [self.d_out, self.c_out, self.params, self.samples, self.rays, self.pos, self.render_params]
    }
}
