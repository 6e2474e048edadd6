//! The `repr(C)` structs of `include/scatternerf.h`, field for field (a test compiles the
//! header and compares every size and offset).
#![allow(non_camel_case_types)]

use std::ffi::{c_char, c_int, c_void};

/// `snf_counters`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_counters {
    /// sizeof.
    pub struct_size: u32,
    /// Zero.
    pub reserved: u32,
    /// Vulkan objects and device allocations created by the process.
    pub vulkan_objects: u64,
    /// Device buffers allocated by the process.
    pub device_buffers: u64,
}

/// `snf_device_info`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_device_info {
    /// sizeof.
    pub struct_size: u32,
    /// SNF_DEVICE_*.
    pub kind: u32,
    /// NUL-terminated name.
    pub name: [c_char; 256],
}

/// `snf_engine_config`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_engine_config {
    /// sizeof.
    pub struct_size: u32,
    /// Device index or -1.
    pub device_index: i32,
    /// Device name substring or NULL.
    pub device_name: *const c_char,
    /// SNF_ENGINE_* bits.
    pub flags: u32,
    /// Zero.
    pub reserved: u32,
}

/// `snf_scene_config`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_scene_config {
    /// sizeof.
    pub struct_size: u32,
    /// Frames the scene can hold.
    pub max_frames: u32,
    /// Largest width.
    pub max_width: u32,
    /// Largest height.
    pub max_height: u32,
    /// Bytes (0: default).
    pub memory_budget: u64,
    /// SNF_MEDIUM_*.
    pub medium: u32,
    /// SNF_COMPOSITE_*.
    pub composite: u32,
    /// Rays per step (0: default).
    pub rays_per_step: u32,
    /// Samples per ray (0: default).
    pub samples_per_ray: u32,
    /// Learning-rate decay steps (0: default).
    pub lr_decay_steps: u32,
    /// Hash-grid levels (0: default).
    pub grid_levels: u32,
    /// log2 table size (0: default).
    pub grid_log2_table: u32,
    /// Finest resolution (0: default).
    pub grid_max_resolution: u32,
    /// MLP width (0: default).
    pub mlp_width: u32,
    /// SNF_SCENE_* bits.
    pub flags: u32,
    /// Seed (0: 1).
    pub seed: u64,
    /// Integer factor frames are fitted at (0: automatic; 1: as given).
    pub downscale: u32,
    /// Zero.
    pub reserved: u32,
}

/// Most footprint items.
pub const SNF_FOOTPRINT_MAX_ITEMS: usize = 48;

/// `snf_footprint_item`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_footprint_item {
    /// NUL-terminated buffer name.
    pub name: [c_char; 40],
    /// Bytes.
    pub bytes: u64,
}

/// `snf_footprint`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_footprint {
    /// sizeof.
    pub struct_size: u32,
    /// Items filled.
    pub item_count: u32,
    /// Sum of the items.
    pub total_bytes: u64,
    /// Budget checked against.
    pub budget_bytes: u64,
    /// The buffers.
    pub items: [snf_footprint_item; SNF_FOOTPRINT_MAX_ITEMS],
}

/// `snf_image`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_image {
    /// SNF_FORMAT_*.
    pub format: u32,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Zero.
    pub reserved: u32,
    /// Bytes per row (0: packed).
    pub row_stride: usize,
    /// First pixel or NULL.
    pub data: *mut c_void,
}

/// `snf_camera`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_camera {
    /// sizeof.
    pub struct_size: u32,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Zero.
    pub reserved: u32,
    /// Focal length x.
    pub fx: f64,
    /// Focal length y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Radial 1.
    pub k1: f64,
    /// Radial 2.
    pub k2: f64,
    /// Tangential 1.
    pub p1: f64,
    /// Tangential 2.
    pub p2: f64,
    /// Camera-to-world, row-major, OpenGL.
    pub pose: [f64; 16],
}

/// `snf_frame`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_frame {
    /// sizeof.
    pub struct_size: u32,
    /// SNF_FRAME_* bits.
    pub flags: u32,
    /// Camera.
    pub camera: snf_camera,
    /// Colour.
    pub image: snf_image,
    /// Optional depth.
    pub depth: snf_image,
}

/// `snf_progress`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_progress {
    /// Steps applied.
    pub step: u32,
    /// Step the call runs to.
    pub steps: u32,
    /// Batch loss.
    pub loss: f64,
    /// Batch PSNR.
    pub psnr: f64,
    /// Seconds.
    pub seconds: f64,
    /// Skipped steps.
    pub skipped: u32,
    /// Zero.
    pub reserved: u32,
}

