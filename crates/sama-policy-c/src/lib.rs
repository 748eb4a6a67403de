//! # sama-policy-c
//!
//! [`sama_policy`] for flight-controller firmware written in C or C++ (PX4, ArduPilot,
//! Betaflight, a vendor SDK): a static library (`libsama_policy_c.a`) and its header
//! `include/sama_policy.h`. The same arithmetic as the Rust API (f32, no allocation, the
//! weights read in place from the bytes of `weights.safetensors`), so the same bits.
//!
//! The caller owns all memory: a [`SamaPolicy`] (1 KB) and, for `sama` after Phase 2, a
//! [`SamaHistory`] (about 44 KB; put it in a `static`), both opaque, 8-byte aligned. Every
//! function checks its pointers, the storage's alignment, that the storage was initialized
//! ([`sama_policy_init`], [`sama_phi_reset`]: a tag in the storage, so the storage must start
//! zeroed, as a `static` or `= {0}` does, and must not be copied once initialized) and the
//! lengths of its variable arrays, and returns a status: [`SAMA_OK`] or a negative `SAMA_ERR_*`
//! code; none panics. The arrays of one call must not overlap.
//!
//! On a target without an OS the crate is `no_std` and (feature `panic-handler`, on by
//! default) brings the `#[panic_handler]` a Rust static library needs; on a host (a software-
//! in-the-loop build) it links std.

#![cfg_attr(target_os = "none", no_std)]
// The C ABI takes raw pointers: each `unsafe` block below says what it relies on.
#![allow(unsafe_code)]

use core::ffi::c_char;
use core::mem::{align_of, size_of};
use core::ptr;
use sama_policy::{History, Policy, N_ENV, N_OBS, N_REF, N_STATE};

/// Bytes of [`SamaPolicy`]'s storage (`SAMA_POLICY_STORAGE` in the header).
pub const SAMA_POLICY_STORAGE: usize = 1024;
/// Bytes of [`SamaHistory`]'s storage (`SAMA_HISTORY_STORAGE` in the header).
pub const SAMA_HISTORY_STORAGE: usize = 46 * 1024;

/// Success.
pub const SAMA_OK: i32 = 0;
/// A pointer argument is NULL.
pub const SAMA_ERR_NULL: i32 = -1;
/// A [`SamaPolicy`] or [`SamaHistory`] is not 8-byte aligned.
pub const SAMA_ERR_ALIGN: i32 = -2;
/// The policy was not initialized by [`sama_policy_init`] (or was released), or the history
/// was not filled by [`sama_phi_reset`].
pub const SAMA_ERR_UNINIT: i32 = -3;
/// The weights file cannot be used (the message says why).
pub const SAMA_ERR_FILE: i32 = -4;
/// A variable-length array is shorter than the policy needs (n_latent or n_act entries).
pub const SAMA_ERR_LEN: i32 = -5;
/// A phi function on a policy without the adaptation module (a Phase-1 or SA policy).
pub const SAMA_ERR_NO_PHI: i32 = -6;

/// The policy's storage (opaque to C; `sama_policy_t`).
#[repr(C, align(8))]
pub struct SamaPolicy {
    _opaque: [u8; SAMA_POLICY_STORAGE],
}

/// phi's history's storage (opaque to C; `sama_history_t`).
#[repr(C, align(8))]
pub struct SamaHistory {
    _opaque: [u8; SAMA_HISTORY_STORAGE],
}

impl SamaPolicy {
    /// Zeroed storage (uninitialized for the API: [`sama_policy_init`] it).
    pub const fn zeroed() -> Self {
        SamaPolicy {
            _opaque: [0; SAMA_POLICY_STORAGE],
        }
    }
}

impl SamaHistory {
    /// Zeroed storage (uninitialized for the API: [`sama_phi_reset`] it).
    pub const fn zeroed() -> Self {
        SamaHistory {
            _opaque: [0; SAMA_HISTORY_STORAGE],
        }
    }
}

const POLICY_TAG: u64 = u64::from_le_bytes(*b"samapol1");
const HISTORY_TAG: u64 = u64::from_le_bytes(*b"samahis1");

/// What a [`SamaPolicy`] holds once initialized: the tag first, read before anything else.
#[repr(C)]
struct PolicySlot {
    tag: u64,
    policy: Policy<&'static [u8]>,
}

/// What a [`SamaHistory`] holds once reset.
#[repr(C)]
struct HistorySlot {
    tag: u64,
    hist: History,
}

