/*
 * A run's policy through the C interface, each control step as firmware runs it, for 1 s at
 * 500 Hz: the vehicle held still 1 m up at the origin (as on a test stand), the reference the
 * same point; prints ẑ (or z) and the rotor thrusts every 0.1 s. Held still, the vehicle does
 * not answer the thrusts, so phi reads the difference as a force acting on it and ẑ moves:
 * on a vehicle in flight the loop is the same, with the measured state.
 *
 *   cargo build --release -p sama-policy-c --features std    (without it: the onboard kernels)
 *   cc -std=c11 -O2 -I crates/sama-policy-c/include crates/sama-policy-c/examples/hover.c \
 *      target/release/libsama_policy_c.a -lm -lpthread -ldl -o target/hover
 *   target/hover runs/sama-100-ft-heart-seed0/weights.safetensors
 */
#include <stdio.h>
#include <stdlib.h>

#include "sama_policy.h"

static sama_policy_t policy;
static sama_history_t hist;

/* Every call returns a status; firmware would hold or land on one that is not SAMA_OK. */
static int check(int32_t status, const char *call) {
  if (status != SAMA_OK) {
    fprintf(stderr, "%s: status %d\n", call, (int)status);
  }
  return status == SAMA_OK;
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s WEIGHTS.safetensors\n", argv[0]);
    return 2;
  }
  FILE *f = fopen(argv[1], "rb");
  if (!f) {
    perror(argv[1]);
    return 1;
  }
  fseek(f, 0, SEEK_END);
  long len = ftell(f);
  fseek(f, 0, SEEK_SET);
  uint8_t *bytes = malloc((size_t)len); /* onboard: a const array in flash */
  if (!bytes || fread(bytes, 1, (size_t)len, f) != (size_t)len) {
    fprintf(stderr, "%s: cannot read\n", argv[1]);
    return 1;
  }
  fclose(f);

  char msg[200];
  if (sama_policy_init(&policy, bytes, (size_t)len, msg, sizeof msg) != SAMA_OK) {
    fprintf(stderr, "%s: %s\n", argv[1], msg);
    return 1;
  }
  int n_act = sama_policy_n_act(&policy), n_latent = sama_policy_n_latent(&policy);
  int has_phi = sama_policy_has_phi(&policy);
  printf("%d rotors, latent %d, phi %s\n", n_act, n_latent, has_phi ? "yes" : "no");
  if (n_act > 16 || n_latent > 16) {
    fprintf(stderr, "more than 16 rotors or latents: enlarge the arrays\n");
    return 1;
  }

  float x[SAMA_N_STATE] = {0.0f, 0.0f, 1.0f}; /* p = (0, 0, 1) m, at rest, level */
  float window[SAMA_N_REF] = {0};
  for (int k = 0; k < 25; k++) {
    window[12 * k + 2] = 1.0f; /* every reference point at the same place */
  }
  float o[SAMA_N_OBS], z[16] = {0}, thrusts[16];
  int ok = 1;
  if (has_phi) {
    ok = check(sama_phi_reset(&policy, &hist, x), "sama_phi_reset");
  } else if (n_latent > 0) {
    /* a Phase-1 policy: z = mu(e) with e the nominal hexacopter's (Table I midpoints) */
    float e[SAMA_N_ENV] = {1.3f, 8.2e-3f, 8.2e-3f, 1.25e-2f, 0.1f, 1e-4f, 0.165f, 0, 0, 0, 0, 0, 0};
    ok = check(sama_policy_encode(&policy, e, z, 16), "sama_policy_encode");
  }
  for (int t = 0; ok && t < 500; t++) {
    if (has_phi) {
      ok = check(sama_phi_estimate(&policy, &hist, z, 16), "sama_phi_estimate");
    }
    ok = ok && check(sama_policy_observation(&policy, x, window, o), "sama_policy_observation");
    ok = ok && check(sama_policy_act(&policy, o, z, 16, thrusts, 16), "sama_policy_act");
    if (!ok) {
      break;
    }
    if (t % 50 == 0) {
      printf("t = %.2f s  z:", t * 0.002);
      for (int i = 0; i < n_latent; i++) printf(" %+.3f", z[i]);
      printf("  thrusts [N]:");
      for (int i = 0; i < n_act; i++) printf(" %.3f", thrusts[i]);
      printf("\n");
    }
    if (has_phi) {
      /* as applied (no saturation here) */
      ok = check(sama_phi_push(&policy, &hist, x, thrusts, 16), "sama_phi_push");
    }
  }
  sama_policy_release(&policy);
  free(bytes);
  return ok ? 0 : 1;
}
