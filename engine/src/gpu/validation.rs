//! Validation-layer messages, counted so a test can assert that there were none.

use ash::vk;
use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Mutex;

/// How many validation errors and warnings the debug messenger has seen, with the first few
/// messages kept for the test report.
#[derive(Debug, Default)]
pub struct ValidationCounters {
    errors: AtomicU32,
    warnings: AtomicU32,
    first: Mutex<Vec<String>>,
}

const KEPT_MESSAGES: usize = 16;

impl ValidationCounters {
    /// Validation errors seen so far.
    pub fn errors(&self) -> u32 {
        self.errors.load(Ordering::Relaxed)
    }

    /// Validation warnings (including performance warnings) seen so far.
    pub fn warnings(&self) -> u32 {
        self.warnings.load(Ordering::Relaxed)
    }

    /// The first messages of error or warning severity, for a failure report.
    pub fn messages(&self) -> Vec<String> {
        self.first.lock().map(|m| m.clone()).unwrap_or_default()
    }

    fn record(&self, is_error: bool, text: String) {
        if is_error {
            self.errors.fetch_add(1, Ordering::Relaxed);
        } else {
            self.warnings.fetch_add(1, Ordering::Relaxed);
        }
        if let Ok(mut m) = self.first.lock() {
            if m.len() < KEPT_MESSAGES {
                m.push(text);
            }
        }
    }
}

/// The debug-utils callback; `user` points at the context's `ValidationCounters`.
pub(crate) unsafe extern "system" fn messenger_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _ty: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    let is_error = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR);
    let is_warning = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING);
    if !(is_error || is_warning) || user.is_null() || data.is_null() {
        return vk::FALSE;
    }
    // SAFETY: the layer passes a valid callback-data struct for the duration of the call, and
    // `user` is the `ValidationCounters` that the context keeps alive longer than the messenger.
    let (counters, text) = unsafe {
        let d = &*data;
        let text = if d.p_message.is_null() {
            String::from("(no message)")
        } else {
            CStr::from_ptr(d.p_message).to_string_lossy().into_owned()
        };
        (&*(user as *const ValidationCounters), text)
    };
    eprintln!("[vulkan validation {}] {text}", if is_error { "error" } else { "warning" });
    counters.record(is_error, text);
    vk::FALSE
}
