//! Status codes, the thread-local last error and the boundary guard every entry point runs in.

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Result of a call (`snf_status` in the header).
pub type SnfStatus = i32;

/// Success.
pub const SNF_OK: SnfStatus = 0;
/// The progress callback cancelled.
pub const SNF_CANCELLED: SnfStatus = 1;
/// Null pointer, wrong struct_size, out-of-range value.
pub const SNF_ERROR_INVALID_ARGUMENT: SnfStatus = -1;
/// Footprint over the budget or the device's limits.
pub const SNF_ERROR_OUT_OF_BUDGET: SnfStatus = -2;
/// An output buffer is too small.
pub const SNF_ERROR_BUFFER_TOO_SMALL: SnfStatus = -3;
/// Input data cannot be used.
pub const SNF_ERROR_DATA: SnfStatus = -4;
/// File input or output failed.
pub const SNF_ERROR_IO: SnfStatus = -5;
/// A Vulkan call failed or a feature is missing.
pub const SNF_ERROR_DEVICE: SnfStatus = -6;
/// The device was lost.
pub const SNF_ERROR_DEVICE_LOST: SnfStatus = -7;
/// No loader or no matching device.
pub const SNF_ERROR_NO_DEVICE: SnfStatus = -8;
/// A caught panic.
pub const SNF_ERROR_INTERNAL: SnfStatus = -9;
/// A call the scene's state does not allow (render or save before a fit, frames for a loaded scene).
pub const SNF_ERROR_STATE: SnfStatus = -10;
/// The fit diverged (every step's gradients non-finite).
pub const SNF_ERROR_DIVERGED: SnfStatus = -11;

/// Every status with its name (NUL-terminated, so `snf_status_name` can hand it to C), in
/// header order.
pub const NAMES: [(SnfStatus, &str); 13] = [
    (SNF_OK, "SNF_OK\0"),
    (SNF_CANCELLED, "SNF_CANCELLED\0"),
    (SNF_ERROR_INVALID_ARGUMENT, "SNF_ERROR_INVALID_ARGUMENT\0"),
    (SNF_ERROR_OUT_OF_BUDGET, "SNF_ERROR_OUT_OF_BUDGET\0"),
    (SNF_ERROR_BUFFER_TOO_SMALL, "SNF_ERROR_BUFFER_TOO_SMALL\0"),
    (SNF_ERROR_DATA, "SNF_ERROR_DATA\0"),
    (SNF_ERROR_IO, "SNF_ERROR_IO\0"),
    (SNF_ERROR_DEVICE, "SNF_ERROR_DEVICE\0"),
    (SNF_ERROR_DEVICE_LOST, "SNF_ERROR_DEVICE_LOST\0"),
    (SNF_ERROR_NO_DEVICE, "SNF_ERROR_NO_DEVICE\0"),
    (SNF_ERROR_INTERNAL, "SNF_ERROR_INTERNAL\0"),
    (SNF_ERROR_STATE, "SNF_ERROR_STATE\0"),
    (SNF_ERROR_DIVERGED, "SNF_ERROR_DIVERGED\0"),
];

/// A failed call: its status and message.
#[derive(Debug)]
pub struct Failure {
    /// Negative status.
    pub status: SnfStatus,
    /// What went wrong, naming the argument or field.
    pub message: String,
}

/// Shorthand for the results of the entry points' bodies.
pub type Outcome<T = SnfStatus> = Result<T, Failure>;

/// An invalid-argument failure.
pub fn invalid(message: impl Into<String>) -> Failure {
    Failure { status: SNF_ERROR_INVALID_ARGUMENT, message: message.into() }
}

impl From<scatternerf::Error> for Failure {
    fn from(e: scatternerf::Error) -> Self {
        use scatternerf::Error as E;
        let status = match &e {
            E::Loader(_) | E::NoDevice(_) => SNF_ERROR_NO_DEVICE,
            E::DeviceLost { .. } => SNF_ERROR_DEVICE_LOST,
            E::Vulkan { .. } | E::Unsupported(_) | E::Allocation { .. } => SNF_ERROR_DEVICE,
            E::OverBudget { .. } | E::BufferLimit { .. } => SNF_ERROR_OUT_OF_BUDGET,
            E::Data { .. } => SNF_ERROR_DATA,
            E::Config(_) => SNF_ERROR_INVALID_ARGUMENT,
            E::State(_) => SNF_ERROR_STATE,
            E::Diverged(_) => SNF_ERROR_DIVERGED,
            E::UnknownBuffer(_) => SNF_ERROR_INTERNAL,
        };
        Failure { status, message: e.to_string() }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// The calling thread's last error message (valid until its next call into the library).
pub fn last_error_ptr() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Runs an entry point's body: records its error message, turns a panic into
/// `SNF_ERROR_INTERNAL`, so that nothing unwinds into the caller.
pub fn guard(body: impl FnOnce() -> Outcome) -> SnfStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(status)) => {
            set_last_error("");
            status
        }
        Ok(Err(f)) => {
            set_last_error(&f.message);
            f.status
        }
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!("internal error (please report): {what}"));
            SNF_ERROR_INTERNAL
        }
    }
}

