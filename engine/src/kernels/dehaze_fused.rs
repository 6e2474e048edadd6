//! `dehaze_fused.comp`: every pixel of a frame dehazed, fused from every frame that sees its
//! measured (or, for a clip without depth, fitted) surface (the spec is [`crate::reference::fusion::dehaze_pixel`]).

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::reference::fusion::{Mode, NoiseModel};
use crate::reference::height_fog::HeightProfile;

/// Workgroup size.
pub const WG: u32 = 64;
/// Floats per output pixel: colour (compositing space), standard deviation, views fused, 1 if
/// fused, the observation's weight in the colour
/// ([`crate::reference::fusion::Dehazed::observed`]), one unused.
pub const OUT: usize = 8;
/// Bytes of the [`params`] record.
pub const PARAMS_BYTES: u64 = 112;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "dehaze_fused",
    spirv: super::spv!("dehaze_fused"),
    bindings: &[
        BindingDecl { name: "cameras", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "pixels", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "depth", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "surfaces", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "target", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "out", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 4,
    spec_count: 2,
};

/// Specialization constants: WG, LINEAR.
pub fn spec(linear: bool) -> [i32; 2] {
    [WG as i32, i32::from(linear)]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Output pixels in the chunk.
    pub count: u32,
}
super::push_size!(Push, 4);

/// The medium and noise model of a dehaze, as the kernel reads them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fusion {
    /// What is done.
    pub mode: Mode,
    /// The fused views' paths: through a homogeneous extinction (1 / scene unit), or with None
    /// through each view's rendered transmission ([`crate::reference::fusion::PathMedium::Rendered`]).
    pub sigma_p: Option<f64>,
    /// With `sigma_p`: a height fog of this profile, sigma_p being its extinction at the base
    /// ([`crate::reference::fusion::PathMedium::Height`]); None: homogeneous.
    pub height: Option<HeightProfile>,
    /// Airlight, compositing space.
    pub airlight: [f64; 3],
    /// The noise model.
    pub noise: NoiseModel,
    /// The frames' depth is the fit's prior, not a measurement (a clip whose depth was read from
    /// its haze): a pixel's fitted surface is fused where the fog lets it through
    /// ([`crate::reference::fusion::fitted_surface_fused`]); false: the measured surfaces (and
    /// the holes amid them).
    pub fitted_surfaces: bool,
}

/// The parameter record: frame `frame`'s pixels from `first`, with `frames` views.
pub fn params(frame: u32, first: u32, frames: u32, f: &Fusion) -> [u8; PARAMS_BYTES as usize] {
    let mode = match f.mode {
        Mode::AsIs => 0u32,
        Mode::PerPixel => 1,
        Mode::Fused if f.sigma_p.is_some() && f.height.is_some() => 4,
        Mode::Fused if f.sigma_p.is_some() => 2,
        Mode::Fused => 3,
    };
    let n = &f.noise;
    let h = f.height.unwrap_or(HeightProfile { up: [0.0, 1.0, 0.0], base: 0.0, scale: f64::INFINITY });
    let floats = [
        f.sigma_p.unwrap_or(0.0),
        f.airlight[0],
        f.airlight[1],
        f.airlight[2],
        n.observation,
        n.optical_depth_rel,
        n.airlight,
        n.resampling,
        n.render,
        n.occlusion_rel,
        n.max_footprint_ratio,
        n.min_transmission,
        n.consistency_sigmas,
        n.misregistration,
        n.blend,
        h.up[0],
        h.up[1],
        h.up[2],
        h.base,
        h.scale.min(f64::from(f32::MAX)),
        crate::reference::fusion::AIRLIGHT_LIKE_CHI2,
        crate::reference::fusion::HOLE_MIN_NEIGHBOURS as f64,
    ];
    let mut b = [0u8; PARAMS_BYTES as usize];
    for (k, v) in [frame, first, frames, mode].iter().enumerate() {
        b[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
    for (k, v) in floats.iter().enumerate() {
        b[16 + 4 * k..20 + 4 * k].copy_from_slice(&(*v as f32).to_le_bytes());
    }
    let at = 16 + 4 * floats.len();
    b[at..at + 4].copy_from_slice(&u32::from(f.fitted_surfaces).to_le_bytes());
    b
}

/// Named buffers.
pub struct Bindings {
    /// CAM words per camera.
    pub cameras: BufferSlice,
    /// RGBA8 per pixel of every frame.
    pub pixels: BufferSlice,
    /// z-depth per pixel of every frame (0 = none).
    pub depth: BufferSlice,
    /// render_surface's surfaces.
    pub surfaces: BufferSlice,
    /// render_surface's target.
    pub target: BufferSlice,
    /// The [`params`] record.
    pub params: BufferSlice,
    /// [`OUT`] floats per pixel of the chunk.
    pub out: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 7] {
        [self.cameras, self.pixels, self.depth, self.surfaces, self.target, self.params, self.out]
    }
}
