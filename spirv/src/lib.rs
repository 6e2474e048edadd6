//! Offline compiler for the scatternerf GLSL kernels.
//!
//! Every kernel variant the engine embeds is listed in [`VARIANTS`]. `cargo run -p snf-spirv`
//! writes `kernels/<name>.spv` for each; the committed `.spv` files are what the engine embeds,
//! so a deployment build needs no shader compiler. The `stale` test recompiles everything and
//! fails when a committed file differs from what its source compiles to.

use std::path::{Path, PathBuf};

/// One compiled output: a `.comp` source, the preprocessor defines it is built with, and the
/// name of the `.spv` it is written to.
#[derive(Debug, Clone, Copy)]
pub struct Variant {
    /// Output name, without `.spv`.
    pub name: &'static str,
    /// Source file in `kernels/`.
    pub source: &'static str,
    /// Preprocessor defines (`NAME` or `NAME=VALUE`).
    pub defines: &'static [&'static str],
}

const fn plain(name: &'static str, source: &'static str) -> Variant {
    Variant { name, source, defines: &[] }
}

/// Every kernel variant that the engine embeds.
pub const VARIANTS: &[Variant] = &[
    plain("empty", "empty.comp"),
    plain("fp32_peak", "fp32_peak.comp"),
    plain("mlp_layer_forward", "mlp_layer_forward.comp"),
    plain("mlp_layer_backward", "mlp_layer_backward.comp"),
    plain("mlp_fused_forward", "mlp_fused_forward.comp"),
    plain("mlp_fused_backward", "mlp_fused_backward.comp"),
    plain("mlp_weight_grad", "mlp_weight_grad.comp"),
    Variant { name: "mlp_weight_grad_atomic_float", source: "mlp_weight_grad.comp", defines: &["ATOMIC_FLOAT"] },
    Variant { name: "mlp_weight_grad_atomic_cas", source: "mlp_weight_grad.comp", defines: &["ATOMIC_CAS"] },
    plain("reduce_partials", "reduce_partials.comp"),
    plain("grad_norm", "grad_norm.comp"),
    plain("optim_schedule", "optim_schedule.comp"),
    plain("adam", "adam.comp"),
    plain("render_loss", "render_loss.comp"),
    plain("hash_encode", "hash_encode.comp"),
    plain("sample_rays", "sample_rays.comp"),
    plain("render_surface", "render_surface.comp"),
    plain("render_skip", "render_skip.comp"),
    plain("render_dispatch", "render_dispatch.comp"),
    plain("render_scatter", "render_scatter.comp"),
    plain("dehaze_fused", "dehaze_fused.comp"),
    plain("frame_upload", "frame_upload.comp"),
    plain("occupancy_update", "occupancy_update.comp"),
    plain("field_color_input", "field_color_input.comp"),
    plain("field_color_input_backward", "field_color_input_backward.comp"),
    plain("field_head", "field_head.comp"),
    Variant { name: "field_head_backward", source: "field_head_backward.comp", defines: &["ATOMIC_CAS"] },
    Variant {
        name: "field_head_backward_atomic_float",
        source: "field_head_backward.comp",
        defines: &["ATOMIC_FLOAT"],
    },
    Variant {
        name: "hash_encode_backward_atomic_float",
        source: "hash_encode_backward.comp",
        defines: &["ATOMIC_FLOAT"],
    },
    Variant {
        name: "hash_encode_backward_merged",
        source: "hash_encode_backward.comp",
        defines: &["ATOMIC_FLOAT", "SUBGROUP_MERGE"],
    },
    Variant { name: "hash_encode_backward_atomic_cas", source: "hash_encode_backward.comp", defines: &["ATOMIC_CAS"] },
    Variant { name: "hash_encode_backward_fixed", source: "hash_encode_backward.comp", defines: &["FIXED_POINT"] },
    Variant { name: "field_head_backward_fixed", source: "field_head_backward.comp", defines: &["FIXED_POINT"] },
    plain("fixed_to_float", "fixed_to_float.comp"),
];

/// The folder holding the GLSL sources and the committed `.spv` files.
pub fn kernel_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels")
}

/// Compiles one variant to SPIR-V bytes (Vulkan 1.2 target, optimised for performance).
pub fn compile(variant: &Variant) -> Result<Vec<u8>, String> {
    let dir = kernel_dir();
    let path = dir.join(variant.source);
    let source = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let compiler = shaderc::Compiler::new().map_err(|e| format!("shaderc: {e}"))?;
    let mut options = shaderc::CompileOptions::new().map_err(|e| format!("shaderc options: {e}"))?;
    options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_2 as u32);
    options.set_target_spirv(shaderc::SpirvVersion::V1_5);
    options.set_optimization_level(shaderc::OptimizationLevel::Performance);
    options.set_warnings_as_errors();
    for d in variant.defines {
        match d.split_once('=') {
            Some((k, v)) => options.add_macro_definition(k, Some(v)),
            None => options.add_macro_definition(d, None),
        }
    }
    let include_dir = dir.clone();
    options.set_include_callback(move |name, _ty, _from, _depth| {
        let p = include_dir.join(name);
        std::fs::read_to_string(&p)
            .map(|content| shaderc::ResolvedInclude { resolved_name: p.display().to_string(), content })
            .map_err(|e| format!("{}: {e}", p.display()))
    });
    let artifact = compiler
        .compile_into_spirv(&source, shaderc::ShaderKind::Compute, variant.source, "main", Some(&options))
        .map_err(|e| format!("{} ({}): {e}", variant.name, variant.source))?;
    Ok(artifact.as_binary_u8().to_vec())
}

/// Path of a variant's committed `.spv`.
pub fn spv_path(variant: &Variant) -> PathBuf {
    kernel_dir().join(format!("{}.spv", variant.name))
}