const _: () = assert!(size_of::<PolicySlot>() <= SAMA_POLICY_STORAGE);
const _: () = assert!(align_of::<PolicySlot>() <= align_of::<SamaPolicy>());
const _: () = assert!(size_of::<HistorySlot>() <= SAMA_HISTORY_STORAGE);
const _: () = assert!(align_of::<HistorySlot>() <= align_of::<SamaHistory>());

/// The history [`sama_phi_reset`] copies in before filling it (no 44 KB value on the stack;
/// all zero bytes, so the thumbv7em release build makes the copy a memset and keeps no such
/// constant: no symbol of it in `llvm-nm` of the library, session 22).
static EMPTY_HISTORY: History = History::new();

/// The storage at `p` if it is non-NULL and aligned (the tag not read).
fn storage<T, S>(p: *const S) -> Result<*const T, i32> {
    if p.is_null() {
        Err(SAMA_ERR_NULL)
    } else if !(p as *const T).is_aligned() {
        Err(SAMA_ERR_ALIGN)
    } else {
        Ok(p as *const T)
    }
}

/// The storage at `p` if it is aligned and holds `tag` (written last by what fills it).
///
/// # Safety
/// `p` is NULL or points to `size_of::<T>()` readable bytes.
unsafe fn tagged<T, S>(p: *const S, tag: u64) -> Result<*const T, i32> {
    let slot = storage::<T, S>(p)?;
    // SAFETY: aligned and readable (the caller's contract); the tag is a plain u64 at offset 0
    // of each repr(C) slot, readable whatever the bytes are.
    if unsafe { ptr::read(slot as *const u64) } != tag {
        return Err(SAMA_ERR_UNINIT);
    }
    Ok(slot)
}

/// The initialized policy at `p`.
///
/// # Safety
/// `p` is NULL or points to a readable `sama_policy_t`.
unsafe fn policy<'a>(p: *const SamaPolicy) -> Result<&'a Policy<&'static [u8]>, i32> {
    // SAFETY: the tag is written only by `sama_policy_init`, after a whole slot.
    unsafe { tagged::<PolicySlot, _>(p, POLICY_TAG).map(|s| &(*s).policy) }
}

/// The initialized policy at `p` if it has phi, else [`SAMA_ERR_NO_PHI`].
///
/// # Safety
/// As [`policy`].
unsafe fn policy_with_phi<'a>(p: *const SamaPolicy) -> Result<&'a Policy<&'static [u8]>, i32> {
    // SAFETY: the caller's contract.
    let pol = unsafe { policy(p) }?;
    if pol.has_phi() {
        Ok(pol)
    } else {
        Err(SAMA_ERR_NO_PHI)
    }
}

/// The reset history at `h`.
///
/// # Safety
/// `h` is NULL or points to a readable `sama_history_t`.
unsafe fn history<'a>(h: *const SamaHistory) -> Result<&'a History, i32> {
    // SAFETY: the tag is written only by `sama_phi_reset`, after a whole history.
    unsafe { tagged::<HistorySlot, _>(h, HISTORY_TAG).map(|s| &(*s).hist) }
}

/// The reset history at `h`, to write.
///
/// # Safety
/// `h` is NULL or points to a writable `sama_history_t` not in use elsewhere.
unsafe fn history_mut<'a>(h: *mut SamaHistory) -> Result<&'a mut History, i32> {
    // SAFETY: as in `history`; the caller's pointer is writable and not aliased.
    unsafe {
        tagged::<HistorySlot, _>(h, HISTORY_TAG).map(|s| &mut (*(s as *mut HistorySlot)).hist)
    }
}

/// `n` floats at `p`, or [`SAMA_ERR_NULL`].
///
/// # Safety
/// `p` is NULL or points to `n` readable floats.
unsafe fn floats<'a>(p: *const f32, n: usize) -> Result<&'a [f32], i32> {
    if p.is_null() {
        return Err(SAMA_ERR_NULL);
    }
    // SAFETY: the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p, n) })
}

/// `n` writable floats at `p`, or [`SAMA_ERR_NULL`].
///
/// # Safety
/// `p` is NULL or points to `n` writable floats, not aliased.
unsafe fn floats_mut<'a>(p: *mut f32, n: usize) -> Result<&'a mut [f32], i32> {
    if p.is_null() {
        return Err(SAMA_ERR_NULL);
    }
    // SAFETY: the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts_mut(p, n) })
}

