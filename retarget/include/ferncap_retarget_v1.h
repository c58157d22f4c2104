/*
 * ferncap_retarget_v1: the C ABI of ferncap retargeting plugins.
 *
 * A plugin is a shared library that exports one function, `ferncap_retarget_v1`, returning a
 * static table of function pointers. The host (the `retarget` element) calls it with the ABI
 * version it speaks; the plugin returns NULL if it cannot serve that version. The host refuses a
 * table whose `abi_version` or `struct_size` it does not know.
 *
 * Data crossing the boundary is plain C: NUL-terminated UTF-8 strings, float arrays and
 * integers. The plugin owns no host types and the host none of the plugin's.
 *
 * Per instance, in this order: create (config text, the source blendshape names) -> the target
 * names (target_count, target_name) -> process, once per frame -> destroy. An instance is used
 * by one thread at a time, but not always the same one. Strings returned by the plugin stay
 * valid until the next call on the same instance (target names: until destroy).
 *
 * Per frame: `weights[n_source]` in the order of the source names given to create, and the head
 * pose `pose[7]` = qx, qy, qz, qw (unit quaternion, head -> camera rig), tx, ty, tz (mm); head
 * space is right-handed, +Y up, the face looking toward +Z. The plugin writes the target values
 * into `out[n_out]` (n_out is the target count) and returns how many it wrote, or a negative
 * number on failure (then `last_error` says why). Every value must be finite.
 *
 * A plugin must not let an exception or a panic unwind out of these functions: catch it and
 * return an error.
 */
#ifndef FERNCAP_RETARGET_V1_H
#define FERNCAP_RETARGET_V1_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FERNCAP_RETARGET_ABI_VERSION 1u

typedef struct FerncapRetargetV1 {
    /* FERNCAP_RETARGET_ABI_VERSION. */
    uint32_t abi_version;
    /* sizeof(FerncapRetargetV1): later minor revisions may only append fields. */
    uint32_t struct_size;
    /* The plugin's name (static, NUL-terminated UTF-8). */
    const char *name;
    /* A new instance for frames whose weights are named `source_names[n_source]`, configured by
     * `config` (NUL-terminated, possibly empty; its syntax is the plugin's). NULL on failure,
     * with a NUL-terminated message written into `error[error_len]`. */
    void *(*create)(const char *config, const char *const *source_names, uint32_t n_source,
                    char *error, uint32_t error_len);
    /* Number of target values. */
    uint32_t (*target_count)(void *instance);
    /* Name of target `index` (< target_count), NUL-terminated UTF-8. */
    const char *(*target_name)(void *instance, uint32_t index);
    /* One frame: see above. Returns the number of values written, or < 0 on failure. */
    int32_t (*process)(void *instance, const float *weights, uint32_t n_source,
                       const float *pose, float *out, uint32_t n_out);
    /* Why the last call on `instance` failed (NUL-terminated), or NULL. */
    const char *(*last_error)(void *instance);
    /* Frees the instance. */
    void (*destroy)(void *instance);
} FerncapRetargetV1;

/* The one exported symbol. */
const FerncapRetargetV1 *ferncap_retarget_v1(uint32_t host_abi_version);

#ifdef __cplusplus
}
#endif

#endif /* FERNCAP_RETARGET_V1_H */
