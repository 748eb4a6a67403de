/*
 * sama_policy.h: the learned sama / SA policy for flight-controller firmware in C or C++.
 *
 * The C interface of the Rust crate sama-policy-c (crates/sama-policy-c): link
 * libsama_policy_c.a, built with
 *
 *   cargo build --release -p sama-policy-c --target thumbv7em-none-eabihf   (a Cortex-M4F)
 *   cargo build --release -p sama-policy-c --features std                  (this host, e.g. SITL:
 *                 the AVX kernels; link with -lm -lpthread -ldl on Linux. Without the feature:
 *                 the onboard kernels, slower)
 *
 * f32 throughout, no global state, no allocation (a host build with --features std allocates
 * once, in init: sama_policy_release frees it): the caller owns a sama_policy_t (1 KB) and,
 * for `sama` after Phase 2, a sama_history_t (46 KB; a static). The weights are the bytes of
 * a run's weights.safetensors, read in place (a const array in flash, e.g. from `xxd -i`):
 * they must stay valid and unchanged while the policy is used.
 * Every function returns SAMA_OK (0) or a negative SAMA_ERR_* status; none can crash on its
 * arguments beyond these contracts:
 *   - each pointer is NULL or valid for the stated length (a length in floats, not bytes);
 *   - the arrays of one call do not overlap (e.g. not x inside o);
 *   - the storage starts zeroed (a static, or `sama_policy_t p = {0};`): the library marks an
 *     initialized one with a tag, and an uninitialized one must not hold it by chance;
 *   - an initialized sama_policy_t or sama_history_t is not copied or moved (use it where it
 *     was initialized); init again only after sama_policy_release.
 *
 * One control step of `sama` (500 Hz in training; docs/policy.md):
 *
 *   static sama_policy_t policy;  static sama_history_t hist;
 *   float z_hat[8], thrusts[6];   // n_latent, n_act of the file (sama_policy_n_latent, _n_act)
 *   char msg[160];
 *   if (sama_policy_init(&policy, weights, weights_len, msg, sizeof msg) != SAMA_OK) { fail(msg); }
 *   sama_phi_reset(&policy, &hist, x0);                         // at the start of a flight
 *   loop:
 *     sama_phi_estimate(&policy, &hist, z_hat, 8);              // ẑ_t from the pairs t−400 … t−1
 *     sama_policy_observation(&policy, x, window, o);           // o = [x, x_ref]
 *     if (sama_policy_act(&policy, o, z_hat, 8, thrusts, 6) != SAMA_OK) { hold_or_land(); }
 *     ... saturate, send to the motors ...
 *     sama_phi_push(&policy, &hist, x, applied, 6);             // (x_t, a_t) as applied
 *
 * An SA policy (no latent): sama_policy_act(&policy, o, NULL, 0, thrusts, 6). A Phase-1 policy
 * with e known: sama_policy_encode(&policy, e, z, 8), then act with z. After init succeeded,
 * only the arguments (NULL, lengths, storage) can make a call fail.
 *
 * Conventions (those of training, docs/simulator.md; convert from NED/FRD before the calls):
 *   - world frame z up; body frame with z_B along the rotors' thrust; Euler angles ZYX
 *     (yaw, then pitch, then roll), ω in the body frame; SI units;
 *   - window point n is the reference at t + n·0.04 s, n = 0 … 24 (point 0 is now): p, v, then
 *     six zeros;
 *   - thrusts[i] is rotor i of the vehicle file's `rotors` list, in N, as the rotors apply them
 *     (saturate to the thrust limits before sending, and push what was applied);
 *   - phi's history is one pair per 2 ms step: call sama_phi_push exactly once per 2 ms control
 *     step (a 400-pair history is 0.8 s; another rate is not what phi was trained on);
 *   - the weights bytes may have any alignment (read little-endian in place);
 *   - a control task needs about 8 KB of stack (the largest frame, 4.5 KB: act's scratch);
 *   - msg may have any length: the message is cut to fit (at a character), NUL-terminated.
 */
#ifndef SAMA_POLICY_H
#define SAMA_POLICY_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Dimensions. */
#define SAMA_N_STATE 12  /* x: p [m], v [m/s] (world), roll, pitch, yaw [rad], ω [rad/s] (body) */
#define SAMA_N_REF 300   /* reference window: 25 points 0.04 s apart, each p, v (world), 6 zeros */
#define SAMA_N_OBS 312   /* o = [x, x_ref] */
#define SAMA_N_ENV 13    /* e: mass, inertia (3), drag (2), arm, f_ext (3, world), τ_ext (3, body) */