/// The first `need` floats of a variable-length array of `len` at `p` (the policy's n_latent or
/// n_act): [`SAMA_ERR_LEN`] if `len` < `need`; none (and `p` may be NULL) if `need` is 0 (the
/// latent of an SA policy); the slice never reaches past what the policy reads.
///
/// # Safety
/// `p` is NULL or points to `len` readable floats.
unsafe fn var_floats<'a>(p: *const f32, len: usize, need: usize) -> Result<&'a [f32], i32> {
    if len < need {
        Err(SAMA_ERR_LEN)
    } else if need == 0 {
        Ok(&[])
    } else {
        // SAFETY: the caller's contract, `need` ≤ `len`.
        unsafe { floats(p, need) }
    }
}

/// As [`var_floats`], writable.
///
/// # Safety
/// `p` is NULL or points to `len` writable floats, not aliased.
unsafe fn var_floats_mut<'a>(p: *mut f32, len: usize, need: usize) -> Result<&'a mut [f32], i32> {
    if len < need {
        Err(SAMA_ERR_LEN)
    } else if need == 0 {
        Ok(&mut [])
    } else {
        // SAFETY: the caller's contract, `need` ≤ `len`.
        unsafe { floats_mut(p, need) }
    }
}

/// A count or flag of the policy, or the status that stopped it.
fn query(pol: Result<&Policy<&'static [u8]>, i32>, f: fn(&Policy<&'static [u8]>) -> i32) -> i32 {
    pol.map_or_else(|code| code, f)
}

fn status(r: Result<(), i32>) -> i32 {
    match r {
        Ok(()) => SAMA_OK,
        Err(code) => code,
    }
}

/// Writes as much of the text as fits into a NUL-terminated C buffer, whole characters only:
/// the first piece that does not fit whole ends it (a cut message keeps its start, no middle
/// left out).
struct Message<'a> {
    buf: &'a mut [u8],
    len: usize,
    full: bool,
}

impl<'a> Message<'a> {
    /// An empty message in `buf`.
    fn new(buf: &'a mut [u8]) -> Self {
        Message {
            buf,
            len: 0,
            full: false,
        }
    }
}

impl core::fmt::Write for Message<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        if self.full {
            return Ok(());
        }
        let room = self.buf.len().saturating_sub(1 + self.len);
        let mut n = room.min(s.len());
        self.full = n < s.len();
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        if let Some(end) = self.buf.get_mut(self.len) {
            *end = 0;
        }
        Ok(())
    }
}

/// Reads the policy from the `len` bytes of a `weights.safetensors` file at `bytes` into `p`,
/// checking everything (format, version, dtypes, shapes, offsets): after `SAMA_OK` the other
/// functions cannot fail on the file. The bytes are read in place: they must stay valid and
/// unchanged while `p` is used (a `const` array in flash, or a buffer that lives as long).
/// On [`SAMA_ERR_FILE`] the reason is written to `msg` (`msg_len` bytes with the NUL; `msg`
/// may be NULL). Initializing `p` again without [`sama_policy_release`] leaks what a host
/// build allocated (nothing onboard).
///
/// # Safety
/// `p` is NULL or points to a writable `sama_policy_t`; `bytes` is NULL or points to `len`
/// readable bytes that outlive every later use of `p`; `msg` is NULL or points to `msg_len`
/// writable bytes.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_init(
    p: *mut SamaPolicy,
    bytes: *const u8,
    len: usize,
    msg: *mut c_char,
    msg_len: usize,
) -> i32 {
    let mut message = if msg.is_null() || msg_len == 0 {
        None
    } else {
        // SAFETY: the caller's contract on `msg`.
        let buf = unsafe { core::slice::from_raw_parts_mut(msg as *mut u8, msg_len) };
        buf[0] = 0;
        Some(Message::new(buf))
    };
    let slot = match storage::<PolicySlot, _>(p) {
        Ok(s) => s as *mut PolicySlot,
        Err(code) => return code,
    };
    if bytes.is_null() {
        return SAMA_ERR_NULL;
    }
    // SAFETY: the caller's contract: `len` bytes that outlive the policy (hence 'static here:
    // the slot never hands the slice out beyond the policy's uses).
    let data: &'static [u8] = unsafe { core::slice::from_raw_parts(bytes, len) };
    match Policy::from_bytes(data) {
        Ok(policy) => {
            // SAFETY: aligned, writable and large enough (the const asserts above); a whole
            // slot is written, tag included.
            unsafe {
                ptr::write(
                    slot,
                    PolicySlot {
                        tag: POLICY_TAG,
                        policy,
                    },
                )
            };
            SAMA_OK
        }
        Err(e) => {
            // SAFETY: as above; only the tag, so a failed init leaves the storage unusable.
            unsafe { ptr::write(slot as *mut u64, 0) };
            if let Some(m) = message.as_mut() {
                let _ = core::fmt::write(m, format_args!("{e}"));
            }
            SAMA_ERR_FILE
        }
    }
}