/// `snf_progress_fn`.
pub type snf_progress_fn = Option<unsafe extern "C" fn(*const snf_progress, *mut c_void) -> c_int>;

/// `snf_fit_options`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_fit_options {
    /// sizeof.
    pub struct_size: u32,
    /// Steps in this call.
    pub steps: u32,
    /// Seconds (0: none).
    pub time_limit_s: f64,
    /// Callback or NULL.
    pub progress: snf_progress_fn,
    /// Callback argument.
    pub user_data: *mut c_void,
}

/// `snf_fit_result`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_fit_result {
    /// sizeof.
    pub struct_size: u32,
    /// Steps in all.
    pub steps: u32,
    /// Skipped in all.
    pub skipped: u32,
    /// 1 when cancelled.
    pub cancelled: u32,
    /// Seconds of the call.
    pub seconds: f64,
    /// Last loss.
    pub loss: f64,
    /// Last PSNR.
    pub psnr: f64,
}

/// `snf_render_request`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_render_request {
    /// sizeof.
    pub struct_size: u32,
    /// Frame index or -1.
    pub frame: i32,
    /// New camera when frame is -1.
    pub camera: *const snf_camera,
    /// Medium scale.
    pub fog_scale: f32,
    /// SNF_RENDER_* bits.
    pub flags: u32,
}

/// `snf_render_output`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_render_output {
    /// sizeof.
    pub struct_size: u32,
    /// Zero.
    pub reserved: u32,
    /// Clear scene.
    pub dehazed: snf_image,
    /// Foggy at fog_scale.
    pub foggy: snf_image,
    /// z-depth.
    pub depth: snf_image,
    /// Transmission.
    pub transmission: snf_image,
}

/// `snf_fog_estimate`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct snf_fog_estimate {
    /// sizeof.
    pub struct_size: u32,
    /// SNF_MEDIUM_*.
    pub medium: u32,
    /// Extinction.
    pub sigma_p: f64,
    /// sRGB airlight.
    pub airlight: [f64; 3],
    /// 3 / sigma_p.
    pub visibility: f64,
    /// The fog measured from the data, or NAN.
    pub sigma_measured: f64,
    /// How the medium was chosen, NUL-terminated.
    pub reason: [std::ffi::c_char; 512],
    /// The fog the dehazed output inverts through, or NAN.
    pub dehaze_sigma_p: f64,
    /// Its relative standard error, or NAN.
    pub dehaze_sigma_rel_std: f64,
    /// Scale height (INFINITY: homogeneous), or NAN.
    pub dehaze_scale_height: f64,
    /// Up axis of a height fog, or 0.
    pub dehaze_up: [f64; 3],
    /// Base height of a height fog, or 0.
    pub dehaze_base: f64,
    /// The airlight the dehazed output inverts through (sRGB), or NAN.
    pub dehaze_airlight: [f64; 3],
}

