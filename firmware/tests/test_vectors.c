/* The shared vectors of protocol/vectors/, byte for byte (see tools/gen_vectors_c.py). */
#include <ctype.h>
#include <stdio.h>
#include <string.h>

#include "e2e.h"
#include "slcan.h"
#include "test.h"
#include "vectors.h"

static char g_err[200];
static char g_name[96];

static const char *crc_case(const vec_crc_t *v)
{
    const uint8_t got = e2e_crc8(v->data_id, v->data, 8);
    if (got != v->crc) {
        snprintf(g_err, sizeof(g_err), "crc 0x%02x, expected 0x%02x", got, v->crc);
        return g_err;
    }
    return NULL;
}

static const char *seq_case(const vec_seq_t *s)
{
    const e2e_sm_cfg_t cfg = {vec_sm_cfg[0], vec_sm_cfg[1], vec_sm_cfg[2], vec_sm_cfg[3]};
    e2e_checker_t c;
    e2e_sm_t sm;
    e2e_checker_init(&c, s->data_id, 8, s->max_delta);
    e2e_sm_init(&sm);
    for (size_t i = 0; i < s->n_steps; i++) {
        const vec_step_t *st = &s->steps[i];
        uint8_t d[8] = {0, 0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66};
        e2e_protect(d, 8, s->data_id, st->counter);
        if (!st->crc_ok) {
            d[0] ^= 0xFF;
        }
        const e2e_status_t got = e2e_check(&c, d, 8);
        const e2e_sm_state_t state = e2e_sm_feed(&sm, &cfg, got);
        if (got != (e2e_status_t)st->expect || state != (e2e_sm_state_t)st->state) {
            snprintf(g_err, sizeof(g_err), "step %zu (counter %u): %s / state %d, expected %s / %d", i,
                     st->counter, e2e_status_name(got), (int)state,
                     e2e_status_name((e2e_status_t)st->expect), st->state);
            return g_err;
        }
    }
    return NULL;
}

/* Equal up to letter case and the terminator (we write CR; a vector may end in BEL). */
static int same_line(const char *a, const char *b)
{
    const size_t na = strlen(a);
    const size_t nb = strlen(b);
    if (na != nb || na == 0) {
        return 0;
    }
    for (size_t i = 0; i + 1 < na; i++) {
        if (toupper((unsigned char)a[i]) != toupper((unsigned char)b[i])) {
            return 0;
        }
    }
    return 1;
}

static const char *slcan_valid_case(const vec_slcan_t *v)
{
    slcan_reader_t r;
    hal_frame_t f;
    slcan_event_t ev = SLCAN_NONE;
    slcan_reader_init(&r);
    memset(&f, 0, sizeof(f));
    for (const char *p = v->line; *p; p++) {
        slcan_event_t e = slcan_feed(&r, (uint8_t)*p, &f);
        if (e != SLCAN_NONE) {
            ev = e;
        }
    }
    if (ev != SLCAN_FRAME) {
        return "not parsed as a frame";
    }
    if (f.id != v->id || f.ext != v->ext || f.len != v->len || memcmp(f.data, v->data, v->len) != 0) {
        return "parsed frame differs";
    }
    char out[SLCAN_MAX_OUT + 1];
    const size_t n = slcan_format(&f, out);
    out[n] = 0;
    if (!same_line(out, v->line)) {
        snprintf(g_err, sizeof(g_err), "formatted as %s", out);
        return g_err;
    }
    return NULL;
}

static const char *slcan_invalid_case(const char *line)
{
    slcan_reader_t r;
    hal_frame_t f;
    int invalid = 0;
    int frames = 0;
    slcan_reader_init(&r);
    for (const char *p = line; *p; p++) {
        slcan_event_t e = slcan_feed(&r, (uint8_t)*p, &f);
        invalid += e == SLCAN_INVALID;
        frames += e == SLCAN_FRAME;
    }
    return (invalid == 1 && frames == 0) ? NULL : "not rejected";
}

void suite_vectors(void)
{
    for (size_t i = 0; i < vec_frames_count; i++) {
        snprintf(g_name, sizeof(g_name), "frames[%zu] %s", i, vec_frames[i].message);
        test_record(g_name, vec_frames[i].check());
    }
    for (size_t i = 0; i < vec_crc_count; i++) {
        snprintf(g_name, sizeof(g_name), "crc[%zu]", i);
        test_record(g_name, crc_case(&vec_crc[i]));
    }
    for (size_t i = 0; i < vec_seqs_count; i++) {
        snprintf(g_name, sizeof(g_name), "sequences[%zu]", i);
        test_record(g_name, seq_case(&vec_seqs[i]));
    }
    for (size_t i = 0; i < vec_slcan_valid_count; i++) {
        snprintf(g_name, sizeof(g_name), "slcan.valid[%zu]", i);
        test_record(g_name, slcan_valid_case(&vec_slcan_valid[i]));
    }
    for (size_t i = 0; i < vec_slcan_invalid_count; i++) {
        snprintf(g_name, sizeof(g_name), "slcan.invalid[%zu]", i);
        test_record(g_name, slcan_invalid_case(vec_slcan_invalid[i]));
    }
    printf("vectors: %zu frames, %zu crc, %zu sequences, %zu + %zu slcan lines\n", vec_frames_count,
           vec_crc_count, vec_seqs_count, vec_slcan_valid_count, vec_slcan_invalid_count);
}
