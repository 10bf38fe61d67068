#include "secoc.h"

#include <string.h>

#include "e2e.h"
#include "hal_rom.h"

/* SipHash works on four 64-bit words. They are kept as little-endian byte arrays: avr-gcc turns
 * 64-bit shifts into bit-by-bit library loops, while a byte move plus at most 5 single-bit shifts
 * per rotation stays small and fast on the AVR (and is the same code on the host). */
typedef uint8_t word64_t[8];

/* "somepseudorandomlygeneratedbytes" as the four initial words, each little endian */
static const uint8_t SIP_IV[32] HAL_ROM = "uespemosmodnarodarenegylsetybdet"; /* in flash */

#define NV_CRC_ID 0x5EC0u /* the CRC-8's DataID for NV slots: a different domain than any frame */

static void add64(uint8_t *a, const uint8_t *b)
{
    uint16_t c = 0;
    for (uint8_t i = 0; i < 8; i++) {
        c = (uint16_t)(c + a[i] + b[i]);
        a[i] = (uint8_t)c;
        c >>= 8;
    }
}

static void xor64(uint8_t *a, const uint8_t *b)
{
    for (uint8_t i = 0; i < 8; i++) {
        a[i] ^= b[i];
    }
}

/* Rotate left by n = 8k + r in one pass: out[i] = in[i-k] << r | in[i-k-1] >> (8-r) (indices mod 8). */
static void rotl64(uint8_t *a, uint8_t n)
{
    word64_t t;
    const uint8_t k = n >> 3;
    const uint8_t r = n & 7u;
    memcpy(t, a, 8);
    for (uint8_t i = 0; i < 8; i++) {
        const uint8_t hi = t[(uint8_t)(i - k) & 7u];
        const uint8_t lo = t[(uint8_t)(i - k - 1u) & 7u];
        a[i] = r ? (uint8_t)((hi << r) | (lo >> (8u - r))) : hi;
    }
}

/* A SipRound in two halves, so that a caller can spread the rounds over time (secoc_job_run). */
static void sip_half_round(word64_t v[4], uint8_t second)
{
    if (!second) {
        add64(v[0], v[1]); rotl64(v[1], 13); xor64(v[1], v[0]); rotl64(v[0], 32);
        add64(v[2], v[3]); rotl64(v[3], 16); xor64(v[3], v[2]);
    } else {
        add64(v[0], v[3]); rotl64(v[3], 21); xor64(v[3], v[0]);
        add64(v[2], v[1]); rotl64(v[1], 17); xor64(v[1], v[2]); rotl64(v[2], 32);
    }
}

static void sip_init(word64_t v[4], const uint8_t key[SECOC_KEY_LEN])
{
    for (uint8_t i = 0; i < 32; i++) {
        /* v0 = k0 ^ c0, v1 = k1 ^ c1, v2 = k0 ^ c2, v3 = k1 ^ c3 */
        v[i >> 3][i & 7u] = hal_rom_u8(&SIP_IV[i]) ^ key[(i & 8u) | (i & 7u)];
    }
}

/* Message block b (0-based) of a len-byte message: 8 bytes, the last one padded with the length. */
static void sip_block(word64_t m, const uint8_t *msg, uint8_t len, uint8_t b)
{
    const uint8_t pos = (uint8_t)(b * 8u);
    const uint8_t n = (uint8_t)(len - pos);
    memset(m, 0, 8);
    memcpy(m, msg + pos, n < 8 ? n : 8u);
    if (n < 8) {
        m[7] = len; /* the final block carries the length in its top byte */
    }
}

/* Half-round h of SipHash-2-4 over a len-byte message, the one schedule of both siphash24 and the
 * tick-sliced MAC: 4 per block (the block xored into v3 before its first, into v0 after its last), then
 * 8 to finalise (0xFF into v2 before them). */
static uint8_t sip_steps(uint8_t len)
{
    return (uint8_t)(4u * (len / 8u + 1u) + 8u);
}

static void sip_step(word64_t v[4], const uint8_t *msg, uint8_t len, uint8_t h)
{
    const uint8_t compress = (uint8_t)(4u * (len / 8u + 1u));
    if (h <= compress && (h & 3u) == 0) {
        word64_t m;
        if (h) {
            sip_block(m, msg, len, (uint8_t)((h >> 2) - 1u));
            xor64(v[0], m);
        }
        if (h < compress) {
            sip_block(m, msg, len, h >> 2);
            xor64(v[3], m);
        } else {
            v[2][0] ^= 0xFFu;
        }
    }
    sip_half_round(v, h & 1u);
}

static void sip_final(word64_t v[4], uint8_t out[8])
{
    for (uint8_t i = 0; i < 8; i++) {
        out[i] = (uint8_t)(v[0][i] ^ v[1][i] ^ v[2][i] ^ v[3][i]);
    }
}

