//! The Vulkan context: instance, optional validation, the chosen physical device, one compute
//! queue, its capabilities, the pipeline cache and a small command buffer for transfers.

use super::device_select::{choose, DeviceSelector};
use super::validation::{messenger_callback, ValidationCounters};
use super::{count_object, Capabilities};
use crate::error::{Error, Result, VkResultExt};
use ash::vk;
use std::ffi::{c_char, CStr, CString};
use std::sync::{Arc, Mutex};

/// Environment variable that switches validation layers on (`1`) for any context.
pub const VALIDATION_ENV: &str = "SNF_VALIDATION";

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to create a [`Context`].
#[derive(Debug, Clone, Default)]
pub struct ContextOptions {
    /// Which device to use.
    pub device: DeviceSelector,
    /// Enable the Khronos validation layer (with synchronization validation) and count its
    /// messages. Also enabled by `SNF_VALIDATION=1`.
    pub validation: bool,
    /// Pretend the device lacks float atomics, so the compare-and-swap fallback is used.
    pub disable_float_atomics: bool,
    /// Print nothing at creation.
    pub quiet: bool,
}

/// What was chosen: name, type and the limits the engine relies on.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// Index in the loader's enumeration order.
    pub index: usize,
    /// Device name as the driver reports it.
    pub name: String,
    /// Device type.
    pub device_type: vk::PhysicalDeviceType,
    /// Driver-reported API version.
    pub api_version: u32,
}

/// A Vulkan instance and compute device. Shared by reference counting; every object made from
/// it keeps it alive.
pub struct Context {
    _entry: ash::Entry,
    pub(crate) instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    validation: Option<Box<ValidationCounters>>,
    pub(crate) physical: vk::PhysicalDevice,
    pub(crate) device: ash::Device,
    queue: Mutex<vk::Queue>,
    pub(crate) queue_family: u32,
    info: DeviceInfo,
    caps: Capabilities,
    pub(crate) pipeline_cache: vk::PipelineCache,
    pub(crate) pipelines: Mutex<super::kernel::PipelineMap>,
}

/// Names of all devices the loader reports, in index order, with their types.
pub fn list_devices() -> Result<Vec<(String, vk::PhysicalDeviceType)>> {
    // SAFETY: loading the system Vulkan loader; no other Vulkan state exists yet.
    let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(e.to_string()))?;
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_2);
    let ci = vk::InstanceCreateInfo::default().application_info(&app);
    // SAFETY: valid create info; the instance is destroyed before returning.
    let instance = unsafe { entry.create_instance(&ci, None) }.vk("vkCreateInstance")?;
    let out = (|| {
        // SAFETY: instance is valid.
        let phys = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
        Ok(phys.iter().map(|&p| describe_physical(&instance, p)).collect())
    })();
    // SAFETY: no objects were created from the instance.
    unsafe { instance.destroy_instance(None) };
    out
}

fn describe_physical(instance: &ash::Instance, p: vk::PhysicalDevice) -> (String, vk::PhysicalDeviceType) {
    // SAFETY: p came from this instance.
    let props = unsafe { instance.get_physical_device_properties(p) };
    let name = props.device_name_as_c_str().map(|c| c.to_string_lossy().into_owned()).unwrap_or_default();
    (name, props.device_type)
}

fn has_layer(entry: &ash::Entry, name: &CStr) -> bool {
    // SAFETY: plain enumeration.
    unsafe { entry.enumerate_instance_layer_properties() }
        .map(|layers| layers.iter().any(|l| l.layer_name_as_c_str() == Ok(name)))
        .unwrap_or(false)
}

fn has_device_extension(instance: &ash::Instance, p: vk::PhysicalDevice, name: &CStr) -> bool {
    // SAFETY: p came from this instance.
    unsafe { instance.enumerate_device_extension_properties(p) }
        .map(|exts| exts.iter().any(|e| e.extension_name_as_c_str() == Ok(name)))
        .unwrap_or(false)
}