/// Every struct's size and field offsets, as the layout test compares them with the header's.
pub fn layout_table() -> Vec<(String, usize)> {
    use std::mem::{offset_of, size_of};
    macro_rules! rows {
        ($($t:ident { $($f:ident),* })*) => {{
            let mut v = Vec::new();
            $(
                v.push((format!("sizeof {}", stringify!($t)), size_of::<$t>()));
                $( v.push((format!("{}.{}", stringify!($t), stringify!($f)), offset_of!($t, $f))); )*
            )*
            v
        }};
    }
    rows! {
        snf_counters { vulkan_objects, device_buffers }
        snf_device_info { kind, name }
        snf_engine_config { device_index, device_name, flags }
        snf_scene_config { max_frames, max_width, max_height, memory_budget, medium, composite, rays_per_step, samples_per_ray, lr_decay_steps, grid_levels, grid_log2_table, grid_max_resolution, mlp_width, flags, seed, downscale, reserved }
        snf_footprint_item { name, bytes }
        snf_footprint { item_count, total_bytes, budget_bytes, items }
        snf_image { format, width, height, row_stride, data }
        snf_camera { width, height, fx, fy, cx, cy, k1, k2, p1, p2, pose }
        snf_frame { flags, camera, image, depth }
        snf_progress { step, steps, loss, psnr, seconds, skipped }
        snf_fit_options { steps, time_limit_s, progress, user_data }
        snf_fit_result { steps, skipped, cancelled, seconds, loss, psnr }
        snf_render_request { frame, camera, fog_scale, flags }
        snf_render_output { dehazed, foggy, depth, transmission }
        snf_fog_estimate { medium, sigma_p, airlight, visibility, sigma_measured, reason, dehaze_sigma_p, dehaze_sigma_rel_std, dehaze_scale_height, dehaze_up, dehaze_base, dehaze_airlight }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;
    use std::path::Path;

    fn root() -> &'static Path {
        Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
    }

    /// The header compiled by the system C compiler agrees with these structs on every size
    /// and field offset (a drifted header would make callers write the wrong bytes).
    #[test]
    fn header_layout_matches_the_rust_structs() {
        let rows = super::layout_table();
        let mut c =
            String::from("#include <stddef.h>\n#include <stdio.h>\n#include \"scatternerf.h\"\nint main(void) {\n");
        for (name, _) in &rows {
            let expr = match name.strip_prefix("sizeof ") {
                Some(t) => format!("sizeof({t})"),
                None => {
                    let (t, f) = name.split_once('.').unwrap();
                    format!("offsetof({t}, {f})")
                }
            };
            c.push_str(&format!("    printf(\"{name} %zu\\n\", (size_t){expr});\n"));
        }
        c.push_str("    return 0;\n}\n");
        let dir = std::env::temp_dir().join(format!("snf-layout-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (src, exe) = (dir.join("layout.c"), dir.join("layout"));
        std::fs::write(&src, c).unwrap();
        let ok = std::process::Command::new("cc")
            .args(["-std=c99", "-Wall", "-Werror", "-pedantic", "-I"])
            .arg(root().join("include"))
            .arg(&src)
            .arg("-o")
            .arg(&exe)
            .status()
            .expect("cc");
        assert!(ok.success(), "the header does not compile as C99");
        let out = std::process::Command::new(&exe).output().unwrap();
        let text = String::from_utf8(out.stdout).unwrap();
        let c_rows: Vec<(String, usize)> = text
            .lines()
            .map(|l| {
                let (n, v) = l.rsplit_once(' ').unwrap();
                (n.to_string(), v.parse().unwrap())
            })
            .collect();
        for ((name, rust), (_, c)) in rows.iter().zip(&c_rows) {
            assert_eq!(rust, c, "{name}: Rust {rust}, C {c}");
        }
        assert_eq!(rows.len(), c_rows.len());
        std::fs::remove_dir_all(&dir).ok();
    }

    fn names_after(text: &str, marker: &str) -> BTreeSet<String> {
        text.match_indices(marker)
            .map(|(i, _)| {
                text[i + marker.len()..].chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>()
            })
            .map(|n| format!("snf_{n}"))
            .collect()
    }

    /// Every function the header declares is exported, and every export is declared.
    #[test]
    fn header_declares_exactly_the_exported_functions() {
        let raw = std::fs::read_to_string(root().join("include/scatternerf.h")).unwrap();
        // Comments out, preprocessor lines out.
        let mut header = String::new();
        let mut rest = raw.as_str();
        while let Some(i) = rest.find("/*") {
            header.push_str(&rest[..i]);
            rest = rest[i..].find("*/").map_or("", |j| &rest[i + j + 2..]);
        }
        header.push_str(rest);
        let header: String =
            header.lines().filter(|l| !l.trim_start().starts_with('#')).map(|l| format!("{l}\n")).collect();
        // Declarations: a return type, the name, "(" ... ");" (macros and typedefs excluded).
        let declared: BTreeSet<String> = header
            .split(';')
            .filter_map(|decl| {
                let decl = decl.trim();
                let name_end = decl.find('(')?;
                let head = decl[..name_end].trim_end();
                let name = head.rsplit(|c: char| !(c.is_alphanumeric() || c == '_')).next()?;
                let is_decl = name.starts_with("snf_") && !head.contains("typedef") && !head.contains("#define");
                is_decl.then(|| name.to_string())
            })
            .collect();
        let mut exported = BTreeSet::new();
        for f in std::fs::read_dir(root().join("ffi/src")).unwrap() {
            let text = std::fs::read_to_string(f.unwrap().path()).unwrap();
            exported.extend(names_after(&text, "extern \"C\" fn snf_"));
        }
        assert!(exported.len() > 20, "{exported:?}");
        assert_eq!(declared, exported, "header declarations vs #[no_mangle] exports");
    }
}
