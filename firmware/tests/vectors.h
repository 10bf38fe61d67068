/* Shared test vectors (protocol/vectors/ JSON files), compiled into C by tools/gen_vectors_c.py. */
#ifndef RAESS_VECTORS_H
#define RAESS_VECTORS_H

#include <stddef.h>
#include <stdint.h>

/* Packs the vector's raw values and compares with its bytes, then unpacks its bytes and compares
 * with its raw values. Returns NULL on success, else what differed. */
typedef const char *(*vec_frame_check_t)(void);

typedef struct {
    const char *message;
    uint32_t id;
    vec_frame_check_t check;
} vec_frame_t;

typedef struct {
    uint16_t data_id;
    uint8_t data[8];
    uint8_t crc;
} vec_crc_t;

typedef struct {
    uint8_t counter;
    uint8_t crc_ok;
    uint8_t expect; /* e2e_status_t */
    uint8_t state;  /* e2e_sm_state_t */
} vec_step_t;

typedef struct {
    uint16_t data_id;
    uint8_t max_delta;
    const vec_step_t *steps;
    size_t n_steps;
} vec_seq_t;

typedef struct {
    const char *line; /* with its terminator */
    uint32_t id;
    uint8_t ext;
    uint8_t len;
    uint8_t data[8];
} vec_slcan_t;

extern const vec_frame_t vec_frames[];
extern const size_t vec_frames_count;
extern const vec_crc_t vec_crc[];
extern const size_t vec_crc_count;
extern const vec_seq_t vec_seqs[];
extern const size_t vec_seqs_count;
extern const uint8_t vec_sm_cfg[4]; /* window_size, min_ok_init, min_ok_invalid, max_error_valid */
extern const vec_slcan_t vec_slcan_valid[];
extern const size_t vec_slcan_valid_count;
extern const char *const vec_slcan_invalid[];
extern const size_t vec_slcan_invalid_count;

#endif /* RAESS_VECTORS_H */
