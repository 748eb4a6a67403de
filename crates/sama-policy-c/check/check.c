/*
 * The C side of sama-policy-c's tests (tests/c_api.rs): flies a policy through the C
 * interface exactly as firmware would, so that the header, the struct sizes and the calls are
 * checked by a C compiler and the outputs compared with the Rust API's, bit for bit.
 */
#include <stdio.h>
#include <string.h>

#include "sama_policy.h"

size_t sama_c_sizeof_policy(void) { return sizeof(sama_policy_t); }
size_t sama_c_sizeof_history(void) { return sizeof(sama_history_t); }

/*
 * Initializes a policy from the weights, then over `steps` steps: ẑ from phi (if it has phi;
 * else z = mu(e) for a Phase-1 policy, nothing for SA), o from x and the window, the thrusts,
 * and the pair (x, applied) pushed. xs: steps × 12, windows: steps × 300, applied: steps ×
 * n_act, e: 13; z_out: steps × n_latent, thrusts_out: steps × n_act. Returns SAMA_OK or the
 * first failing status, with the call named in msg.
 */
int32_t sama_c_check(const uint8_t *weights, size_t len, const float *xs, const float *windows,
                     const float *applied, const float *e, size_t steps, float *z_out,
                     float *thrusts_out, char *msg, size_t msg_len) {
  sama_policy_t policy;
  static _Thread_local sama_history_t hist;
  float o[SAMA_N_OBS];
  float z[16];
  int32_t s = sama_policy_init(&policy, weights, len, msg, msg_len);
  if (s != SAMA_OK) {
    return s;
  }
  int32_t n_act = sama_policy_n_act(&policy);
  int32_t n_latent = sama_policy_n_latent(&policy);
  int32_t has_phi = sama_policy_has_phi(&policy);
  if (n_act < 1 || n_latent < 0 || n_latent > 16 || has_phi < 0) {
    snprintf(msg, msg_len, "n_act %d, n_latent %d, has_phi %d", (int)n_act, (int)n_latent,
             (int)has_phi);
    return -100;
  }
  if (has_phi) {
    s = sama_phi_reset(&policy, &hist, xs);
    if (s != SAMA_OK) {
      snprintf(msg, msg_len, "sama_phi_reset: %d", (int)s);
      return s;
    }
  } else if (n_latent > 0) {
    s = sama_policy_encode(&policy, e, z, (size_t)n_latent);
    if (s != SAMA_OK) {
      snprintf(msg, msg_len, "sama_policy_encode: %d", (int)s);
      return s;
    }
  }
  for (size_t t = 0; t < steps; t++) {
    const float *x = xs + SAMA_N_STATE * t;
    if (has_phi && (s = sama_phi_estimate(&policy, &hist, z, (size_t)n_latent)) != SAMA_OK) {
      snprintf(msg, msg_len, "sama_phi_estimate at step %zu: %d", t, (int)s);
      return s;
    }
    if ((s = sama_policy_observation(&policy, x, windows + SAMA_N_REF * t, o)) != SAMA_OK) {
      snprintf(msg, msg_len, "sama_policy_observation at step %zu: %d", t, (int)s);
      return s;
    }
    if ((s = sama_policy_act(&policy, o, n_latent > 0 ? z : NULL, (size_t)n_latent,
                             thrusts_out + (size_t)n_act * t, (size_t)n_act)) != SAMA_OK) {
      snprintf(msg, msg_len, "sama_policy_act at step %zu: %d", t, (int)s);
      return s;
    }
    memcpy(z_out + (size_t)n_latent * t, z, sizeof(float) * (size_t)n_latent);
    if (has_phi && (s = sama_phi_push(&policy, &hist, x, applied + (size_t)n_act * t,
                                      (size_t)n_act)) != SAMA_OK) {
      snprintf(msg, msg_len, "sama_phi_push at step %zu: %d", t, (int)s);
      return s;
    }
  }
  return sama_policy_release(&policy);
}