impl Context {
    /// Creates the instance and device. Validation is on when `options.validation` or
    /// `SNF_VALIDATION=1`; asking for it without the layer installed is an error, not a quiet
    /// run without checks.
    pub fn new(options: &ContextOptions) -> Result<Arc<Self>> {
        // SAFETY: loading the system Vulkan loader.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(e.to_string()))?;
        let want_validation = options.validation || std::env::var(VALIDATION_ENV).map(|v| v == "1").unwrap_or(false);
        if want_validation && !has_layer(&entry, VALIDATION_LAYER) {
            return Err(Error::Unsupported(
                "validation requested but VK_LAYER_KHRONOS_validation is not installed (apt install vulkan-validationlayers)".into(),
            ));
        }

        let app_name = CString::new("scatternerf").unwrap_or_default();
        let app = vk::ApplicationInfo::default()
            .application_name(&app_name)
            .engine_name(&app_name)
            .api_version(vk::API_VERSION_1_2);
        let layers: Vec<*const c_char> = if want_validation { vec![VALIDATION_LAYER.as_ptr()] } else { vec![] };
        let extensions: Vec<*const c_char> =
            if want_validation { vec![ash::ext::debug_utils::NAME.as_ptr()] } else { vec![] };
        let enabled_features = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut validation_features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&enabled_features);
        let mut ci = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        if want_validation {
            ci = ci.push_next(&mut validation_features);
        }
        // SAFETY: create info and everything it points to live until the call returns.
        let instance = unsafe { entry.create_instance(&ci, None) }.vk("vkCreateInstance")?;

        let validation = want_validation.then(|| Box::new(ValidationCounters::default()));
        let debug = match &validation {
            Some(counters) => {
                let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
                let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                    .message_severity(
                        vk::DebugUtilsMessageSeverityFlagsEXT::ERROR | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                    )
                    .message_type(
                        vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                            | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                            | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                    )
                    .pfn_user_callback(Some(messenger_callback))
                    .user_data(counters.as_ref() as *const ValidationCounters as *mut _);
                // SAFETY: the counters are boxed and outlive the messenger (destroyed in Drop).
                let m =
                    unsafe { loader.create_debug_utils_messenger(&info, None) }.vk("vkCreateDebugUtilsMessengerEXT")?;
                Some((loader, m))
            }
            None => None,
        };

