//! The `ferncap_retarget_v1` ABI as Rust types, mirroring `include/ferncap_retarget_v1.h`
//! field for field. A plugin written in Rust fills a static [`RetargetV1`] and exports
//! [`EntryV1`] under the name [`ENTRY_SYMBOL`] (without the trailing NUL); it must catch every
//! panic inside its functions (a panic may not unwind across `extern "C"`).

use std::ffi::{c_char, c_void};

/// The ABI version this crate speaks (`FERNCAP_RETARGET_ABI_VERSION`).
pub const ABI_VERSION: u32 = 1;

/// The exported symbol, NUL-terminated.
pub const ENTRY_SYMBOL: &[u8] = b"ferncap_retarget_v1\0";

/// Values of the head pose handed to `process`: qx, qy, qz, qw, tx, ty, tz (mm).
pub const POSE_LEN: usize = 7;

/// `create`: a new instance, or null with a message in `error[error_len]`.
pub type CreateFn = unsafe extern "C" fn(
    config: *const c_char,
    source_names: *const *const c_char,
    n_source: u32,
    error: *mut c_char,
    error_len: u32,
) -> *mut c_void;
/// `target_count`.
pub type TargetCountFn = unsafe extern "C" fn(instance: *mut c_void) -> u32;
/// `target_name`.
pub type TargetNameFn = unsafe extern "C" fn(instance: *mut c_void, index: u32) -> *const c_char;
/// `process`: the number of values written, or < 0 on failure.
pub type ProcessFn = unsafe extern "C" fn(
    instance: *mut c_void,
    weights: *const f32,
    n_source: u32,
    pose: *const f32,
    out: *mut f32,
    n_out: u32,
) -> i32;
/// `last_error`: a message, or null.
pub type LastErrorFn = unsafe extern "C" fn(instance: *mut c_void) -> *const c_char;
/// `destroy`.
pub type DestroyFn = unsafe extern "C" fn(instance: *mut c_void);

/// `FerncapRetargetV1`. Function pointers are `Option` so that a null one in a C table is
/// detected rather than called.
#[repr(C)]
pub struct RetargetV1 {
    pub abi_version: u32,
    pub struct_size: u32,
    pub name: *const c_char,
    pub create: Option<CreateFn>,
    pub target_count: Option<TargetCountFn>,
    pub target_name: Option<TargetNameFn>,
    pub process: Option<ProcessFn>,
    pub last_error: Option<LastErrorFn>,
    pub destroy: Option<DestroyFn>,
}

// SAFETY: the table is immutable static data (a name pointer to a static string and function
// pointers); sharing it between threads is what the ABI intends.
unsafe impl Sync for RetargetV1 {}

/// The exported entry point: `const FerncapRetargetV1 *ferncap_retarget_v1(uint32_t)`.
pub type EntryV1 = unsafe extern "C" fn(host_abi_version: u32) -> *const RetargetV1;

/// `sizeof(FerncapRetargetV1)` on this platform.
pub const STRUCT_SIZE: u32 = std::mem::size_of::<RetargetV1>() as u32;

/// Writes `msg` NUL-terminated into a C buffer of `len` bytes (truncated at a character
/// boundary); a helper for Rust plugins' `create`.
///
/// # Safety
/// `buf` must be null or point to `len` writable bytes.
pub unsafe fn write_c_message(buf: *mut c_char, len: u32, msg: &str) {
    if buf.is_null() || len == 0 {
        return;
    }
    let cap = len as usize - 1;
    let mut n = msg.len().min(cap);
    while !msg.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: the caller guarantees `len` writable bytes; n + 1 ≤ len.
    unsafe {
        std::ptr::copy_nonoverlapping(msg.as_ptr(), buf.cast::<u8>(), n);
        *buf.add(n) = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_the_c_layout() {
        // 2 × u32, then 7 pointers, on a 64-bit platform: the C struct's size.
        let p = std::mem::size_of::<usize>() as u32;
        assert_eq!(STRUCT_SIZE, 8 + 7 * p);
        assert_eq!(std::mem::offset_of!(RetargetV1, name), 8);
        assert_eq!(std::mem::offset_of!(RetargetV1, destroy) as u32, 8 + 6 * p);
        assert!(crate::HEADER.contains("FERNCAP_RETARGET_ABI_VERSION 1u"));
    }

    #[test]
    fn messages_are_truncated_and_terminated() {
        let mut buf = [0x55 as c_char; 6];
        unsafe { write_c_message(buf.as_mut_ptr(), 6, "héllo world") };
        let s = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) };
        assert_eq!(s.to_str().unwrap(), "héll");
        unsafe { write_c_message(std::ptr::null_mut(), 6, "x") };
    }
}