/// Releases what [`sama_policy_init`] holds (on a host build the packed copies of pi's layers;
/// onboard nothing) and marks `p` uninitialized. The bytes are the caller's to free.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t` not in use elsewhere.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_release(p: *mut SamaPolicy) -> i32 {
    // SAFETY: the caller's contract.
    if let Err(code) = unsafe { policy(p) } {
        return code;
    }
    let slot = p as *mut PolicySlot;
    // SAFETY: an initialized slot the caller gives up: the tag first, then the policy dropped
    // once.
    unsafe {
        ptr::write(ptr::addr_of_mut!((*slot).tag), 0);
        ptr::drop_in_place(ptr::addr_of_mut!((*slot).policy));
    }
    SAMA_OK
}

/// Rotor thrusts the policy outputs (n_act ≥ 1), or a negative status.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_n_act(p: *const SamaPolicy) -> i32 {
    // SAFETY: the caller's contract.
    query(unsafe { policy(p) }, |pol| pol.n_act() as i32)
}

/// Width of the latent z (8; 0 for an SA policy, which has no mu), or a negative status.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_n_latent(p: *const SamaPolicy) -> i32 {
    // SAFETY: the caller's contract.
    query(unsafe { policy(p) }, |pol| pol.n_latent() as i32)
}

/// 1 if the file holds the adaptation module phi (after Phase 2), 0 if not, or a negative
/// status.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_has_phi(p: *const SamaPolicy) -> i32 {
    // SAFETY: the caller's contract.
    query(unsafe { policy(p) }, |pol| pol.has_phi() as i32)
}

/// The observation o = [x, x_ref] (`SAMA_N_OBS`) in the policy's reference frame, from the
/// state x (`SAMA_N_STATE`: p [m], v [m/s] world frame, roll, pitch, yaw [rad], ω [rad/s]
/// body frame) and the reference window (`SAMA_N_REF`: 25 points 0.04 s apart from now, each
/// p [m], v [m/s], then 6 zeros; world frame).
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `x`, `window` and `o` are NULL or point to
/// arrays of those lengths.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_observation(
    p: *const SamaPolicy,
    x: *const f32,
    window: *const f32,
    o: *mut f32,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy(p)?;
            let (x, window) = (floats(x, N_STATE)?, floats(window, N_REF)?);
            let o = floats_mut(o, N_OBS)?;
            sama_policy::observation(x, window, pol.ref_frame(), o);
            Ok(())
        })()
    })
}

/// z = mu(e) (`z_len` ≥ n_latent entries written n_latent) from e (`SAMA_N_ENV`: mass [kg],
/// inertia x, y, z [kg m²], translational drag [N s/m], rotational drag [N m s/rad], arm length
/// [m], external force x, y, z [N] world frame, external torque x, y, z [N m] body frame) —
/// for flying the Phase-1 policy where e is known. With the file's metadata `latent =
/// mass-force` z's last four entries are e's normalized mass and force (`Policy::encode`). An SA
/// policy writes nothing.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `e` is NULL or points to `SAMA_N_ENV` floats;
/// `z` is NULL or points to `z_len` writable floats.
#[no_mangle]
pub unsafe extern "C" fn sama_policy_encode(
    p: *const SamaPolicy,
    e: *const f32,
    z: *mut f32,
    z_len: usize,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy(p)?;
            let z = var_floats_mut(z, z_len, pol.n_latent())?;
            pol.encode(floats(e, N_ENV)?, z);
            Ok(())
        })()
    })
}

/// The rotor thrusts [N] (`thrusts_len` ≥ n_act entries, n_act written) for the observation
/// `o` (from [`sama_policy_observation`]) and the latent `z` (n_latent entries: mu(e), or ẑ
/// from [`sama_phi_estimate`]; NULL with `z_len` 0 for an SA policy).
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `o` is NULL or points to `SAMA_N_OBS` floats;
/// `z` and `thrusts` are NULL or point to `z_len` and `thrusts_len` floats (`thrusts`
/// writable).
#[no_mangle]
pub unsafe extern "C" fn sama_policy_act(
    p: *const SamaPolicy,
    o: *const f32,
    z: *const f32,
    z_len: usize,
    thrusts: *mut f32,
    thrusts_len: usize,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy(p)?;
            let z = var_floats(z, z_len, pol.n_latent())?;
            let thrusts = var_floats_mut(thrusts, thrusts_len, pol.n_act())?;
            pol.act(floats(o, N_OBS)?, z, thrusts);
            Ok(())
        })()
    })
}