        Self::create_device(entry, instance, debug, validation, options)
    }

    fn create_device(
        entry: ash::Entry,
        instance: ash::Instance,
        debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
        validation: Option<Box<ValidationCounters>>,
        options: &ContextOptions,
    ) -> Result<Arc<Self>> {
        let cleanup =
            |instance: &ash::Instance,
             debug: &Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>| {
                // SAFETY: nothing else was created from the instance.
                unsafe {
                    if let Some((loader, m)) = debug {
                        loader.destroy_debug_utils_messenger(*m, None);
                    }
                    instance.destroy_instance(None);
                }
            };
        // SAFETY: instance is valid.
        let physicals = match unsafe { instance.enumerate_physical_devices() } {
            Ok(p) => p,
            Err(e) => {
                cleanup(&instance, &debug);
                return Err(Error::Vulkan { call: "vkEnumeratePhysicalDevices", result: e });
            }
        };
        let with_compute: Vec<(vk::PhysicalDevice, u32, usize)> = physicals
            .iter()
            .enumerate()
            .filter_map(|(i, &p)| {
                // SAFETY: p came from this instance.
                let families = unsafe { instance.get_physical_device_queue_family_properties(p) };
                families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)).map(|q| (p, q as u32, i))
            })
            .collect();
        let candidates: Vec<_> = with_compute.iter().map(|&(p, _, _)| describe_physical(&instance, p)).collect();
        let chosen = match choose(&candidates, &options.device.resolve_env()) {
            Ok(c) => c,
            Err(e) => {
                cleanup(&instance, &debug);
                return Err(Error::NoDevice(e));
            }
        };
        let (physical, queue_family, index) = with_compute[chosen];

        // SAFETY: physical came from this instance.
        let props = unsafe { instance.get_physical_device_properties(physical) };

        let atomic_ext = ash::ext::shader_atomic_float::NAME;
        let has_atomic_ext = has_device_extension(&instance, physical, atomic_ext);
        let mut f11 = vk::PhysicalDeviceVulkan11Features::default();
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut fatomic = vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default();
        {
            let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f11).push_next(&mut f12);
            if has_atomic_ext {
                f2 = f2.push_next(&mut fatomic);
            }
            // SAFETY: the chain lives across the call.
            unsafe { instance.get_physical_device_features2(physical, &mut f2) };
        }
        let float_atomics =
            has_atomic_ext && fatomic.shader_buffer_float32_atomic_add == vk::TRUE && !options.disable_float_atomics;

        let mut sg = vk::PhysicalDeviceSubgroupProperties::default();
        {
            let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut sg);
            // SAFETY: the chain lives across the call.
            unsafe { instance.get_physical_device_properties2(physical, &mut p2) };
        }

        // SAFETY: physical came from this instance.
        let core = unsafe { instance.get_physical_device_features(physical) };
        let int64_atomics = core.shader_int64 == vk::TRUE && f12.shader_buffer_int64_atomics == vk::TRUE;

        let caps = Capabilities {
            int64_atomics,
            float32_atomic_add: float_atomics,
            float32_atomic_add_hardware: has_atomic_ext && fatomic.shader_buffer_float32_atomic_add == vk::TRUE,
            subgroup_size: sg.subgroup_size,
            subgroup_ops: sg.supported_operations.contains(
                vk::SubgroupFeatureFlags::BASIC
                    | vk::SubgroupFeatureFlags::VOTE
                    | vk::SubgroupFeatureFlags::BALLOT
                    | vk::SubgroupFeatureFlags::ARITHMETIC,
            ) && sg.supported_stages.contains(vk::ShaderStageFlags::COMPUTE),
            storage_buffer_16bit: f11.storage_buffer16_bit_access == vk::TRUE,
            shader_float16: f12.shader_float16 == vk::TRUE,
            timestamps: props.limits.timestamp_compute_and_graphics == vk::TRUE,
            timestamp_period_ns: props.limits.timestamp_period,
            max_uniform_range: props.limits.max_uniform_buffer_range,
            max_storage_range: props.limits.max_storage_buffer_range,
            max_push_constants: props.limits.max_push_constants_size,
            max_shared_memory: props.limits.max_compute_shared_memory_size,
            max_workgroup_invocations: props.limits.max_compute_work_group_invocations,
            max_workgroup_count_x: props.limits.max_compute_work_group_count[0],
            min_uniform_offset_alignment: props.limits.min_uniform_buffer_offset_alignment,
            min_storage_offset_alignment: props.limits.min_storage_buffer_offset_alignment,
        };

        let priorities = [1.0f32];
        let queue_ci =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
        let mut dev_exts: Vec<*const c_char> = Vec::new();
        let mut enable_atomic =
            vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default().shader_buffer_float32_atomic_add(float_atomics);
        if float_atomics {
            dev_exts.push(atomic_ext.as_ptr());
        }
        let mut enable11 = vk::PhysicalDeviceVulkan11Features::default()
            .storage_buffer16_bit_access(f11.storage_buffer16_bit_access == vk::TRUE);
        let mut enable12 = vk::PhysicalDeviceVulkan12Features::default()
            .shader_float16(f12.shader_float16 == vk::TRUE)
            .shader_buffer_int64_atomics(int64_atomics);
        let enable_core = vk::PhysicalDeviceFeatures::default().shader_int64(int64_atomics);
        let mut dci = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_ci)
            .enabled_features(&enable_core)
            .enabled_extension_names(&dev_exts)
            .push_next(&mut enable11)
            .push_next(&mut enable12);
        if float_atomics {
            dci = dci.push_next(&mut enable_atomic);
        }
        // SAFETY: create info and its chain live across the call.
        let device = match unsafe { instance.create_device(physical, &dci, None) } {
            Ok(d) => d,
            Err(e) => {
                cleanup(&instance, &debug);
                return Err(Error::Vulkan { call: "vkCreateDevice", result: e });
            }
        };
        // SAFETY: family/index 0 was requested above.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        // SAFETY: valid device.
        let pipeline_cache =
            match unsafe { device.create_pipeline_cache(&vk::PipelineCacheCreateInfo::default(), None) } {
                Ok(c) => c,
                Err(e) => {
                    // SAFETY: nothing was created from the device.
                    unsafe { device.destroy_device(None) };
                    cleanup(&instance, &debug);
                    return Err(Error::Vulkan { call: "vkCreatePipelineCache", result: e });
                }
            };
        count_object();

        let name = candidates[chosen].0.clone();
        let info = DeviceInfo { index, name, device_type: props.device_type, api_version: props.api_version };
        let ctx = Arc::new(Context {
            _entry: entry,
            instance,
            debug,
            validation,
            physical,
            device,
            queue: Mutex::new(queue),
            queue_family,
            info,
            caps,
            pipeline_cache,
            pipelines: Mutex::new(Default::default()),
        });
        if !options.quiet {
            eprintln!("scatternerf: {}", ctx.describe());
        }
        Ok(ctx)
    }

    /// The chosen device.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Optional features and limits of the chosen device.
    pub fn caps(&self) -> &Capabilities {
        &self.caps
    }

    /// One line: device, type, API version, the features the engine uses and the key limits.
    pub fn describe(&self) -> String {
        let v = self.info.api_version;
        let c = &self.caps;
        format!(
            "device {} \"{}\" ({:?}, Vulkan {}.{}.{}); float atomics {}, subgroup {} (vote, ballot, arithmetic {}), \
             16-bit storage {}, float16 {}; limits: UBO {} B, SSBO {} B, push {} B, shared {} B, \
             workgroup {} invocations; validation {}",
            self.info.index,
            self.info.name,
            self.info.device_type,
            vk::api_version_major(v),
            vk::api_version_minor(v),
            vk::api_version_patch(v),
            match (c.float32_atomic_add, c.float32_atomic_add_hardware) {
                (true, _) => "on",
                (false, true) => "off (fallback forced)",
                (false, false) => "unsupported (compare-and-swap fallback)",
            },
            c.subgroup_size,
            c.subgroup_ops,
            c.storage_buffer_16bit,
            c.shader_float16,
            c.max_uniform_range,
            c.max_storage_range,
            c.max_push_constants,
            c.max_shared_memory,
            c.max_workgroup_invocations,
            if self.validation.is_some() { "on" } else { "off" },
        )
    }

    /// The validation counters, when validation is on.
    pub fn validation(&self) -> Option<&ValidationCounters> {
        self.validation.as_deref()
    }

    /// Waits until the device is idle. vkDeviceWaitIdle uses every queue of the device, so it
    /// holds the queue's lock like a submit (another thread's scene may be submitting).
    pub(crate) fn wait_idle(&self) {
        let _queue = self.queue.lock();
        // SAFETY: the queue, the only one of this device, is externally synchronised by the lock.
        unsafe {
            let _ = self.device.device_wait_idle();
        }
    }

    /// Submits one command buffer and waits for it; `batch` labels the work for a device-lost
    /// report.
    pub(crate) fn submit_and_wait(
        &self,
        cmd: vk::CommandBuffer,
        fence: vk::Fence,
        batch: &dyn Fn() -> String,
    ) -> Result<()> {
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        let lost = |call: &'static str| Error::DeviceLost { call, batch: batch() };
        {
            let queue = self.queue.lock().map_err(|_| Error::Config("queue mutex poisoned".into()))?;
            // SAFETY: the fence is unsignalled and owned by the caller; the queue is externally
            // synchronised by the mutex.
            match unsafe { self.device.queue_submit(*queue, &submit, fence) } {
                Ok(()) => {}
                Err(vk::Result::ERROR_DEVICE_LOST) => return Err(lost("vkQueueSubmit")),
                Err(e) => return Err(Error::Vulkan { call: "vkQueueSubmit", result: e }),
            }
        }
        // SAFETY: fence belongs to this device.
        let waited = unsafe { self.device.wait_for_fences(&[fence], true, u64::MAX) };
        match waited {
            Ok(()) => {}
            Err(vk::Result::ERROR_DEVICE_LOST) => return Err(lost("vkWaitForFences")),
            Err(e) => return Err(Error::Vulkan { call: "vkWaitForFences", result: e }),
        }
        // SAFETY: the fence is signalled and no longer in use.
        unsafe { self.device.reset_fences(&[fence]) }.vk("vkResetFences")
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: every object made from this context holds an Arc to it, so none is alive now
        // except the cached pipelines, destroyed here before the device.
        unsafe {
            let _ = self.device.device_wait_idle();
            if let Ok(mut p) = self.pipelines.lock() {
                p.clear();
            }
            self.device.destroy_pipeline_cache(self.pipeline_cache, None);
            self.device.destroy_device(None);
            if let Some((loader, m)) = &self.debug {
                loader.destroy_debug_utils_messenger(*m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}
