//! `frame_upload.comp`: one chunk of a frame from the staging buffer into the frame buffers
//! (camera words, RGBA8 pixels, z-depth) and the training list, by a program recorded once.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Header words before the camera words: slot, first pixel, count, training-list words.
pub const HEADER: usize = 8;
/// The slot value that leaves the cameras as they are.
pub const NO_SLOT: u32 = u32::MAX;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "frame_upload",
    spirv: super::spv!("frame_upload"),
    bindings: &[
        BindingDecl { name: "source", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "cameras", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "pixels", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "depth", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "train_frames", kind: BindingKind::Storage, access: Access::Write },
    ],
    push_size: 8,
    spec_count: 1,
};

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Words of the training list region (frames + 1).
    pub train_capacity: u32,
    /// Pixels per chunk.
    pub chunk: u32,
}
super::push_size!(Push, 8);

impl Push {
    /// Words of the source region: header, camera, training list, pixels and depth of a chunk.
    pub fn source_words(&self) -> usize {
        HEADER + super::sample_rays::CAM + self.train_capacity as usize + 2 * self.chunk as usize
    }

    /// Word index of the chunk's first pixel in the source.
    pub fn pixel_words(&self) -> usize {
        HEADER + super::sample_rays::CAM + self.train_capacity as usize
    }
}

/// Named buffers.
pub struct Bindings {
    /// The staging region holding the chunk.
    pub source: BufferSlice,
    /// CAM words per camera slot.
    pub cameras: BufferSlice,
    /// RGBA8 per pixel.
    pub pixels: BufferSlice,
    /// z-depth per pixel.
    pub depth: BufferSlice,
    /// The training list: its count, then frame indices.
    pub train_frames: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 5] {
        [self.source, self.cameras, self.pixels, self.depth, self.train_frames]
    }
}
