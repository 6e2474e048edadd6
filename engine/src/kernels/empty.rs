//! `empty.comp`: does nothing; the benchmark measures dispatch and submit overhead with it.

use crate::gpu::KernelDecl;

/// Workgroup size.
pub const WG: i32 = 64;

/// The kernel: no bindings, no push constants, specialization 0 = WG.
pub static DECL: KernelDecl =
    KernelDecl { name: "empty", spirv: super::spv!("empty"), bindings: &[], push_size: 0, spec_count: 1 };