/// Starts an episode for phi: fills the history `h` as if the vehicle had hovered at `x0`
/// (`SAMA_N_STATE`) with the mean training thrust for the last 400 steps, whatever `h` held.
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `h` is NULL or points to a writable
/// `sama_history_t` not in use elsewhere; `x0` is NULL or points to `SAMA_N_STATE` floats.
#[no_mangle]
pub unsafe extern "C" fn sama_phi_reset(
    p: *const SamaPolicy,
    h: *mut SamaHistory,
    x0: *const f32,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy_with_phi(p)?;
            let slot = storage::<HistorySlot, _>(h)? as *mut HistorySlot;
            let x0 = floats(x0, N_STATE)?;
            // a valid history copied in place from the static (History is plain data: no
            // drop of what was there), then the tag, then the fill
            ptr::copy_nonoverlapping(&EMPTY_HISTORY, ptr::addr_of_mut!((*slot).hist), 1);
            ptr::write(ptr::addr_of_mut!((*slot).tag), HISTORY_TAG);
            pol.phi_reset(&mut (*slot).hist, x0);
            Ok(())
        })()
    })
}

/// ẑ_t from the history (the pairs t−400 … t−1) into `z_hat` (`z_len` ≥ n_latent).
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `h` is NULL or points to a `sama_history_t` not
/// written meanwhile; `z_hat` is NULL or points to `z_len` writable floats.
#[no_mangle]
pub unsafe extern "C" fn sama_phi_estimate(
    p: *const SamaPolicy,
    h: *const SamaHistory,
    z_hat: *mut f32,
    z_len: usize,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy_with_phi(p)?;
            let hist = history(h)?;
            pol.phi_estimate(hist, var_floats_mut(z_hat, z_len, pol.n_latent())?);
            Ok(())
        })()
    })
}

/// Appends the pair (x_t, a_t) to the history: the state (`SAMA_N_STATE`) and the rotor
/// thrusts [N] as the rotors applied them (after any saturation; `a_len` ≥ n_act).
///
/// # Safety
/// `p` is NULL or points to a `sama_policy_t`; `h` is NULL or points to a writable
/// `sama_history_t` not in use elsewhere; `x` and `a` are NULL or point to `SAMA_N_STATE` and
/// `a_len` floats.
#[no_mangle]
pub unsafe extern "C" fn sama_phi_push(
    p: *const SamaPolicy,
    h: *mut SamaHistory,
    x: *const f32,
    a: *const f32,
    a_len: usize,
) -> i32 {
    // SAFETY: the caller's contract.
    status(unsafe {
        (|| {
            let pol = policy_with_phi(p)?;
            let a = var_floats(a, a_len, pol.n_act())?;
            let hist = history_mut(h)?;
            pol.phi_push(hist, floats(x, N_STATE)?, a);
            Ok(())
        })()
    })
}

#[cfg(test)]
mod tests {
    use super::Message;
    use core::fmt::Write;

    /// A message cut at a character ends there: no later piece that would fit is appended.
    #[test]
    fn a_cut_message_keeps_its_start_and_nothing_after_the_cut() {
        let mut buf = [0xffu8; 5];
        let mut m = Message::new(&mut buf);
        // room for 4 bytes: "ab", then 2 of the 6 of "→→", which hold no whole character
        for piece in ["ab", "→→", ")"] {
            m.write_str(piece).unwrap();
        }
        assert_eq!(&buf[..3], b"ab\0");
        let mut buf = [0xffu8; 6];
        let mut m = Message::new(&mut buf);
        for piece in ["ab", "c"] {
            m.write_str(piece).unwrap();
        }
        assert_eq!(&buf[..4], b"abc\0");
    }
}

/// The panic handler a `no_std` static library needs. Nothing in this crate panics on its
/// inputs (they are checked above); a panic would be a bug, and the loop keeps the control
/// loop's watchdog the judge.
#[cfg(all(target_os = "none", feature = "panic-handler", not(test)))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}