void siphash24(const uint8_t key[SECOC_KEY_LEN], const uint8_t *msg, uint8_t len, uint8_t out[8])
{
    word64_t v[4];
    sip_init(v, key);
    for (uint8_t h = 0; h < sip_steps(len); h++) {
        sip_step(v, msg, len, h);
    }
    sip_final(v, out);
}

static void put_le32(uint8_t *p, uint32_t v)
{
    for (uint8_t i = 0; i < 4; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

static uint32_t get_le32(const uint8_t *p)
{
    uint32_t v = 0;
    for (uint8_t i = 4; i--;) {
        v = (v << 8) | p[i];
    }
    return v;
}

void secoc_job_start(secoc_job_t *j, const uint8_t key[SECOC_KEY_LEN], uint16_t data_id,
                     const uint8_t payload[8], uint32_t freshness)
{
    j->m[0] = (uint8_t)data_id;
    j->m[1] = (uint8_t)(data_id >> 8);
    memcpy(j->m + 2, payload, 8);
    put_le32(j->m + 10, freshness);
    sip_init(j->v, key);
    j->round = 0;
}

_Static_assert(SECOC_JOB_STEPS == 4u * (SECOC_MSG_LEN / 8u + 1u) + 8u, "SECOC_JOB_STEPS: sip_steps(14)");

uint8_t secoc_job_run(secoc_job_t *j, uint8_t n)
{
    for (; n && j->round < SECOC_JOB_STEPS; n--) {
        sip_step(j->v, j->m, SECOC_MSG_LEN, j->round++);
    }
    return j->round >= SECOC_JOB_STEPS;
}

uint32_t secoc_job_mac(const secoc_job_t *j)
{
    uint8_t h[8];
    word64_t v[4];
    memcpy(v, j->v, sizeof(v));
    sip_final(v, h);
    return get_le32(h); /* the low half of the 64-bit result */
}

uint32_t secoc_mac(const uint8_t key[SECOC_KEY_LEN], uint16_t data_id, const uint8_t payload[8],
                   uint32_t freshness)
{
    secoc_job_t j;
    secoc_job_start(&j, key, data_id, payload, freshness);
    (void)secoc_job_run(&j, SECOC_JOB_STEPS);
    return secoc_job_mac(&j);
}

void secoc_init(secoc_t *s, uint32_t persisted)
{
    s->floor = persisted;
    s->reserved = persisted;
    s->want = persisted + SECOC_WINDOW;
}

uint32_t secoc_freshness(const secoc_t *s, uint16_t freshness_low, uint8_t *newer)
{
    /* rebuild the full value nearest the floor: up to half the 16-bit space ahead counts as ahead */
    const uint16_t ahead = (uint16_t)(freshness_low - (uint16_t)s->floor);
    *newer = ahead != 0u && ahead <= 0x8000u;
    return *newer ? s->floor + ahead : s->floor - (uint16_t)((uint16_t)s->floor - freshness_low);
}

secoc_result_t secoc_decide(secoc_t *s, uint32_t fresh, uint8_t newer, uint8_t mac_ok)
{
    if (!mac_ok) {
        return SECOC_AUTH_FAILED;
    }
    if (!newer || fresh <= s->floor) {
        return SECOC_REPLAYED;
    }
    if (fresh > s->reserved) {
        /* authentic but beyond what a reset could restore: persist a new bound first */
        s->want = fresh + SECOC_WINDOW;
        return SECOC_AHEAD;
    }
    s->floor = fresh;
    if (s->reserved - fresh < SECOC_WINDOW / 2u && s->want < fresh + SECOC_WINDOW) {
        s->want = fresh + SECOC_WINDOW; /* renew the reserve before it runs out */
    }
    return SECOC_OK;
}

secoc_result_t secoc_verify(secoc_t *s, const uint8_t key[SECOC_KEY_LEN], uint16_t data_id,
                            const uint8_t payload[8], uint16_t freshness_low, uint32_t mac)
{
    uint8_t newer;
    const uint32_t fresh = secoc_freshness(s, freshness_low, &newer);
    return secoc_decide(s, fresh, newer, secoc_mac(key, data_id, payload, fresh) == mac);
}

uint32_t secoc_reserve_wanted(const secoc_t *s)
{
    return s->want > s->reserved ? s->want : 0u;
}

void secoc_persisted(secoc_t *s, uint32_t value)
{
    if (value > s->reserved) {
        s->reserved = value;
    }
}

void secoc_nv_encode(uint32_t value, uint8_t out[SECOC_NV_SLOT_LEN])
{
    put_le32(out, value);
    out[4] = e2e_crc8(NV_CRC_ID, out, 4);
}

uint8_t secoc_nv_decode(const uint8_t in[SECOC_NV_SLOT_LEN], uint32_t *value)
{
    const uint32_t v = get_le32(in);
    if (v == 0xFFFFFFFFu || e2e_crc8(NV_CRC_ID, in, 4) != in[4]) {
        return 0; /* blank EEPROM, a torn write, or bit rot */
    }
    *value = v;
    return 1;
}
