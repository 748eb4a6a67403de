/* The opaque storage is 8-byte aligned on every target the header compiles for, i386 included
 * (where a uint64_t member alone is 4-aligned). `.ci/run` compiles this file for the host and,
 * where the compiler can, with -m32 -ffreestanding; it compiles to nothing. */
#include "sama_policy.h"

_Static_assert(_Alignof(sama_policy_t) == 8, "sama_policy_t must be 8-byte aligned");
_Static_assert(_Alignof(sama_history_t) == 8, "sama_history_t must be 8-byte aligned");
_Static_assert(sizeof(sama_policy_t) == SAMA_POLICY_STORAGE, "no padding around the storage");
_Static_assert(sizeof(sama_history_t) == SAMA_HISTORY_STORAGE, "no padding around the storage");