/// Checks a pointer to a struct that begins with `struct_size` and returns the struct.
///
/// # Safety
/// `ptr` is null or points to at least 4 readable bytes, and to a `T` when its first word is
/// `size_of::<T>()`.
pub unsafe fn sized_ref<'a, T>(ptr: *const T, what: &str) -> Outcome<&'a T> {
    if ptr.is_null() {
        return Err(invalid(format!("{what} is NULL")));
    }
    // SAFETY: non-null; the caller promises the leading word is readable.
    let size = unsafe { ptr.cast::<u32>().read_unaligned() };
    if size as usize != std::mem::size_of::<T>() {
        return Err(invalid(format!(
            "{what}->struct_size is {size}, expected {} (rebuild against this scatternerf.h)",
            std::mem::size_of::<T>()
        )));
    }
    if ptr.align_offset(std::mem::align_of::<T>()) != 0 {
        return Err(invalid(format!("{what} is not aligned")));
    }
    // SAFETY: the size matches the struct, so the caller's object is a T.
    Ok(unsafe { &*ptr })
}

/// As [`sized_ref`], for an output struct.
///
/// # Safety
/// As [`sized_ref`], and the `T` is writable.
pub unsafe fn sized_mut<'a, T>(ptr: *mut T, what: &str) -> Outcome<&'a mut T> {
    // SAFETY: forwarded contract.
    unsafe { sized_ref(ptr.cast_const(), what)? };
    // SAFETY: checked above; the caller promises it is writable.
    Ok(unsafe { &mut *ptr })
}

/// A non-null output pointer.
///
/// # Safety
/// `ptr` is null or points to a writable `T`.
pub unsafe fn out_ptr<'a, T>(ptr: *mut T, what: &str) -> Outcome<&'a mut T> {
    if ptr.is_null() {
        return Err(invalid(format!("{what} is NULL")));
    }
    if ptr.align_offset(std::mem::align_of::<T>()) != 0 {
        return Err(invalid(format!("{what} is not aligned")));
    }
    // SAFETY: non-null and aligned; the C contract is that output pointers are writable.
    Ok(unsafe { &mut *ptr })
}

/// Copies `s` into a fixed C char array, truncated and NUL-terminated.
pub fn write_c_string(dst: &mut [c_char], s: &str) {
    let n = s.len().min(dst.len().saturating_sub(1));
    for (d, b) in dst.iter_mut().zip(s.as_bytes()[..n].iter()) {
        *d = *b as c_char;
    }
    if let Some(end) = dst.get_mut(n) {
        *end = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::CStr;

    fn last() -> String {
        // SAFETY: the pointer is this thread's message, valid until the next call.
        unsafe { CStr::from_ptr(last_error_ptr()) }.to_string_lossy().into_owned()
    }

    #[test]
    fn a_panic_becomes_internal_with_its_message_and_success_clears_it() {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let st = guard(|| panic!("index 7 out of range"));
        std::panic::set_hook(prev);
        assert_eq!(st, SNF_ERROR_INTERNAL);
        assert!(last().contains("index 7 out of range"), "{}", last());
        assert_eq!(guard(|| Err(invalid("frame is NULL"))), SNF_ERROR_INVALID_ARGUMENT);
        assert_eq!(last(), "frame is NULL");
        assert_eq!(guard(|| Ok(SNF_CANCELLED)), SNF_CANCELLED);
        assert_eq!(last(), "");
    }

    #[test]
    fn struct_size_is_checked_before_the_struct_is_read() {
        #[repr(C)]
        #[derive(Debug)]
        struct S {
            struct_size: u32,
            x: u64,
        }
        let good = S { struct_size: std::mem::size_of::<S>() as u32, x: 5 };
        // SAFETY: valid pointers to S.
        unsafe {
            assert_eq!(sized_ref(&good, "s").unwrap().x, 5);
            let bad = S { struct_size: 8, x: 5 };
            let e = sized_ref(&bad, "s").unwrap_err();
            assert!(e.message.contains("s->struct_size is 8, expected 16"), "{}", e.message);
            assert_eq!(sized_ref::<S>(std::ptr::null(), "s").unwrap_err().status, SNF_ERROR_INVALID_ARGUMENT);
        }
    }

    #[test]
    fn the_header_defines_every_status_with_its_value() {
        let header = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../include/scatternerf.h")).unwrap();
        let mut defined = Vec::new();
        for line in header.lines() {
            let mut w = line.split_whitespace();
            if let (Some("#define"), Some(name), Some(value)) = (w.next(), w.next(), w.next()) {
                if name == "SNF_OK" || name == "SNF_CANCELLED" || name.starts_with("SNF_ERROR_") {
                    defined
                        .push((value.trim_matches(|c| c == '(' || c == ')').parse::<i32>().unwrap(), name.to_string()));
                }
            }
        }
        let ours: Vec<(i32, String)> = NAMES.iter().map(|(c, n)| (*c, n.trim_end_matches('\0').to_string())).collect();
        assert_eq!(defined, ours);
    }

    #[test]
    fn c_strings_are_truncated_and_terminated() {
        let mut buf = [1 as c_char; 4];
        write_c_string(&mut buf, "abcdef");
        assert_eq!(buf, [b'a' as c_char, b'b' as c_char, b'c' as c_char, 0]);
    }
}
