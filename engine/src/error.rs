//! The engine's one error type: every failure names what failed.

use ash::vk;

/// Everything the engine can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader (libvulkan) could not be loaded.
    #[error("cannot load the Vulkan loader (is libvulkan1 installed?): {0}")]
    Loader(String),
    /// A Vulkan call returned an error.
    #[error("{call} failed: {result}")]
    Vulkan {
        /// The Vulkan entry point that failed.
        call: &'static str,
        /// Its result code.
        result: vk::Result,
    },
    /// The device was lost (driver crash, watchdog, hang).
    #[error("device lost in {call}; the batch in flight ran: {batch}")]
    DeviceLost {
        /// The Vulkan entry point that reported the loss.
        call: &'static str,
        /// Labels of the dispatches in the batch that was executing.
        batch: String,
    },
    /// No usable device, or the requested one does not exist.
    #[error("no Vulkan device: {0}")]
    NoDevice(String),
    /// A requested optional feature is not available on this device.
    #[error("not supported on this device: {0}")]
    Unsupported(String),
    /// The memory plan does not fit the budget.
    #[error("memory plan needs {needed} bytes but the budget is {budget} bytes; largest items: {largest}")]
    OverBudget {
        /// Bytes the plan needs.
        needed: u64,
        /// Bytes allowed.
        budget: u64,
        /// The largest planned buffers, `name=bytes`.
        largest: String,
    },
    /// A planned buffer violates a device limit.
    #[error("buffer {name}: {reason}")]
    BufferLimit {
        /// The buffer's plan name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// gpu-allocator failed.
    #[error("allocating {name}: {source}")]
    Allocation {
        /// The buffer's plan name.
        name: String,
        /// The allocator's error.
        source: gpu_allocator::AllocationError,
    },
    /// A buffer name that is not in the arena.
    #[error("no buffer named {0} in this arena")]
    UnknownBuffer(String),
    /// Bad input data: names the file and the field.
    #[error("{file}: {field}: {msg}")]
    Data {
        /// The file (or scene directory) at fault.
        file: String,
        /// The field, e.g. `frames[3].transform_matrix`.
        field: String,
        /// What is wrong.
        msg: String,
    },
    /// Invalid configuration or arguments.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A call that the object's state does not allow yet or any more (render before a fit,
    /// frames added to a loaded scene).
    #[error("not now: {0}")]
    State(String),
    /// The fit diverged: no step has applied for several submits (every gradient non-finite).
    #[error("{0}")]
    Diverged(String),
}

/// Shorthand result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Attaches the name of the Vulkan call to its result.
pub(crate) trait VkResultExt<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|result| match result {
            vk::Result::ERROR_DEVICE_LOST => Error::DeviceLost { call, batch: String::from("(unknown)") },
            result => Error::Vulkan { call, result },
        })
    }
}
