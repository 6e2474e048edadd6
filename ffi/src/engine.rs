//! Devices and engines: `snf_device_*`, `snf_engine_*`, and the library-wide calls.

use crate::status::*;
use crate::types::{snf_counters, snf_device_info, snf_engine_config};
use ash::vk;
use scatternerf::gpu::{self, Context, ContextOptions, DeviceSelector};
use std::ffi::{c_char, CStr};
use std::sync::Arc;

/// Opaque engine handle: a shared Vulkan context.
pub struct SnfEngine {
    pub(crate) ctx: Arc<Context>,
}

/// Validation layer flag.
pub const SNF_ENGINE_VALIDATION: u32 = 1;
/// Quiet flag.
pub const SNF_ENGINE_QUIET: u32 = 2;

fn device_kind(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::DISCRETE_GPU => 2,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 3,
        vk::PhysicalDeviceType::CPU => 4,
        _ => 0,
    }
}

/// The engine behind a handle.
///
/// # Safety
/// `engine` is null or a live handle from `snf_engine_create`.
pub(crate) unsafe fn engine_ref<'a>(engine: *const SnfEngine) -> Outcome<&'a SnfEngine> {
    if engine.is_null() {
        return Err(invalid("engine is NULL"));
    }
    // SAFETY: a live handle, per the contract.
    Ok(unsafe { &*engine })
}

/// See the header.
#[no_mangle]
pub extern "C" fn snf_version() -> u32 {
    let v = |s: &str| s.parse::<u32>().unwrap_or(0);
    (v(env!("CARGO_PKG_VERSION_MAJOR")) << 16)
        | (v(env!("CARGO_PKG_VERSION_MINOR")) << 8)
        | v(env!("CARGO_PKG_VERSION_PATCH"))
}

/// See the header.
#[no_mangle]
pub extern "C" fn snf_version_string() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// See the header.
#[no_mangle]
pub extern "C" fn snf_last_error() -> *const c_char {
    last_error_ptr()
}

/// See the header.
#[no_mangle]
pub extern "C" fn snf_status_name(status: SnfStatus) -> *const c_char {
    const UNKNOWN: &str = "SNF_STATUS_UNKNOWN\0";
    let s = NAMES.iter().find(|(c, _)| *c == status).map_or(UNKNOWN, |(_, name)| name);
    s.as_ptr().cast()
}

/// See the header.
///
/// # Safety
/// `out` is null or points to a writable `snf_counters`.
#[no_mangle]
pub unsafe extern "C" fn snf_counters_get(out: *mut snf_counters) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let out = unsafe { sized_mut(out, "counters") }?;
        out.vulkan_objects = gpu::objects_created();
        out.device_buffers = gpu::buffers_allocated();
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `count` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn snf_device_count(count: *mut u32) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let count = unsafe { out_ptr(count, "count") }?;
        *count = gpu::list_devices()?.len() as u32;
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `info` is null or points to a writable `snf_device_info`.
#[no_mangle]
pub unsafe extern "C" fn snf_device_get_info(index: u32, info: *mut snf_device_info) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let info = unsafe { sized_mut(info, "info") }?;
        let devices = gpu::list_devices()?;
        let (name, t) = devices
            .get(index as usize)
            .ok_or_else(|| invalid(format!("device index {index} out of range ({} devices)", devices.len())))?;
        info.kind = device_kind(*t);
        write_c_string(&mut info.name, name);
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `config` is null or a valid `snf_engine_config` (device_name null or NUL-terminated);
/// `engine` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn snf_engine_create(config: *const snf_engine_config, engine: *mut *mut SnfEngine) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let out = unsafe { out_ptr(engine, "engine") }?;
        *out = std::ptr::null_mut();
        let defaults = snf_engine_config {
            struct_size: std::mem::size_of::<snf_engine_config>() as u32,
            device_index: -1,
            device_name: std::ptr::null(),
            flags: 0,
            reserved: 0,
        };
        // SAFETY: forwarded contract.
        let c = if config.is_null() { &defaults } else { unsafe { sized_ref(config, "config") }? };
        if c.flags & !(SNF_ENGINE_VALIDATION | SNF_ENGINE_QUIET) != 0 {
            return Err(invalid(format!("config->flags {:#x} has unknown bits", c.flags)));
        }
        let device = if !c.device_name.is_null() {
            // SAFETY: NUL-terminated per the contract.
            let name = unsafe { CStr::from_ptr(c.device_name) }.to_string_lossy().into_owned();
            DeviceSelector::Name(name)
        } else if c.device_index >= 0 {
            DeviceSelector::Index(c.device_index as usize)
        } else if c.device_index == -1 {
            DeviceSelector::Auto
        } else {
            return Err(invalid(format!("config->device_index {} must be -1 or a device index", c.device_index)));
        };
        let ctx = Context::new(&ContextOptions {
            device,
            validation: c.flags & SNF_ENGINE_VALIDATION != 0,
            disable_float_atomics: false,
            quiet: c.flags & SNF_ENGINE_QUIET != 0,
        })?;
        *out = Box::into_raw(Box::new(SnfEngine { ctx }));
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `engine` is null or live; `info` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn snf_engine_get_device(engine: *const SnfEngine, info: *mut snf_device_info) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, info) = unsafe { (engine_ref(engine)?, sized_mut(info, "info")?) };
        let d = e.ctx.info();
        info.kind = device_kind(d.device_type);
        write_c_string(&mut info.name, &d.name);
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `engine` is null or live; `errors` and `warnings` are null or writable.
#[no_mangle]
pub unsafe extern "C" fn snf_engine_validation_messages(
    engine: *const SnfEngine,
    errors: *mut u32,
    warnings: *mut u32,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, errors, warnings) =
            unsafe { (engine_ref(engine)?, out_ptr(errors, "errors")?, out_ptr(warnings, "warnings")?) };
        let v = e.ctx.validation();
        *errors = v.map_or(0, |v| v.errors());
        *warnings = v.map_or(0, |v| v.warnings());
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `engine` is null or a live handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn snf_engine_destroy(engine: *mut SnfEngine) {
    if !engine.is_null() {
        // SAFETY: a live handle from Box::into_raw, given up by the caller. Scenes hold their
        // own reference to the context, so it outlives them.
        let _ = std::panic::catch_unwind(|| drop(unsafe { Box::from_raw(engine) }));
    }
}