/* Statuses. */
#define SAMA_OK 0
#define SAMA_ERR_NULL (-1)   /* a pointer argument is NULL */
#define SAMA_ERR_ALIGN (-2)  /* a sama_policy_t or sama_history_t is not 8-byte aligned */
#define SAMA_ERR_UNINIT (-3) /* the policy is not initialized, or the history not reset */
#define SAMA_ERR_FILE (-4)   /* the weights cannot be used (sama_policy_init's message says why) */
#define SAMA_ERR_LEN (-5)    /* an array is shorter than n_latent or n_act */
#define SAMA_ERR_NO_PHI (-6) /* a phi function on a policy without phi (Phase 1 or SA) */

/* 8-byte alignment of the opaque storage on every target: a uint64_t member alone gives only 4
 * on i386 (System V), where init would then answer SAMA_ERR_ALIGN. */
#if defined(__cplusplus) && __cplusplus >= 201103L
#define SAMA_ALIGN8 alignas(8)
#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
#define SAMA_ALIGN8 _Alignas(8)
#else
#define SAMA_ALIGN8 /* before C11 / C++11: the uint64_t member's alignment */
#endif

/* Opaque storage; the sizes are checked against the Rust types when the library is built. */
#define SAMA_POLICY_STORAGE 1024
#define SAMA_HISTORY_STORAGE (46 * 1024)

typedef struct sama_policy {
  union {
    uint64_t align_;
    SAMA_ALIGN8 unsigned char bytes_[SAMA_POLICY_STORAGE];
  } opaque_;
} sama_policy_t;

typedef struct sama_history {
  union {
    uint64_t align_;
    SAMA_ALIGN8 unsigned char bytes_[SAMA_HISTORY_STORAGE];
  } opaque_;
} sama_history_t;

/* Reads the policy from the len bytes of weights.safetensors, which must outlive p. On
 * SAMA_ERR_FILE the reason goes to msg (msg_len bytes with the NUL; msg may be NULL). */
int32_t sama_policy_init(sama_policy_t *p, const uint8_t *bytes, size_t len, char *msg,
                         size_t msg_len);
/* Frees what a host build allocated in init (onboard: nothing) and marks p uninitialized. */
int32_t sama_policy_release(sama_policy_t *p);

/* n_act (≥ 1), n_latent (8; 0 for SA), has_phi (1 or 0); negative: a status. */
int32_t sama_policy_n_act(const sama_policy_t *p);
int32_t sama_policy_n_latent(const sama_policy_t *p);
int32_t sama_policy_has_phi(const sama_policy_t *p);

/* o (SAMA_N_OBS) from x (SAMA_N_STATE) and the window (SAMA_N_REF), in the policy's frame. */
int32_t sama_policy_observation(const sama_policy_t *p, const float *x, const float *window,
                                float *o);
/* z = mu(e) (z_len ≥ n_latent), for the Phase-1 policy where e (SAMA_N_ENV) is known; with the
 * file's metadata latent = mass-force its last four entries are e's normalized mass and force. */
int32_t sama_policy_encode(const sama_policy_t *p, const float *e, float *z, size_t z_len);
/* Rotor thrusts [N] (thrusts_len ≥ n_act) from o and the latent z (z_len ≥ n_latent). */
int32_t sama_policy_act(const sama_policy_t *p, const float *o, const float *z, size_t z_len,
                        float *thrusts, size_t thrusts_len);

/* phi (after Phase 2): fill the history as a hover at x0, estimate ẑ (z_len ≥ n_latent),
 * append the pair (x_t, a_t) with the thrusts as the rotors applied them (a_len ≥ n_act). */
int32_t sama_phi_reset(const sama_policy_t *p, sama_history_t *h, const float *x0);
int32_t sama_phi_estimate(const sama_policy_t *p, const sama_history_t *h, float *z_hat,
                          size_t z_len);
int32_t sama_phi_push(const sama_policy_t *p, sama_history_t *h, const float *x, const float *a,
                      size_t a_len);

#ifdef __cplusplus
}
#endif

#endif /* SAMA_POLICY_H */
