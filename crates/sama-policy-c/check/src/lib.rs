//! The C side of `sama-policy-c`'s tests: `check.c`, compiled against
//! `include/sama_policy.h` by the build script (warnings as errors), linked with the library
//! it calls. The tests (`tests/c_api.rs`) fly policies through it and through the Rust API.

use core::ffi::c_char;

// the C file calls the library's symbols
extern crate sama_policy_c;

extern "C" {
    /// `sizeof(sama_policy_t)` in C.
    pub fn sama_c_sizeof_policy() -> usize;
    /// `sizeof(sama_history_t)` in C.
    pub fn sama_c_sizeof_history() -> usize;
    /// Flies `steps` steps through the C interface (see `check.c`).
    pub fn sama_c_check(
        weights: *const u8,
        len: usize,
        xs: *const f32,
        windows: *const f32,
        applied: *const f32,
        e: *const f32,
        steps: usize,
        z_out: *mut f32,
        thrusts_out: *mut f32,
        msg: *mut c_char,
        msg_len: usize,
    ) -> i32;
}
